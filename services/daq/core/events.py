"""The DAQ's health events, pure: from each block's report (channel health changes, a new
reduction) to the events the operator sees, with the measurement's validity tracked across
blocks so that "invalid" and "valid again" are each said once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from microvib.daq.core.pipeline import BlockReport
from microvib.daq.core.reduction import Reduction


@dataclass(frozen=True)
class DaqEvent:
    kind: str
    message: str
    severity: str
    data: dict[str, Any] = field(default_factory=dict)


class HealthEvents:
    """Turns block reports into events; `valid` is whether the measurement spanned 6 DOF
    after the last reported block."""

    def __init__(self, names: list[str]) -> None:
        self.names = names
        self.valid = True

    def reset(self, names: list[str]) -> None:
        """A new channel table (the plant described itself again): valid until shown not."""
        self.names, self.valid = names, True

    def of_block(self, rep: BlockReport, reduction: Reduction) -> list[DaqEvent]:
        """The events of one block whose report has changes (reduction: the one now in use)."""
        out = []
        for ch in rep.changes:
            name = self.names[ch.channel]
            if ch.kind == "fault":
                out.append(DaqEvent("channel_excluded", f"channel {ch.channel} ({name}) "
                                    f"{ch.cause} at tick {ch.k}: excluded", "warning",
                                    {"channel": ch.channel, "name": name, "cause": ch.cause,
                                     "k": ch.k}))
            else:
                out.append(DaqEvent("channel_restored", f"channel {ch.channel} ({name}) "
                                    f"healthy again at tick {ch.k}: included", "info",
                                    {"channel": ch.channel, "name": name, "k": ch.k}))
        if rep.switched:
            excluded = list(rep.excluded)
            if not reduction.spans and self.valid:
                out.append(DaqEvent("measurement_invalid",
                                    f"measurement invalid: {reduction.reason}", "error",
                                    {"excluded": excluded, "reason": reduction.reason}))
            elif reduction.spans and not self.valid:
                out.append(DaqEvent("measurement_valid", "measurement valid again", "info",
                                    {"excluded": excluded}))
            elif reduction.spans:
                out.append(DaqEvent("reduction", f"reduction recomputed without channels "
                                    f"{excluded}: cond {reduction.cond:.3g}", "info",
                                    {"excluded": excluded, "cond": reduction.cond}))
        self.valid = reduction.spans
        return out
