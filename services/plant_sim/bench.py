"""Plant benchmarks: `run_bench(quick) -> dict[str, float]` (collected by `microvib bench`).

- plant_nonlinear_us_per_tick / plant_linear_us_per_tick / plant_passthrough_us_per_tick:
  Plant.step_block on the bundled paper rig as built (spread, noise, quantisation and
  misalignment on, 12 channels), B = 250, thread CPU time per tick, best of 5 repeats (CPU
  time, so other load on the machine inflates it less than wall time would).
- plant_solve_ivp_us_per_tick: the peer, scipy solve_ivp (RK45) on the same ODE (the same
  compiled right-hand side, the amplifier currents as six more states), tick by tick with
  the command held over each tick (which is what the ZOH input is), rtol 1e-7.
- plant_rk4_state_error / plant_solve_ivp_state_error: each method's largest relative
  state error after 0.1 s of a 300 Hz + 20 Hz drive, against DOP853 at rtol 1e-12: the
  "same accuracy" claim, measured.
- plant_service_rtf_b250_<model>: emulated seconds per wall second through a router and a
  `microvib-plant` process, B = 250, 8 blocks in flight, start-up excluded (the plant's
  share of the lab's fast pacing; the lab needs >= 100).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.rig_file import load_rig

B = 250


def _plant_us(kind: str, n_blocks: int) -> float:
    plant = Plant(load_rig(None), kind, max_block=B)  # type: ignore[arg-type]
    cmd = np.random.default_rng(0).standard_normal((B, 6))
    volts, fapp = np.zeros((B, plant.n_channels)), np.zeros((B, 6))
    plant.step_block(0, cmd, volts, fapp)  # compile / warm caches
    best = np.inf
    for rep in range(5):
        t0 = time.thread_time()
        for n in range(n_blocks):
            plant.step_block((rep * n_blocks + n + 1) * B, cmd, volts, fapp)
        best = min(best, (time.thread_time() - t0) / (n_blocks * B))
    return float(best * 1e6)


def _drive(n_ticks: int) -> np.ndarray:
    t = np.arange(n_ticks) / 5000.0
    f = np.zeros((n_ticks, 6))
    for j in range(6):
        f[:, j] = 2.0 * np.sin(2 * np.pi * 300.0 * t + j) + 5.0 * np.sin(2 * np.pi * 20 * t)
    return f


def _ode(plant: Plant):
    p = plant.params
    mech = plant._mechanics
    w = dyn.Work()
    xdot = np.zeros(12)
    f_act = np.zeros(6)
    icmd = np.zeros(6)

    def fun(_t: float, y: np.ndarray) -> np.ndarray:
        np.multiply(p.kf_n_a, y[12:], out=f_act)
        dyn.deriv(y[:12], f_act, *mech, w.rot, w.jac, w.dl, w.q, w.mass, xdot)
        return np.concatenate([xdot, p.amp_w_rad_s * (icmd - y[12:])])

    return fun, icmd


def _integrate_ivp(plant: Plant, forces: np.ndarray, method: str, rtol: float
                   ) -> tuple[np.ndarray, float]:
    fun, icmd = _ode(plant)
    y = np.zeros(18)
    dt = plant.params.dt_s
    t0 = time.thread_time()
    for k, f in enumerate(forces):
        icmd[:] = np.clip(f, -plant.params.peak_force_n, plant.params.peak_force_n) \
            / plant.params.kf_nominal_n_a
        sol = solve_ivp(fun, (k * dt, (k + 1) * dt), y, method=method, rtol=rtol,
                        atol=rtol * 1e-6)
        y = sol.y[:, -1]
    return y, (time.thread_time() - t0) / len(forces)


def _rk4_state(plant: Plant, forces: np.ndarray) -> np.ndarray:
    volts, fapp = np.zeros((len(forces), plant.n_channels)), np.zeros((len(forces), 6))
    plant.step_block(0, forces, volts, fapp)
    return np.concatenate([plant.x, plant.cur])


def _rel_err(y: np.ndarray, ref: np.ndarray) -> float:
    scale = np.maximum(np.abs(ref[:12]).reshape(4, 3).max(axis=1), 1e-30)
    return float(np.max(np.abs(y[:12] - ref[:12]).reshape(4, 3) / scale[:, None]))


def solve_ivp_peer(n_ticks: int) -> dict[str, float]:
    """The solve_ivp peer's time per tick and both methods' accuracy (see module doc)."""
    rig = load_rig(None).ideal()
    forces = _drive(n_ticks)
    ref, _ = _integrate_ivp(Plant(rig, "nonlinear"), forces, "DOP853", 1e-12)
    y45, us45 = _integrate_ivp(Plant(rig, "nonlinear"), forces, "RK45", 1e-7)
    y4 = _rk4_state(Plant(rig, "nonlinear", max_block=n_ticks), forces)
    return {"plant_solve_ivp_us_per_tick": us45 * 1e6,
            "plant_solve_ivp_state_error": _rel_err(y45, ref),
            "plant_rk4_state_error": _rel_err(y4, ref)}


def run_bench(quick: bool = False) -> dict[str, float]:
    n_blocks = 20 if quick else 80
    out = {f"plant_{kind}_us_per_tick": _plant_us(kind, n_blocks)
           for kind in ("nonlinear", "linear", "passthrough")}
    out.update(solve_ivp_peer(100 if quick else 500))
    out["plant_solve_ivp_over_nonlinear"] = (out["plant_solve_ivp_us_per_tick"]
                                             / out["plant_nonlinear_us_per_tick"])
    for model in ("nonlinear", "passthrough"):
        out[f"plant_service_rtf_b250_{model}"] = service_rtf(model,
                                                             n_blocks=100 if quick else 400)
    return out



def service_rtf(model: str, block_ticks: int = B, n_blocks: int = 400, window: int = 8
                ) -> float:
    """Emulated s per wall s through a router and a `microvib-plant` process: a master
    publishes drive blocks with a credit window and waits for the sensor blocks."""
    import os
    import socket
    import subprocess
    import sys
    import threading

    from microvib.proto import messages as m
    from microvib.proto.codec import Codec
    from microvib.proto.credentials import role_env
    from microvib.proto.settings import link_settings
    from microvib.proto.transport import Link, query

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    rig = f"bench{os.getpid()}"
    env = {**os.environ, "MICROVIB_CONNECT": endpoint, "MICROVIB_RIG": rig,
           **role_env("plant")}
    procs = [subprocess.Popen([sys.executable, "-m", "microvib.router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        time.sleep(1.0)
        procs.append(subprocess.Popen([sys.executable, "-m", "microvib.plant_sim", "--model",
                                       model], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        # The master drives as the controller and observes the sensors as the cli role (the
        # router's access control: config/router.json5).
        with Link(link_settings("controller", rig, [endpoint]), "controller") as link, \
                Link(link_settings("cli", rig, [endpoint]), "cli") as observer:
            cond, got = threading.Condition(), [0]

            def on_sensors(_b: m.SensorBlock) -> None:
                with cond:
                    got[0] += 1
                    cond.notify()

            def wait_for(n: int) -> None:
                with cond:
                    if not cond.wait_for(lambda: got[0] >= n, timeout=30):
                        raise TimeoutError(f"plant answered {got[0]} of {n} blocks")

            observer.subscribe(link.keys.sensors, Codec(m.SensorBlock), on_sensors)
            for _ in range(300):
                try:
                    query(link.session, link.keys.plant_info, b"", 1.0)
                    break
                except TimeoutError:
                    time.sleep(0.1)
            pub, codec = link.publisher(link.keys.drive), Codec(m.DriveBlock)
            force = np.random.default_rng(0).standard_normal((block_ticks, 6))
            warm = 20
            for n in range(n_blocks + warm):
                if n == warm:
                    wait_for(warm)
                    t0 = time.perf_counter()
                wait_for(n - window + 1)  # credit: at most `window` blocks in flight
                pub.put(codec.encode(m.DriveBlock.of(seq=n, epoch=1, k0=n * block_ticks,
                                                     force_n=force)))
            wait_for(n_blocks + warm)
            wall = time.perf_counter() - t0
        return n_blocks * block_ticks / m.TICK_RATE_HZ / wall
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(10)


if __name__ == "__main__":
    import json
    import sys

    print(json.dumps(run_bench("--quick" in sys.argv), indent=1))
