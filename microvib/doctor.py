"""`microvib doctor [--json] [--seconds S]`: can this host run a realtime test?

Checks what a realtime run needs and measures what it would get: the scheduling privilege
(SCHED_FIFO, memory locking), the timer slack, the clocksource, the cores, RT throttling,
and a stall probe: a 1 ms periodic task (absolute deadlines, sleep then spin, 50 us of
work), once under normal scheduling and once under SCHED_FIFO as the lab's block processes
would run. `realtime_ready` is true when real-time scheduling is permitted and the FIFO
probe's lateness p99 is at most 100 us with at most 1 % of its periods over 100 us late.
Exit code 0 when ready, 1 when not (the reasons and what to change are printed).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from microvib.proto import realtime as rt


def _text(r: dict[str, Any]) -> str:
    lines = [f"cores {r['cores']} (allowed {r['cpus_allowed']}), clocksource "
             f"{r['clocksource'] or '?'}, timer slack {r['timer_slack_ns_default']} ns, "
             f"sched_rt_runtime_us {r['sched_rt_runtime_us']}",
             f"SCHED_FIFO {'permitted' if r['fifo_permitted'] else 'refused'}"]
    for name in ("normal", "fifo"):
        p = r[name]
        if "lateness_p99_us" in p:
            lines.append(f"1 ms probe, {name:6s}: lateness p50 {p['lateness_p50_us']:.1f} us, "
                         f"p99 {p['lateness_p99_us']:.1f} us, max {p['lateness_max_us']:.0f} "
                         f"us, {100 * p['late_fraction']:.2f} % over {rt.LATE_US:.0f} us")
    lines.append("realtime: " + ("expected to hold" if r["realtime_ready"] else
                                 "NOT expected to hold: " + "; ".join(r["reasons"])))
    lines += [f"  advice: {a}" for a in r["advice"]]
    return "\n".join(lines)


def command(name: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog=f"microvib {name}", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--seconds", type=float, default=2.0,
                   help="length of each stall probe, s (default 2)")
    args = p.parse_args(argv)
    if not 0.05 <= args.seconds <= 60:
        print(f"microvib {name}: --seconds: 0.05 to 60", file=sys.stderr)
        return 2
    report = rt.examine(args.seconds)
    print(json.dumps(report, indent=1) if args.json else _text(report))
    return 0 if report["realtime_ready"] else 1
