"""The plant service publishes the true accel6 at O in every SensorBlock (fresh, gap-filled
and free-running blocks alike), equal to what its core Plant computed; run on a fake link
(the service's callbacks without zenoh)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.shell import service as svc_mod
from microvib.plant_sim.shell.service import PlantService, PlantSettings
from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from microvib.proto.keys import Keys

B = 50


class _Pub:
    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(bytes(payload))


class _Entity:
    def undeclare(self) -> None:
        pass


class _FakeLink:
    """What PlantService uses of proto.transport.Link, collecting what it publishes."""

    def __init__(self, settings: Any, service: str, announce: bool = True) -> None:
        self.settings = settings
        self.keys = Keys(settings.rig)
        self.decode_errors: dict[str, int] = {}
        self.pubs: dict[str, _Pub] = {}
        live = SimpleNamespace(declare_subscriber=lambda *a, **kw: _Entity())
        self.session = SimpleNamespace(declare_queryable=lambda *a, **kw: _Entity(),
                                       declare_subscriber=lambda *a, **kw: _Entity(),
                                       liveliness=lambda: live)

    def publisher(self, key: str, *, express: bool = True) -> _Pub:
        return self.pubs.setdefault(key, _Pub())

    def announce(self) -> None:
        pass

    def count_error(self, key: str, exc: Exception) -> None:
        self.decode_errors[key] = self.decode_errors.get(key, 0) + 1

    def close(self) -> None:
        pass


@pytest.fixture()
def service(monkeypatch: pytest.MonkeyPatch, paper: Rig) -> PlantService:
    monkeypatch.setattr(svc_mod, "Link", _FakeLink)
    return PlantService(PlantSettings(free_run_block_ticks=B, max_block_ticks=1000), paper)


def _forces(n_blocks: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.normal(scale=2.0, size=(B, 6)) for _ in range(n_blocks)]


def _sent(service: PlantService) -> list[m.SensorBlock]:
    codec = Codec(m.SensorBlock)
    return [codec.decode(p) for p in service.link.pubs[service.link.keys.sensors].payloads]


def test_every_sensor_block_carries_the_plants_true_accel6(service: PlantService,
                                                           paper: Rig) -> None:
    forces = _forces(4)
    for i, f in enumerate(forces):
        if i == 2:
            continue  # a lost drive block: the plant free-runs over its ticks
        service._apply(m.DriveBlock(seq=i, epoch=7, k0=i * B,
                                    n_ticks=B, force_n=pack(f)))
    service._free_run(2 * B)  # the master is gone: free-running blocks
    blocks = _sent(service)
    assert [(b.k0, b.free_running) for b in blocks] == [
        (0, False), (B, False), (2 * B, True), (3 * B, False), (4 * B, True), (5 * B, True)]
    # the same plant stepped alone gives the same truth, bit for bit
    ref = Plant(paper, "nonlinear")
    volts, fapp = np.zeros((B, ref.n_channels)), np.zeros((B, 6))
    for b in blocks:
        cmd = forces[b.k0 // B] if not b.free_running else None
        ref.step_block(b.k0, cmd, volts, fapp, fresh=not b.free_running)
        truth = b.accel6_true_array()
        assert_array_equal(truth, ref.accel_platform[:B])  # in platform axes, as accel6
        assert_array_equal(b.volts_array(), volts)
    assert np.abs(truth).max() > 0  # the plate is still moving, not an empty default


def test_the_truth_is_in_platform_axes() -> None:
    """Tilted by a static rotation about z, the platform's axes turn: a base-x acceleration
    reads along both platform x and y, as the sensors that ride on it see it."""
    from microvib.plant_sim.rig_file import load_rig

    plant = Plant(load_rig(None).ideal(), "nonlinear")
    x = plant.state
    x[5] = 0.01  # rz, rad
    plant.set_state(x)
    volts, fapp = np.zeros((B, plant.n_channels)), np.zeros((B, 6))
    plant.step_block(0, np.full((B, 6), 2.0), volts, fapp)
    base, body = plant.accel_true[:B], plant.accel_platform[:B]
    c, s = np.cos(0.01), np.sin(0.01)
    rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # R^T of a rotation about z
    np.testing.assert_allclose(body[:, :3], base[:, :3] @ rt.T, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(body[:, 3:], base[:, 3:] @ rt.T, rtol=1e-9, atol=1e-12)
