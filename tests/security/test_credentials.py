"""Credentials files, the children's credentials, and production mode refusing the bundled
development credentials (`microvib lab`, `microvib run`, the embedded router, and each
service on its own, as in containers)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from microvib.master_ui.shell.lab import Lab, LabOptions, service_argv, service_env
from microvib.proto import credentials as cr
from tests.conftest import free_port


def _run(argv: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if k not in (cr.FILE_ENV, cr.PRODUCTION_ENV)}
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True,
                          timeout=60, env={**full, **(env or {})})


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def test_the_bundled_file_has_every_role_and_the_router() -> None:
    _, creds = cr.load(cr.DEV_FILE)
    assert set(creds) == {*cr.ROLES, cr.ROUTER_USER}
    assert len(set(creds.values())) == len(creds)  # no two roles share a password
    assert cr.resolve_file(None, environ={}) == cr.DEV_FILE


@pytest.mark.parametrize("text,where", [
    ("# comment\ncontroller:x\n", "line 1"), ("controller:x\n\nplant:y\n", "line 2"),
    ("controller:x\ncontroller:y\n", "twice"), ("controller\n", "line 1"),
    ("controller:\n", "line 1"), (":x\n", "line 1")])
def test_malformed_files_are_refused_with_the_line(tmp_path: Path, text: str,
                                                   where: str) -> None:
    f = tmp_path / "creds"
    f.write_text(text)
    with pytest.raises(cr.CredentialsError, match=where):
        cr.read_file(f)


def test_a_missing_role_is_named(tmp_path: Path) -> None:
    f = tmp_path / "creds"
    f.write_text("".join(f"{r}:pw-{r}\n" for r in cr.ROLES if r != "daq"))
    with pytest.raises(cr.CredentialsError, match="daq"):
        cr.load(f)


def test_production_refuses_the_dev_file_a_copy_and_one_dev_password(tmp_path: Path) -> None:
    with pytest.raises(cr.CredentialsError, match="production mode refuses"):
        cr.check_production(*cr.load(cr.DEV_FILE))
    copy = tmp_path / "copy"
    shutil.copy(cr.DEV_FILE, copy)
    with pytest.raises(cr.CredentialsError, match="development passwords for: ads, cli, "):
        cr.check_production(*cr.load(copy))
    own = tmp_path / "own"
    creds = cr.new_file(own)
    assert own.stat().st_mode & 0o777 == 0o600
    cr.check_production(*cr.load(own))  # fresh passwords pass
    mixed = tmp_path / "mixed"
    mixed.write_text("".join(f"{u}:{'dev-ui-not-secret' if u == 'ui' else p}\n"
                             for u, p in creds.items()))
    with pytest.raises(cr.CredentialsError, match="development passwords for: ui"):
        cr.check_production(*cr.load(mixed))


def test_production_is_requested_by_flag_or_environment() -> None:
    assert cr.production_requested(True, environ={})
    assert cr.production_requested(False, environ={cr.PRODUCTION_ENV: "1"})
    assert not cr.production_requested(False, environ={cr.PRODUCTION_ENV: "0"})
    assert not cr.production_requested(False, environ={})


def test_each_child_gets_its_roles_credentials(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    own = tmp_path / "own"
    creds = cr.new_file(own)
    monkeypatch.setenv("MICROVIB_CREDENTIALS_FILE", "/somewhere/else")  # must not leak
    monkeypatch.setenv("MICROVIB_USER", "ui")
    opts = LabOptions(credentials_file=str(own))
    for name in ("plant", "daq", "controller", "ui"):
        env = service_env(name, opts)
        assert (env["MICROVIB_USER"], env["MICROVIB_PASSWORD"]) == (name, creds[name])
        assert "MICROVIB_CREDENTIALS_FILE" not in env
    router = service_argv("router", opts)
    assert router[router.index("--credentials") + 1] == str(own.resolve())


def test_lab_in_production_mode_refuses_before_starting_anything() -> None:
    opts = LabOptions(port=free_port(), production=True)
    lab = Lab(opts)
    with pytest.raises(cr.CredentialsError, match=r"credentials\.dev"):
        lab.start()
    assert lab.children == {} and lab.link is None


@pytest.mark.parametrize("how", ["flag", "env"])
def test_microvib_lab_production_exits_2_with_a_clear_message(how: str) -> None:
    port = free_port()
    argv = ["microvib", "lab", "--port", str(port), "--ui-port", str(free_port())]
    out = _run([*argv, "--production"] if how == "flag" else argv,
               env={cr.PRODUCTION_ENV: "1"} if how == "env" else None)
    assert out.returncode == 2, out.stderr
    assert "production mode refuses the bundled development credentials" in out.stderr
    assert "microvib.credentials new" in out.stderr
    assert _port_free(port)  # no router was started


def test_microvib_run_in_production_mode_refuses_too() -> None:
    out = _run(["microvib", "run", "paper-table5", "--quiet"], env={cr.PRODUCTION_ENV: "1"})
    assert out.returncode == 3, out.stderr
    assert "production mode refuses" in out.stderr


def test_the_embedded_router_refuses_dev_credentials_in_production(tmp_path: Path) -> None:
    port = free_port()
    out = _run(["microvib.router", "--listen", f"tcp/127.0.0.1:{port}"],
               env={cr.PRODUCTION_ENV: "1"})
    assert out.returncode == 2 and "production mode refuses" in out.stderr, out.stderr
    bad = tmp_path / "bad"
    bad.write_text("controller:x\n\n")
    out = _run(["microvib.router", "--listen", f"tcp/127.0.0.1:{port}", "--credentials",
                str(bad)])
    assert out.returncode == 2 and "line 2" in out.stderr, out.stderr


def test_the_generator_writes_a_new_file_and_never_overwrites(tmp_path: Path) -> None:
    f = tmp_path / "prod"
    out = _run(["microvib.credentials", "new", str(f)])
    assert out.returncode == 0, out.stderr
    creds = cr.read_file(f)
    assert f"MICROVIB_PASSWORD_CONTROLLER={creds['controller']}" in out.stdout
    assert _run(["microvib.credentials", "new", str(f)]).returncode == 2
    assert cr.read_file(f) == creds
    assert _run(["microvib.credentials", "check", "--production", str(f)]).returncode == 0
    assert _run(["microvib.credentials", "check", "--production"]).returncode == 2


def test_every_service_refuses_a_development_password_in_production_mode() -> None:
    """In containers no lab checks the credentials: each process does (exit 2, settings)."""
    dev = cr.read_file(cr.DEV_FILE)
    for module, role in (("microvib.plant_sim", "plant"), ("microvib.daq", "daq"),
                         ("microvib.controller", "controller"), ("microvib.master_ui", "ui")):
        out = _run([module], env={cr.PRODUCTION_ENV: "1", "MICROVIB_USER": role,
                                  "MICROVIB_PASSWORD": dev[role],
                                  "MICROVIB_CONNECT": f"tcp/127.0.0.1:{free_port()}"})
        assert out.returncode == 2, (module, out.stderr)
        assert "production mode refuses the bundled development password" in out.stderr
        assert f"'{role}'" in out.stderr and "microvib.credentials new" in out.stderr


def test_production_link_settings_accept_a_password_of_your_own() -> None:
    from pydantic import ValidationError

    from microvib.proto.settings import LinkSettings

    dev = cr.read_file(cr.DEV_FILE)
    with pytest.raises(ValidationError, match="production mode refuses"):
        LinkSettings(user="plant", password=dev["plant"], production=True)
    assert LinkSettings(user="plant", password="my-own-secret-pw", production=True).production
    assert not LinkSettings(user="plant", password=dev["plant"]).production  # development
