"""Command-line arguments every entry point spells the same way.

`--rig FILE` is always a rig description (a TOML file, or the name of a bundled rig such
as `light-payload`); `--rig-key KEY` is always the Zenoh rig key, the <rig> in
`microvib/<rig>/...` that keeps labs apart.
"""

from __future__ import annotations

import argparse


def add_rig_file(parser: argparse.ArgumentParser, dest: str = "rig_file") -> None:
    """--rig FILE: the rig description (default: the bundled paper rig)."""
    parser.add_argument("--rig", dest=dest, metavar="FILE",
                        help="rig description: a TOML file or a bundled rig's name "
                             "(default: the bundled paper rig)")


def add_rig_key(parser: argparse.ArgumentParser, default: str | None = None,
                extra: str = "") -> None:
    """--rig-key KEY: the Zenoh rig key (default from the settings: MICROVIB_RIG)."""
    where = f"default {default}" if default else "default: the settings' rig, MICROVIB_RIG"
    parser.add_argument("--rig-key", dest="rig_key", metavar="KEY", default=default,
                        help=f"the rig key, the <rig> in microvib/<rig>/... ({where})"
                             + (f"; {extra}" if extra else ""))


def add_link_args(parser: argparse.ArgumentParser) -> None:
    """--rig-key KEY and --connect ENDPOINTS: where a service's session goes."""
    add_rig_key(parser)
    parser.add_argument("--connect", help="router endpoint(s), comma separated")


def link_overrides(args: argparse.Namespace) -> dict[str, object]:
    """The LinkSettings fields given on the command line (by add_link_args)."""
    given = {"rig": args.rig_key, "connect": args.connect.split(",") if args.connect else None}
    return {k: v for k, v in given.items() if v is not None}
