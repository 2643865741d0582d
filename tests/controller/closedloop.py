"""In-process closed loop for controller tests: Plc <-> linear plant, W blocks in flight."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from microvib.controller.core.frf import Frf
from microvib.controller.core.plc import Plc
from microvib.controller.core.settings import PlcSettings
from microvib.proto import messages as m
from microvib.proto.testspec import TestSpec
from tests.controller.fakes import FS, LinearPlant, Loop, paper_rig, plant_info

BLOCK = 250
END = ("DONE", "ABORTED", "FAULT")


@dataclass
class Outcome:
    state: str
    results: list[m.LineResult]
    outbox: list[object] = field(default_factory=list)
    frf: Frf | None = None
    cause: str = ""

    def errors(self) -> np.ndarray:
        return np.array([abs(r.error_pct) for r in self.results if r.target > 0])

    def offaxis(self) -> np.ndarray:
        return np.array([r.offaxis_pct for r in self.results if r.target == 0])


def make_loop(plant: LinearPlant | None = None, window: int = 4, block: int = BLOCK,
              **settings) -> tuple[Plc, Loop]:
    plant = plant or LinearPlant(paper_rig())
    plc = Plc(PlcSettings(**settings), block)
    loop = Loop(plc, plant, block, window)
    plc.configure(plant_info())
    loop.step(window + 2)
    assert plc.io.value == "OP"
    return plc, loop


def identify(plc: Plc, loop: Loop, method: str) -> Frf:
    r = plc.command(m.Identify(method=method), loop.k)
    assert r.ok, r.error
    assert loop.run_until(lambda: plc.seq.value != "IDENTIFYING", 5000)
    assert plc.frf is not None, plc.fault_cause
    return plc.frf


def run_spec(plc: Plc, loop: Loop, spec: TestSpec, method: str | None = "stepped",
             iterations: int | None = None, frf_msg: m.FrfMsg | None = None,
             max_s: float = 600.0) -> Outcome:
    """Load spec, identify (or load frf_msg), start, run to the end; the final results."""
    r = plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k)
    assert r.ok, (r.field, r.error)
    if frf_msg is not None:
        r = plc.command(m.LoadFrf(frf=frf_msg), loop.k)
        assert r.ok, r.error
    elif method is not None:
        identify(plc, loop, method)
    plc.take_outbox()
    r = plc.command(m.Start(iterations=iterations), loop.k)
    assert r.ok, (r.field, r.error)
    loop.run_until(lambda: plc.seq.value in END, max_s)
    out = plc.take_outbox()
    finals = [x for x in out if isinstance(x, m.ResultsMsg) and x.final]
    return Outcome(plc.seq.value, finals[-1].lines if finals else [], out, plc.frf,
                   plc.fault_cause)


def model_frf_msg(plant: LinearPlant, freqs_hz: np.ndarray) -> m.FrfMsg:
    """The exact FRF of `plant` (e.g. the nominal rig) as a LoadFrf payload."""
    return Frf(np.asarray(freqs_hz, float), plant.frf(freqs_hz), "model").to_msg("model")


def seconds(s: float) -> int:
    return round(s * FS / BLOCK)
