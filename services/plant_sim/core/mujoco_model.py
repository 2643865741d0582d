"""An independent MuJoCo model of the hexapod, generated from the same rig description.

It stands in for the paper's virtual prototype (Section 3.2): eq. (9) forces drive it and
its acceleration at O is compared with the target and with our own plant. Only the rig's
numbers are shared with our plant; kinematics, rigid-body dynamics, gravity and
integration are MuJoCo's.

Modelling choices and why:
- Legs are spatial tendons, not leg bodies closed with equality constraints. A leg is a
  Hooke joint at the base, a prismatic stage (spring plates + voice coil) and a ball joint
  at the top; with massless links such a U-P-S chain is a two-force member, pushing or
  pulling only along the line between its joint centres. A spatial tendon from the base
  site b_i to the platform site a_i is exactly that: length |a_i - b_i| at any pose,
  moment arms J_i, and stiffness k, damping c and a motor acting along it. No closed
  kinematic chain remains. MuJoCo's equality constraints are soft (solref/solimp): at
  micro-vibration amplitudes (1e-3 m/s^2 at 120 Hz is a 2 nm motion) their compliance would
  be the largest error in the model.
- The actuator movers slide along the legs: the tendon `armature` adds m_a (dL/dt)^2 / 2 to
  the kinetic energy, i.e. M += m_a J^T J (paper-rig erratum 5). Their weight is not
  modelled (static, carried by the plates; the rig's preloads count the body only).
- The platform hangs on three world-aligned slides and three hinges (X, Y, Z, the last
  about the body z axis), not a free joint: the paper rig's fitted inertia violates the
  rigid-body triangle inequality (Ixx + Iyy < Izz), which MuJoCo refuses for a body, and
  the excess can then ride as armature on the z hinge (`split_inertia`). At micro
  amplitudes (rotations below 1e-6 rad) the hinge chain is far from gimbal lock and the
  armature acts about the body axis to 1e-6.
- Unloading springs push vertically whatever the platform does (their upper end rides on a
  thrust bearing), so a preload P gives tilt stiffness P z_attach and no lateral stiffness.
  Each is a spatial tendon from its platform site to an anchor `SPRING_ANCHOR_M` (1 km)
  straight above, with stiffness k about the home length and a constant motor force for
  the preload: the residual lateral stiffness P / 1 km (0.13 N/m against about 4000 N/m
  from the legs) is negligible. Preloads are solved as the rig prescribes
  (`static_preloads_n`): the springs carry what they can, the legs the rest.
- The amplifier (current loop) is a first-order filter on each leg motor (dyntype `filter`,
  force = act, d act/dt = (ctrl - act) / tau); tau = 0 gives an ideal force motor.
  (`filterexact` under RK4 lost 3.5 % of amplitude at 120 Hz here; `filter` is integrated
  by the RK4 stages with the mechanics and converges.)

Integration: MuJoCo's RK4, the force command held over each 5 kHz tick (zero-order hold,
like the EL47xx outputs), with enough sub-steps per tick that the step is no longer than
the amplifier's time constant (2 for the paper rig's 1 kHz amplifier: converged to 3e-5). The
acceleration at O: linear from the slides' qacc (O is the body origin, slides are world
axes), angular from a frameangacc sensor at O (world frame = base frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from microvib.plant_sim.core.rig import Rig

SPRING_ANCHOR_M = 1000.0  # height of the unloading springs' anchors above their sites, m


@dataclass(frozen=True)
class MjRigSpec:
    """Everything the MJCF needs, in SI, base frame {B} with origin O at home, z up.

    top_joints_m (6, 3): ball joint centres a_i relative to O (platform frame at home).
    base_joints_m (6, 3): universal joint centres b_i. leg_*: per leg (6,).
    com_m (3,): COM relative to O. inertia_com_kg_m2 (3, 3): inertia about the COM.
    spring_top_m, spring_base_m (S, 3): unloading spring ends on the platform and the fixed
    anchor. spring_tension_n (S,): spring force at home, positive pulling the ends together.
    leg_preload_n (6,) or None: constant axial leg force at home (extending), for weight the
    springs cannot carry. amp_tau_s: amplifier time constant (0: an ideal force source).
    """

    top_joints_m: np.ndarray
    base_joints_m: np.ndarray
    mass_kg: float
    com_m: np.ndarray
    inertia_com_kg_m2: np.ndarray
    leg_stiffness_n_m: np.ndarray
    leg_damping_n_s_m: np.ndarray
    mover_mass_kg: np.ndarray
    spring_top_m: np.ndarray
    spring_base_m: np.ndarray
    spring_stiffness_n_m: np.ndarray
    spring_tension_n: np.ndarray
    leg_preload_n: np.ndarray | None = None
    gravity_m_s2: float = 9.80665
    amp_tau_s: float = 0.0
    timestep_s: float = 2e-4


def _is_rigid_body_inertia(inertia: np.ndarray, rel_margin: float = 1e-9) -> bool:
    principal = np.linalg.eigvalsh(inertia)
    return bool(principal[0] > 0 and principal[0] + principal[1] >= principal[2] * (1 + rel_margin))


def split_inertia(inertia_kg_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(body inertia (3, 3), hinge armature (3,)) whose sum is `inertia_kg_m2` (3, 3).

    A rigid body's principal moments obey A + B >= C; MuJoCo refuses others. A fitted rig
    need not obey it (the paper rig: Ixx + Iyy = 0.4249 < Izz = 0.4633 kg m^2), so the
    smallest excess on the axis of the largest diagonal moment moves to that hinge's
    armature: armature adds to the generalised mass of that rotation only, exactly the
    missing rotary inertia at micro-vibration amplitudes.
    """
    inertia = 0.5 * (np.asarray(inertia_kg_m2, dtype=float) + np.asarray(inertia_kg_m2).T)
    armature = np.zeros(3)
    if _is_rigid_body_inertia(inertia):
        return inertia, armature
    axis = int(np.argmax(np.diag(inertia)))
    lo, hi = 0.0, float(inertia[axis, axis])
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        armature[axis] = mid
        lo, hi = (lo, mid) if _is_rigid_body_inertia(inertia - np.diag(armature)) else (mid, hi)
    armature[axis] = hi
    if not _is_rigid_body_inertia(inertia - np.diag(armature)):
        raise ValueError("inertia_com_kg_m2: not positive definite, cannot build a MuJoCo body")
    return inertia - np.diag(armature), armature


def _v(x: np.ndarray) -> str:
    return " ".join(f"{float(c):.17g}" for c in np.ravel(x))


def _tendon(name: str, s0: str, s1: str, k: float, c: float, l0: float, arm: float) -> str:
    return (
        f'  <spatial name="{name}" stiffness="{k:.17g}" damping="{c:.17g}" '
        f'springlength="{l0:.17g}" armature="{arm:.17g}">\n'
        f'   <site site="{s0}"/><site site="{s1}"/>\n  </spatial>'
    )


def _platform_xml(spec: MjRigSpec) -> list[str]:
    """The platform body: slides + hinges, inertia (excess on the hinges), sites."""
    inertia, armature = split_inertia(spec.inertia_com_kg_m2)
    out = ['  <body name="platform" pos="0 0 0">']
    out += [f'   <joint name="{n}" type="slide" axis="{a}"/>'
            for n, a in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))]
    out += [f'   <joint name="{n}" type="hinge" axis="{a}" armature="{arm:.17g}"/>'
            for (n, a), arm in zip((("rx", "1 0 0"), ("ry", "0 1 0"), ("rz", "0 0 1")),
                                   armature, strict=True)]
    full = np.array([inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1],
                     inertia[0, 2], inertia[1, 2]])
    out.append(f'   <inertial pos="{_v(spec.com_m)}" mass="{spec.mass_kg:.17g}" '
               f'fullinertia="{_v(full)}"/>')
    out.append('   <site name="O" pos="0 0 0"/>')
    out += [f'   <site name="a{i + 1}" pos="{_v(a)}"/>' for i, a in enumerate(spec.top_joints_m)]
    out += [f'   <site name="st{i + 1}" pos="{_v(a)}"/>' for i, a in enumerate(spec.spring_top_m)]
    return [*out, "  </body>"]


def _tendons_xml(spec: MjRigSpec) -> list[str]:
    """Six legs (plates k, c, mover armature) and the unloading springs."""
    out = []
    preload = np.zeros(6) if spec.leg_preload_n is None else np.asarray(spec.leg_preload_n)
    for i in range(6):
        k = float(spec.leg_stiffness_n_m[i])
        # the plates' rest length: a preload f0 extends, k (L - L0) = -f0 at home
        rest = float(np.linalg.norm(spec.top_joints_m[i] - spec.base_joints_m[i]))
        rest += float(preload[i]) / k
        out.append(_tendon(f"leg{i + 1}", f"b{i + 1}", f"a{i + 1}", k,
                           float(spec.leg_damping_n_s_m[i]), rest, float(spec.mover_mass_kg[i])))
    for s in range(len(spec.spring_top_m)):
        length = float(np.linalg.norm(spec.spring_top_m[s] - spec.spring_base_m[s]))
        out.append(_tendon(f"unload{s + 1}", f"sb{s + 1}", f"st{s + 1}",
                           float(spec.spring_stiffness_n_m[s]), 0.0, length, 0.0))
    return out


def _actuators_xml(spec: MjRigSpec) -> list[str]:
    """Leg motors (ctrl 0-5, through the amplifier filter) and spring preloads (ctrl 6-)."""
    if spec.amp_tau_s > 0:
        motor = f'dyntype="filter" dynprm="{spec.amp_tau_s:.17g}" gainprm="1" biastype="none"'
        out = [f'  <general name="leg{i + 1}" tendon="leg{i + 1}" {motor}/>' for i in range(6)]
    else:
        out = [f'  <motor name="leg{i + 1}" tendon="leg{i + 1}" gear="1"/>' for i in range(6)]
    # the springs' preloads: constant forces on their tendons (ctrl set in reset)
    out += [f'  <motor name="preload{s + 1}" tendon="unload{s + 1}" gear="1"/>'
            for s in range(len(spec.spring_top_m))]
    return out


def build_mjcf(spec: MjRigSpec) -> str:
    """The MJCF text of the hexapod described by `spec`."""
    world = [f'  <site name="b{i + 1}" pos="{_v(b)}"/>' for i, b in enumerate(spec.base_joints_m)]
    world += [f'  <site name="sb{i + 1}" pos="{_v(b)}"/>' for i, b in enumerate(spec.spring_base_m)]
    return "\n".join([
        '<mujoco model="microvib-hexapod">',
        f' <option timestep="{spec.timestep_s:.17g}" integrator="RK4" '
        f'gravity="0 0 {-spec.gravity_m_s2:.17g}">',
        '  <flag contact="disable"/>',
        ' </option>',
        ' <worldbody>', *world, *_platform_xml(spec), ' </worldbody>',
        ' <tendon>', *_tendons_xml(spec), ' </tendon>',
        ' <actuator>', *_actuators_xml(spec), ' </actuator>',
        ' <sensor><frameangacc name="alpha_o" objtype="site" objname="O"/></sensor>',
        '</mujoco>',
    ])


class MujocoHexapod:
    """The MuJoCo hexapod stepped tick by tick with held leg force commands.

    `step_block(force_cmd_n (B, 6), accel_out (B, 6))`: accel_out[b] is the acceleration of O
    at the start of tick b (m/s^2 then rad/s^2, base frame) with command force_cmd_n[b] set
    (an ideal motor applies it at once; through the amplifier the force is the filter state,
    i.e. commands up to b - 1), then the model advances one tick with the command held.
    The model starts at its static equilibrium (home: the preloads carry the weight).
    """

    def __init__(self, spec: MjRigSpec, substeps: int | None = None) -> None:
        if substeps is None:
            substeps = max(1, int(np.ceil(spec.timestep_s / spec.amp_tau_s - 1e-9))
                           if spec.amp_tau_s > 0 else 1)
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.spec = spec
        self.substeps = substeps
        self.tick_s = spec.timestep_s
        sub = MjRigSpec(**{**spec.__dict__, "timestep_s": spec.timestep_s / substeps})
        self.xml = build_mjcf(sub)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.reset()

    def reset(self) -> None:
        """Back to rest at the static equilibrium, actuator states zero."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.ctrl[6:] = -np.asarray(self.spec.spring_tension_n)  # tension shortens
        self.equilibrium_residual_n = self._settle_static()
        mujoco.mj_forward(self.model, self.data)

    def _net_force(self) -> np.ndarray:
        """Net generalised force (nv,) at rest at the current pose: M qacc."""
        d = self.data
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        out = np.zeros(self.model.nv)
        mujoco.mj_mulM(self.model, d, out, d.qacc)
        return out

    def _settle_static(self, tol_n: float = 1e-11, max_iter: int = 20) -> float:
        """Newton on the pose until the net force at rest is (near) zero; returns it, N."""
        force = self._net_force()
        for _ in range(max_iter):
            if np.max(np.abs(force)) < tol_n:
                break
            stiffness, _, _ = self.linearize()
            dq = np.linalg.solve(stiffness, force)
            mujoco.mj_integratePos(self.model, self.data.qpos, dq, 1.0)
            force = self._net_force()
        return float(np.max(np.abs(force)))

    def linearize(self, eps: float = 1e-7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, C, M), each (6, 6), of the platform's joints at the current pose, at rest.

        Actuator forces count as applied forces (the preload motors' moment arms change
        with the pose: that is the springs' tilt stiffness); the legs' amplifier states are
        held, so C holds only the leg damping.

        Coordinates: the joints, translation of O (world) and X-Y-Z rotation angles, which
        at home are the rig's q = [x y z rx ry rz] to first order.
        """
        nv = self.model.nv
        dfdq, dfdv, dfda = (np.zeros((nv, nv)) for _ in range(3))
        qpos = self.data.qpos.copy()
        self.data.qvel[:] = 0.0
        self.data.qacc[:] = 0.0
        integrator = self.model.opt.integrator
        # mjd_inverseFD refuses RK4; inverse dynamics do not depend on the integrator
        self.model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        try:
            mujoco.mjd_inverseFD(self.model, self.data, eps, True, dfdq, dfdv, dfda,
                                 None, None, None, None)
        finally:
            self.model.opt.integrator = integrator
        self.data.qpos[:] = qpos
        return dfdq.T.copy(), dfdv.T.copy(), dfda.T.copy()

    def natural_frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies (6,), ascending, from the linearisation."""
        stiffness, _, mass = self.linearize()
        lam = np.linalg.eigvals(np.linalg.solve(mass, stiffness))
        return np.sort(np.sqrt(np.abs(lam.real))) / (2.0 * np.pi)

    def accel_at_o(self, out: np.ndarray) -> None:
        """Acceleration of O (6,) at the current (forwarded) state, base frame.

        Linear: the world-fixed slide joints' qacc (O is the body origin). Angular: the
        frameangacc sensor at O (world frame), not the hinge qacc (Euler-angle rates).
        """
        out[:3] = self.data.qacc[:3]
        out[3:] = self.data.sensordata[:3]

    def step_block(self, force_cmd_n: np.ndarray, accel_out: np.ndarray) -> None:
        """Advance len(force_cmd_n) ticks; see the class docstring for shapes."""
        m, d = self.model, self.data
        for b in range(force_cmd_n.shape[0]):
            d.ctrl[:6] = force_cmd_n[b]
            mujoco.mj_forward(m, d)
            self.accel_at_o(accel_out[b])
            for _ in range(self.substeps):
                mujoco.mj_step(m, d)


def static_preloads_n(points_m: np.ndarray, top_m: np.ndarray, base_m: np.ndarray,
                      mass_kg: float, com_m: np.ndarray, gravity_m_s2: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(spring forces (S,) N upward at points_m (S, 3), leg preloads (6,) N) holding the
    weight at home, so that home is the static equilibrium.

    The springs take what they can in the minimum-norm least-squares sense (total weight and
    the moments about x and y: sum P = m g, sum P s_y = m g c_y, sum P s_x = m g c_x); the
    legs carry the rest as constant axial preloads (J^T f0 = remaining wrench).
    """
    pts = np.asarray(points_m, dtype=float)
    a = np.vstack([np.ones(len(pts)), pts[:, 1], pts[:, 0]])
    w = mass_kg * gravity_m_s2
    b = np.array([w, w * com_m[1], w * com_m[0]])
    springs = np.linalg.lstsq(a, b, rcond=None)[0]
    fz, mx_sy, my_sx = b - a @ springs
    wrench = np.array([0.0, 0.0, fz, mx_sy, -my_sx, 0.0])  # upward force, moments about O
    u = top_m - base_m
    u = u / np.linalg.norm(u, axis=1)[:, None]
    jac = np.hstack([u, np.cross(top_m, u)])
    return springs, np.linalg.solve(jac.T, wrench)


def spec_from_rig(rig: Rig, tick_s: float = 2e-4, amplifier: bool = True) -> MjRigSpec:
    """The MuJoCo spec of a `microvib.plant_sim.core.rig.Rig` (nominal legs, no spread).

    amplifier False: ideal force motors (no first-order current loop).
    """
    top, base = rig.joints()
    body, legs, unl = rig.body, rig.legs, rig.unloading
    com = np.array(body.com_m, dtype=float)
    pts = unl.points()
    preload, leg_preload = static_preloads_n(pts, top, base, body.mass_kg, com,
                                             rig.gravity_m_s2)
    bandwidth = rig.actuator.amplifier_bandwidth_hz
    return MjRigSpec(
        top_joints_m=top, base_joints_m=base, mass_kg=body.mass_kg, com_m=com,
        inertia_com_kg_m2=np.array(body.inertia_com_kg_m2, dtype=float),
        leg_stiffness_n_m=np.full(6, legs.stiffness_n_m),
        leg_damping_n_s_m=np.full(6, legs.damping_n_s_m),
        mover_mass_kg=np.full(6, legs.mover_mass_kg),
        spring_top_m=pts, spring_base_m=pts + np.array([0.0, 0.0, SPRING_ANCHOR_M]),
        spring_stiffness_n_m=np.full(len(pts), unl.stiffness_n_m), spring_tension_n=preload,
        leg_preload_n=leg_preload,
        gravity_m_s2=rig.gravity_m_s2,
        amp_tau_s=1.0 / (2.0 * np.pi * bandwidth) if amplifier else 0.0, timestep_s=tick_s,
    )
