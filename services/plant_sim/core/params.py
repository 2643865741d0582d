"""A Rig turned into the numeric arrays the kernels use (per-leg spread applied).

`plant_params(rig)` is deterministic: the spread is drawn from `rig.seed` (one stream for the
legs, one for the sensor misalignment, one for the sensitivities), so the linear model, the
nonlinear plant and `frf_model` all see the same legs. With `rig.spread.enabled = False`
every leg is nominal; with `rig.sensors.misalignment_rad = 0` every axis is nominal.

Static equilibrium at home: the unloading springs' preloads are solved (least squares,
minimum norm) to carry the weight; whatever they cannot carry (springs off the COM's
balance) is carried by a constant axial preload `f0` in the legs, so home is always an
equilibrium and the linearisation is taken there.

Modal damping: a rig with `[modal_damping]` gets c_modal = M Phi diag(2 zeta omega) Phi^T M
from its (K, M) at home and no leg dampers (legp's c column is zero).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from microvib.plant_sim.core.rig import Rig
from microvib.proto.messages import TICK_RATE_HZ

TICK_S = 1.0 / TICK_RATE_HZ

# column indices of PlantParams.legp
L0, K, C, MA, F0 = range(5)
# indices of PlantParams.body
MASS, GRAV, K_ES, STROKE = range(4)
# columns of PlantParams.springs
SX, SY, SZ, KS, PRELOAD, Z0 = range(6)


@dataclass(frozen=True, eq=False)
class PlantParams:
    """Numeric parameters, SI. Shapes: top_m, base_m (6, 3); legp (6, 5) columns L0 m,
    k N/m, c N s/m, mover kg, f0 N; body (4,) mass kg, g m/s^2, end-stop N/m, stroke m;
    com_m (3,); inertia_o (3, 3) about O, platform axes; springs (n_s, 6) x, y, z m,
    k N/m, preload N (upward), z at home m; kf_n_a (6,) actual force constants;
    kf_nominal_n_a; amp_w_rad_s (6,) amplifier poles; peak_force_n; channel tables (C, 3)
    pos_m, dir_true; sens_true_v_per_m_s2 (C,); sens_nominal; noise_sigma_m_s2 per sample;
    adc_lsb_v (0 when not quantising), adc_range_v; c_modal (6, 6) the modal damping
    matrix about O (N s/m, N s, N m s; zero without [modal_damping]), acting as -c_modal
    times the twist [v_O, omega] in base axes."""

    top_m: np.ndarray
    base_m: np.ndarray
    legp: np.ndarray
    body: np.ndarray
    com_m: np.ndarray
    inertia_o: np.ndarray
    springs: np.ndarray
    kf_n_a: np.ndarray
    kf_nominal_n_a: float
    amp_w_rad_s: np.ndarray
    peak_force_n: float
    pos_m: np.ndarray
    dir_nominal: np.ndarray
    dir_true: np.ndarray
    sens_true_v_per_m_s2: np.ndarray
    sens_nominal_v_per_m_s2: float
    noise_sigma_m_s2: float
    adc_lsb_v: float
    adc_range_v: float
    measure_gravity: bool
    seed: int
    dt_s: float = TICK_S
    c_modal: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))

    @property
    def n_channels(self) -> int:
        result: int = self.pos_m.shape[0]
        return result


def _spread(rng: np.random.Generator, rel: float, n: int, on: bool) -> np.ndarray:
    draw = rng.standard_normal(n)  # always drawn: toggling one field never shifts another
    return 1.0 + rel * draw if on else np.ones(n)


def _home_jacobian(top: np.ndarray, base: np.ndarray) -> np.ndarray:
    vec = top - base
    u = vec / np.linalg.norm(vec, axis=1)[:, None]
    return np.hstack([u, np.cross(top, u)])


def _preloads(rig: Rig, top: np.ndarray, base: np.ndarray, pts: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(spring preloads (n_s,) N, leg preloads f0 (6,) N) that balance gravity at home."""
    w = rig.body.mass_kg * rig.gravity_m_s2
    xc, yc, _ = rig.body.com_m
    # rows: vertical force, moment about x, moment about y (springs push up at pts)
    a = np.vstack([np.ones(len(pts)), pts[:, 1], -pts[:, 0]])
    target = np.array([w, w * yc, -w * xc])
    pre = np.linalg.lstsq(a, target, rcond=None)[0]
    residual = np.zeros(6)
    residual[2], residual[3], residual[4] = target - a @ pre  # still to carry, upward
    f0 = np.linalg.solve(_home_jacobian(top, base).T, residual)
    return pre, f0


def _sensors(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    chans = rig.channels()
    pos = np.array([c[1] for c in chans], float)
    dnom = np.array([c[2] for c in chans], float)
    n = len(chans)
    phi = np.random.default_rng([rig.seed, 2]).standard_normal((n, 3))
    phi *= rig.sensors.misalignment_rad
    dtrue = dnom + np.cross(phi, dnom)
    dtrue /= np.linalg.norm(dtrue, axis=1)[:, None]
    sp = rig.spread
    sens = rig.sensors.sensitivity_v_per_m_s2 * _spread(
        np.random.default_rng([rig.seed, 3]), sp.sensitivity_rel, n, sp.enabled)
    return pos, dnom, dtrue, sens


def modal_damping_matrix(m: np.ndarray, k: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """C = M Phi diag(2 zeta_i omega_i) Phi^T M (6, 6) for M, K (6, 6) at home and damping
    ratios zeta (6,) of the modes in ascending frequency (Phi M-normalised, as
    modes.modes_of aligns them, so a ratio per mode means the mode `microvib modes` lists)."""
    from microvib.plant_sim.core.modes import modes_of

    found = modes_of(m, k)
    phi = np.column_stack([x.shape for x in found])
    omega = 2 * np.pi * np.array([x.freq_hz for x in found])
    c = m @ phi @ np.diag(2.0 * zeta * omega) @ phi.T @ m
    result: np.ndarray = 0.5 * (c + c.T)
    return result


def _with_modal_damping(rig: Rig, p: PlantParams) -> PlantParams:
    """p with the leg dampers replaced by the rig's modal damping (p if it states none)."""
    if rig.modal_damping is None:
        return p
    from microvib.plant_sim.core.linear import mck  # (linear imports this module)

    legp = p.legp.copy()
    legp[:, C] = 0.0
    undamped = replace(p, legp=legp)
    m, _, k, _ = mck(undamped)
    return replace(undamped, c_modal=modal_damping_matrix(m, k, rig.modal_damping.zetas()))


def plant_params(rig: Rig) -> PlantParams:
    """The numeric parameters of `rig` (see PlantParams)."""
    return _with_modal_damping(rig, _base_params(rig))


def _base_params(rig: Rig) -> PlantParams:
    top, base = rig.joints()
    sp, act, lg = rig.spread, rig.actuator, rig.legs
    rng = np.random.default_rng([rig.seed, 1])
    k = lg.stiffness_n_m * _spread(rng, sp.stiffness_rel, 6, sp.enabled)
    c = lg.damping_n_s_m * _spread(rng, sp.damping_rel, 6, sp.enabled)
    kf = act.force_constant_n_a * _spread(rng, sp.force_constant_rel, 6, sp.enabled)
    bw = act.amplifier_bandwidth_hz * _spread(rng, sp.bandwidth_rel, 6, sp.enabled)
    pts = rig.unloading.points()
    pre, f0 = _preloads(rig, top, base, pts)
    legp = np.stack([np.linalg.norm(top - base, axis=1), k, c,
                     np.full(6, lg.mover_mass_kg), f0], axis=1)
    springs = np.column_stack([pts, np.full(len(pts), rig.unloading.stiffness_n_m),
                               pre, pts[:, 2]])
    pos, dnom, dtrue, sens = _sensors(rig)
    s = rig.sensors
    sigma = s.noise_density_m_s2_rthz * np.sqrt(TICK_RATE_HZ / 2.0) if s.noise else 0.0
    lsb = 2.0 * s.adc_range_v / 2**s.adc_bits if s.quantise else 0.0
    return PlantParams(
        top_m=top, base_m=base, legp=legp,
        body=np.array([rig.body.mass_kg, rig.gravity_m_s2, lg.endstop_stiffness_n_m,
                       act.stroke_m]),
        com_m=np.array(rig.body.com_m, float), inertia_o=rig.body.inertia_o_kg_m2(),
        springs=springs, kf_n_a=kf, kf_nominal_n_a=act.force_constant_n_a,
        amp_w_rad_s=2 * np.pi * bw, peak_force_n=act.peak_force_n,
        pos_m=pos, dir_nominal=dnom, dir_true=dtrue, sens_true_v_per_m_s2=sens,
        sens_nominal_v_per_m_s2=s.sensitivity_v_per_m_s2, noise_sigma_m_s2=float(sigma),
        adc_lsb_v=lsb, adc_range_v=s.adc_range_v, measure_gravity=s.measure_gravity,
        seed=rig.seed)
