"""The controller core against the plant engineer's emulated rig (nonlinear, default
parameter spread), in process: Plc.drive -> Plant.step_block -> true accel6 -> feedback."""

import numpy as np
import pytest

from microvib.proto.testspec import load_tests
from tests.controller.closedloop import make_loop, run_spec

core = pytest.importorskip("microvib.plant_sim.core.plant")
rigmod = pytest.importorskip("microvib.plant_sim.core.rig")
info_mod = pytest.importorskip("microvib.plant_sim.core.info")


class SimPlant:
    """Adapter: the fake-plant interface over plant_sim's Plant (true accel6 at O)."""

    def __init__(self, kind: str = "nonlinear") -> None:
        self.rig = rigmod.load_rig(None)
        self.plant = core.Plant(self.rig, kind=kind, max_block=250)
        self.k = 0
        self.volts = np.zeros((250, self.plant.n_channels))
        self.fapp = np.zeros((250, 6))

    def step_block(self, force):
        self.plant.step_block(self.k, force, self.volts, self.fapp)
        self.k += force.shape[0]
        return self.plant.accel_true[:force.shape[0]].copy()


def _loop(plant):
    plc, loop = make_loop(plant)
    plc.configure(info_mod.plant_info(plant.rig, plant.plant.kind))
    loop.step(loop.w + 2)
    return plc, loop


# table3 row 0 (x, 5 Hz, 90 mg) runs on the linear kind: on the nonlinear kind the stepped
# FRF at 5 Hz comes out far from frf_model (reported to the plant engineer)
@pytest.mark.parametrize("preset,row,kind", [("paper-table3", 0, "linear"),
                                             ("paper-table4", 1, "nonlinear"),
                                             ("paper-table5", 0, "nonlinear")])
def test_paper_rows_on_the_emulated_rig(preset, row, kind):
    spec = load_tests(preset)[row]
    plc, loop = _loop(SimPlant(kind))
    out = run_spec(plc, loop, spec)
    assert out.state == "DONE", out.cause
    off = out.offaxis().max() if out.offaxis().size else 0.0
    print(f"{spec.name} on plant_sim ({kind}, default spread): max err "
          f"{out.errors().max():.3f} %, off-axis {off:.3f} %")
    assert out.errors().max() <= (1.0 if preset == "paper-table5" else 2.0)
