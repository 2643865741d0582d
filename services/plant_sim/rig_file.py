"""Rig files: the bundled rigs (`rigs/*.toml`) and loading a rig from TOML (the I/O beside
the pure rig model of core/rig.py)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from microvib.plant_sim.core.rig import Rig, RigError, rig_from_dict

BUNDLED_DIR = Path(__file__).resolve().parent / "rigs"
PAPER_RIG = BUNDLED_DIR / "paper.toml"


def load_rig(path: str | Path | None = None) -> Rig:
    """Load and check a rig from TOML; `None` gives the bundled paper rig, a bare name
    (no suffix, not a file) the bundled rig `rigs/<name>.toml`.

    Raises RigError (a ValueError) naming the file and every bad field.
    """
    p = Path(path) if path is not None else PAPER_RIG
    bundled = BUNDLED_DIR / f"{p.name}.toml"
    if not p.exists() and p.suffix == "" and p.name == str(path) and bundled.exists():
        p = bundled
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise RigError(f"{p}: no such rig file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigError(f"{p}: not valid TOML: {exc}") from None
    return rig_from_dict(data, str(p))
