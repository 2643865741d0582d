"""The house's layers, checked by walking every module's imports (no import is executed):

- a module under any service's `core/` does no I/O: it imports no transport (zenoh,
  socket), no clock (time, datetime), no files or processes (os, pathlib, shutil, h5py,
  subprocess, tempfile, threading), no logging, nothing of a shell, and calls no `open()`;
- no service imports another service; services share `proto/` (and plants the driver kit);
- `proto/` imports no service and nothing of the top layer (`microvib/`: CLI, bench,
  verification), and services import nothing of the top layer either.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent.parent
SERVICES = ("controller", "daq", "plant_sim", "master_ui", "ads")
NO_IO = {"zenoh", "socket", "time", "datetime", "os", "pathlib", "shutil", "h5py",
         "subprocess", "tempfile", "threading", "logging", "asyncio", "uvicorn", "starlette"}
TOP_LAYER = {"microvib.cli", "microvib.bench", "microvib.polling", "microvib.verify",
             "microvib.verification", "microvib.router", "microvib.credentials"}


def _imports(path: Path) -> list[str]:
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
            names += [f"{node.module}.{a.name}" for a in node.names]
    return names


def _calls_open(path: Path) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "open"
               for n in ast.walk(ast.parse(path.read_text(), str(path))))


def _modules(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def _top(name: str) -> str:
    return name.split(".")[0]


def test_no_core_module_does_io() -> None:
    offences = []
    for svc in SERVICES:
        for path in _modules(REPO / "services" / svc / "core"):
            for name in _imports(path):
                if _top(name) in NO_IO or ".shell" in name:
                    offences.append(f"{path.relative_to(REPO)} imports {name}")
            if _calls_open(path):
                offences.append(f"{path.relative_to(REPO)} calls open()")
    assert not offences, "\n".join(offences)


def test_services_share_only_proto() -> None:
    offences = []
    for svc in SERVICES:
        for path in _modules(REPO / "services" / svc):
            for name in _imports(path):
                parts = name.split(".")
                if parts[0] != "microvib" or len(parts) < 2:
                    continue
                other = parts[1]
                if other in SERVICES and other != svc:
                    offences.append(f"{path.relative_to(REPO)} imports {name}")
                if any(name == t or name.startswith(t + ".") for t in TOP_LAYER):
                    offences.append(f"{path.relative_to(REPO)} imports the top layer: {name}")
    assert not offences, "\n".join(offences)


def test_proto_depends_on_nothing_above_it() -> None:
    offences = []
    for path in _modules(REPO / "proto"):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] == "microvib" and len(parts) > 1 and parts[1] not in ("proto",) \
                    and name != "microvib.__version__":
                offences.append(f"{path.relative_to(REPO)} imports {name}")
    assert not offences, "\n".join(offences)


def test_the_walk_sees_imports() -> None:
    """The checks above would pass on nothing: make sure they read real imports."""
    shell = _imports(REPO / "services" / "controller" / "shell" / "service.py")
    assert "zenoh" in shell or any(n.startswith("microvib.proto.transport") for n in shell)
    assert any(_top(n) == "numpy" for n in _imports(REPO / "services" / "controller" /
                                                    "core" / "plc.py"))
