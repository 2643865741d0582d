"""`microvib`: the operator's command line.

Each subcommand belongs to the part of the system that owns the work; this dispatcher only
routes argv to `module:function(argv) -> exit code`, importing nothing until it is chosen,
so no service imports another and start-up stays fast.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "lab": ("microvib.master_ui.shell.lab",
            "Start the router and the four services, supervise them"),
    "run": ("microvib.master_ui.shell.run_cli", "Run a test headless (identify, drive, results)"),
    "report": ("microvib.master_ui.report_cli", "Write a self-contained HTML report of a run"),
    "bench": ("microvib.bench", "Benchmarks: prints numbers (--json for one object)"),
    "verify": ("microvib.verify", "Seeded random tests on two rigs, checked against the truth"),
    "doctor": ("microvib.doctor", "Can this host run a realtime test? (scheduling, stall probe)"),
    "rig": ("microvib.plant_sim.cli", "Show or check a rig description"),
    "modes": ("microvib.plant_sim.cli", "Natural frequencies and mode descriptions of a rig"),
    "frf-model": ("microvib.plant_sim.cli", "The model FRF H (6x6) from the linearisation"),
    "cosim": ("microvib.plant_sim.cosim_cli",
              "Paper's Section 3.2: eq. (9) forces into our plant and MuJoCo"),
    "recordings": ("microvib.daq.cli", "List recorded runs"),
    "export": ("microvib.daq.cli", "Export a run's FRF (UFF58) or line results (CSV)"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: microvib COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"microvib: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.command(name, rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
