"""The rig description: a frozen pydantic model and its TOML file format.

Public interface (others rely on these names):
- `Rig`: everything the plant needs (geometry, moving body, legs, unloading springs,
  actuators, sensors, per-leg spread, seed, test band). Frozen, unknown keys refused, every
  field constrained; a bad rig raises `RigError` whose lines name the field
  (`body.mass_kg: Input should be greater than 0 (got -1.0)`).
- `rig_from_dict(data)`: a checked Rig from parsed TOML (`plant_sim.rig_file.load_rig`
  reads the file: a path, `None` for the bundled paper rig, or a bundled rig's name).
- `Rig.ideal()`: the same rig with sensor noise, quantisation, misalignment and per-leg
  spread switched off (what `frf_model` is compared against).
- `rig_to_toml(rig)`: the rig as TOML text (round-trips through `load_rig`).

Damping: by default the leg dampers (`legs.damping_n_s_m`); an optional `[modal_damping]`
section (`ratio = 0.02`, or `ratios = [six values]`) replaces them by the modal damping a
modal test measured (see `ModalDamping`).

Geometry is either generated from radii and angles (`[geometry.generated]`, the paper's
layout) or given as explicit joint coordinates (`top_joints_m`, `base_joints_m`, 6 x 3 each).
Frame: O is the centre of the top plate's top surface, z up; all positions relative to O, m.

Checks that need the whole rig (singular Jacobian, sensors that cannot span six DOF) live in
`validate_rig`. Pure numpy, no files (rig_file.py reads them).
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from microvib.plant_sim.core import toml_out

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Length = Annotated[float, Field(gt=0, le=5.0)]  # m; a mm value typed as m fails here
Fraction = Annotated[float, Field(ge=0, le=0.5)]


class RigError(ValueError):
    """An invalid rig; the message has one line per bad field: `where: field: why`."""


class _Frozen(BaseModel):
    # NaN and inf are refused in every float of a rig (positions and angles included).
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class GeneratedGeometry(_Frozen):
    """Joint layout generated from circles (the paper rig's recipe).

    Base joints sit in pairs centred at `base_pair_centres_deg` (psi), at psi -/+ beta_b/2;
    the base joint at psi -/+ beta_b/2 connects to the top joint at psi -/+ (60 - beta_t/2)
    degrees. Leg order: pair by pair, minus side first (leg 1 at psi_1 - beta_b/2).
    """

    top_radius_m: Length
    base_radius_m: Length
    top_z_m: Annotated[float, Field(ge=-5, le=0)]
    base_z_m: Annotated[float, Field(ge=-5, lt=0)]
    base_pair_centres_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)
    base_separation_deg: Annotated[float, Field(ge=0, lt=120)]
    top_separation_deg: Annotated[float, Field(ge=0, lt=120)]

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """(top (6, 3), base (6, 3)) joint coordinates, m, relative to O."""
        top, base = [], []
        bb, bt = math.radians(self.base_separation_deg), math.radians(self.top_separation_deg)
        for centre in self.base_pair_centres_deg:
            psi = math.radians(centre)
            for s in (-1.0, 1.0):
                pb = psi + s * bb / 2
                pt = psi + s * (math.pi / 3 - bt / 2)
                base.append((self.base_radius_m * math.cos(pb),
                             self.base_radius_m * math.sin(pb), self.base_z_m))
                top.append((self.top_radius_m * math.cos(pt),
                            self.top_radius_m * math.sin(pt), self.top_z_m))
        return np.array(top), np.array(base)


class Geometry(_Frozen):
    """Either `generated` or both explicit joint lists (6 rows of x, y, z in m)."""

    generated: GeneratedGeometry | None = None
    top_joints_m: tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3] | None = None
    base_joints_m: tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Geometry:
        explicit = (self.top_joints_m is not None, self.base_joints_m is not None)
        if self.generated is not None and any(explicit):
            raise ValueError("give either [geometry.generated] or explicit joints, not both")
        if self.generated is None and not all(explicit):
            raise ValueError("need [geometry.generated] or both top_joints_m and base_joints_m")
        return self

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """(top (6, 3), base (6, 3)) joint coordinates at home, m, relative to O."""
        if self.generated is not None:
            return self.generated.joints()
        return np.array(self.top_joints_m, float), np.array(self.base_joints_m, float)


class Body(_Frozen):
    """The moving body (top plate + payload). Inertia about the COM, platform axes, kg m^2."""

    mass_kg: Annotated[float, Field(gt=0, le=10_000)]
    com_m: Vec3 = (0.0, 0.0, 0.0)
    inertia_com_kg_m2: Mat3

    @model_validator(mode="after")
    def _inertia(self) -> Body:
        i = np.array(self.inertia_com_kg_m2)
        if not np.allclose(i, i.T, rtol=1e-9, atol=1e-12):
            raise ValueError("inertia_com_kg_m2 must be symmetric")
        ev = np.linalg.eigvalsh(i)
        if ev.min() <= 0:
            raise ValueError(f"inertia_com_kg_m2 must be positive definite "
                             f"(eigenvalues {ev.round(6).tolist()})")
        # No triangle-inequality check: the paper rig's fitted inertia (Izz > Ixx + Iyy)
        # violates it, and a fitted parameter set must still load.
        return self

    def inertia_o_kg_m2(self) -> np.ndarray:
        """Inertia about O (parallel-axis theorem), (3, 3), kg m^2."""
        r = np.array(self.com_m)
        return np.array(self.inertia_com_kg_m2) + self.mass_kg * (r @ r * np.eye(3)
                                                                  - np.outer(r, r))


class Legs(_Frozen):
    """Per-leg spring plates (axial k, c) and the voice-coil mover mass along the leg.

    `endstop_stiffness_n_m` acts beyond +/- actuator.stroke_m of leg extension (0: report the
    end stop but do not model a contact).
    """

    stiffness_n_m: Annotated[float, Field(gt=0, le=1e8)]
    damping_n_s_m: Annotated[float, Field(ge=0, le=1e5)]
    mover_mass_kg: Annotated[float, Field(ge=0, le=100)] = 0.0
    endstop_stiffness_n_m: Annotated[float, Field(ge=0, le=1e8)] = 0.0


class Unloading(_Frozen):
    """Gravity-unloading springs: vertical forces on the platform at `points_m` (or on a
    circle), stiffness each, preloads solved so that the legs carry no static load at home.

    The spring force stays vertical (the upper end rides on a thrust bearing), so its preload
    adds tilt stiffness P * z_attach; gravity adds -m g * z_com. Attaching at the COM height
    cancels both at home (the paper rig does this).
    """

    stiffness_n_m: Annotated[float, Field(ge=0, le=1e8)]
    radius_m: Length | None = None
    angles_deg: tuple[float, ...] = (60.0, 180.0, 300.0)
    attach_z_m: Annotated[float, Field(ge=-5, le=5)] = 0.0
    points_m: tuple[Vec3, ...] | None = None

    @model_validator(mode="after")
    def _form(self) -> Unloading:
        if (self.radius_m is None) == (self.points_m is None):
            raise ValueError("give either radius_m (with angles_deg, attach_z_m) or points_m")
        if self.points_m is not None and not 1 <= len(self.points_m) <= 12:
            raise ValueError("points_m: 1 to 12 springs")
        if self.radius_m is not None and not 1 <= len(self.angles_deg) <= 12:
            raise ValueError("angles_deg: 1 to 12 springs")
        return self

    def points(self) -> np.ndarray:
        """Attachment points on the platform, (n_springs, 3), m, relative to O."""
        if self.points_m is not None:
            return np.array(self.points_m, float)
        a = np.radians(self.angles_deg)
        r = self.radius_m or 0.0
        return np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, self.attach_z_m)], 1)


class Actuator(_Frozen):
    """Current-controlled voice coil: force = Kf * i, i follows its command through a
    first-order amplifier of bandwidth f_amp; the command is clamped at the peak force.

    The drive watchdog (emulated time) trips after `watchdog_s` without fresh drive ticks and
    then ramps the force to zero over `ramp_down_s`. The defaults keep the whole sequence
    (hold, ramp, the amplifier's tail) within 100 ms of the last fresh drive tick.
    """

    force_constant_n_a: Annotated[float, Field(gt=0, le=1e4)]
    amplifier_bandwidth_hz: Annotated[float, Field(gt=0, le=1e6)]
    peak_force_n: Annotated[float, Field(gt=0, le=1e5)]
    continuous_force_n: Annotated[float, Field(gt=0, le=1e5)]
    stroke_m: Annotated[float, Field(gt=0, le=0.5)]
    max_speed_m_s: Annotated[float, Field(gt=0, le=100)]
    watchdog_s: Annotated[float, Field(gt=0, le=10)] = 0.05
    ramp_down_s: Annotated[float, Field(gt=0, le=10)] = 0.045

    @model_validator(mode="after")
    def _forces(self) -> Actuator:
        if self.continuous_force_n > self.peak_force_n:
            raise ValueError("continuous_force_n must not exceed peak_force_n")
        return self


class Accelerometer(_Frozen):
    """One (usually triaxial) accelerometer: position on the platform and its sensing axes
    (unit vectors in the platform frame; default x, y, z)."""

    name: Annotated[str, Field(min_length=1, max_length=32)]
    position_m: Vec3
    axes: Annotated[tuple[Vec3, ...], Field(min_length=1)] = (
        (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @model_validator(mode="after")
    def _unit(self) -> Accelerometer:
        for a in self.axes:
            n = math.sqrt(sum(x * x for x in a))
            if abs(n - 1.0) > 1e-6:
                raise ValueError(f"axes: {a} is not a unit vector (norm {n:.6g})")
        return self


class Sensors(_Frozen):
    """The sensor set and its acquisition chain (the same for every channel).

    What a channel measures: the kinematic acceleration of its point along its (misaligned)
    axis, including alpha x r and omega x (omega x r). IEPE sensors are AC-coupled, so the
    static 1 g is absent; with `measure_gravity` the tilt term (the change of g along a
    tilted axis) is added, as a real accelerometer would see it. Off by default.
    """

    accelerometers: tuple[Accelerometer, ...] = Field(min_length=1, max_length=64)
    sensitivity_v_per_m_s2: Annotated[float, Field(gt=0, le=100)]
    noise_density_m_s2_rthz: Annotated[float, Field(ge=0, le=1)] = 0.0
    adc_range_v: Annotated[float, Field(gt=0, le=100)] = 10.0
    adc_bits: Annotated[int, Field(ge=8, le=32)] = 24
    misalignment_rad: Annotated[float, Field(ge=0, le=0.1)] = 0.0
    noise: bool = True
    quantise: bool = True
    measure_gravity: bool = False

    @model_validator(mode="after")
    def _unique_names(self) -> Sensors:
        names = [a.name for a in self.accelerometers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:  # channel names (A1x, ...) must identify one channel each
            raise ValueError(f"accelerometers: duplicate name(s) {', '.join(dup)}")
        return self


class Spread(_Frozen):
    """Per-leg / per-channel parameter spread: relative 1-sigma, drawn once from `Rig.seed`."""

    enabled: bool = True
    stiffness_rel: Fraction = 0.0
    damping_rel: Fraction = 0.0
    force_constant_rel: Fraction = 0.0
    bandwidth_rel: Fraction = 0.0
    sensitivity_rel: Fraction = 0.0


Ratio = Annotated[float, Field(ge=0, lt=1)]


class ModalDamping(_Frozen):
    """Damping stated per mode, as a modal test gives it: `ratio` for all six modes, or
    `ratios` (six values, the modes in ascending frequency as `microvib modes` lists them).

    The plant then uses C = M Phi diag(2 zeta_i omega_i) Phi^T M (Phi the M-normalised modes
    of (K, M) at home, spread included) as a constant viscous generalised force -C twist
    about O, INSTEAD of the leg dampers (legs.damping_n_s_m and spread.damping_rel are then
    not applied), in the nonlinear and the linear model alike.
    """

    ratio: Ratio | None = None
    ratios: tuple[Ratio, Ratio, Ratio, Ratio, Ratio, Ratio] | None = None

    @model_validator(mode="after")
    def _one_form(self) -> ModalDamping:
        if (self.ratio is None) == (self.ratios is None):
            raise ValueError("give either ratio (all modes) or ratios (six values)")
        return self

    def zetas(self) -> np.ndarray:
        """The damping ratio of each mode (6,), ascending frequency."""
        if self.ratios is not None:
            return np.array(self.ratios, float)
        return np.full(6, float(self.ratio or 0.0))


class Rig(_Frozen):
    """A complete rig. See the module docstring and `rigs/paper.toml` for the file format."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
    description: str = ""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    gravity_m_s2: Annotated[float, Field(ge=0, le=30)] = 9.80665
    band_hz: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] = (5.0, 300.0)
    geometry: Geometry
    body: Body
    legs: Legs
    unloading: Unloading
    actuator: Actuator
    sensors: Sensors
    spread: Spread = Spread()
    modal_damping: ModalDamping | None = None

    @field_validator("band_hz")
    @classmethod
    def _band(cls, band: tuple[float, float]) -> tuple[float, float]:
        if not band[0] < band[1] < 2500.0:  # a field validator: the error names band_hz
            raise ValueError("need f_min < f_max < 2500 Hz (Nyquist at 5 kHz)")
        return band

    def ideal(self) -> Rig:
        """This rig without sensor noise, quantisation, misalignment and per-leg spread."""
        sensors = self.sensors.model_copy(
            update={"noise": False, "quantise": False, "misalignment_rad": 0.0})
        spread = self.spread.model_copy(update={"enabled": False})
        return self.model_copy(update={"sensors": sensors, "spread": spread})

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """(top (6, 3), base (6, 3)) joint coordinates at home, m, relative to O."""
        return self.geometry.joints()

    def channels(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """Nominal channel table: (name, position (3,) m, direction (3,)) in order."""
        out = []
        for acc in self.sensors.accelerometers:
            for n, axis in enumerate(acc.axes):
                suffix = "xyz"[n] if len(acc.axes) == 3 and n < 3 else str(n + 1)
                out.append((f"{acc.name}{suffix}", np.array(acc.position_m),
                            np.array(axis)))
        return out


# --- whole-rig checks ---------------------------------------------------------------------

MAX_COND = 1e6


def channel_matrix(rig: Rig) -> np.ndarray:
    """(n_channels, 6): channel reading per unit [a_O, alpha] (rigid body, small motion)."""
    rows = [np.hstack([d, np.cross(r, d)]) for _, r, d in rig.channels()]
    return np.array(rows)


def _home_jacobian(rig: Rig) -> np.ndarray:
    top, base = rig.joints()
    legs = top - base
    u = legs / np.linalg.norm(legs, axis=1)[:, None]
    return np.hstack([u, np.cross(top, u)])


def validate_rig(rig: Rig) -> list[tuple[str, str]]:
    """Whole-rig numerical checks: a list of (field, message), empty when the rig is fine."""
    problems = []
    top, base = rig.joints()
    if np.min(np.linalg.norm(top - base, axis=1)) < 1e-3:
        problems.append(("geometry", "a leg is shorter than 1 mm"))
    elif np.linalg.cond(_home_jacobian(rig)) > MAX_COND:
        problems.append(("geometry", "the Jacobian at home is singular "
                         f"(condition number > {MAX_COND:g}): the legs cannot hold 6 DOF"))
    s = channel_matrix(rig)
    if s.shape[0] < 6 or np.linalg.matrix_rank(s, tol=1e-9 * np.abs(s).max()) < 6:
        problems.append(("sensors.accelerometers",
                         "the channels cannot span six DOF (rank < 6)"))
    elif np.linalg.cond(s) > MAX_COND:
        problems.append(("sensors.accelerometers", "the channels barely span six DOF "
                         f"(condition number > {MAX_COND:g})"))
    return problems


def check_rig(rig: Rig, where: str = "rig") -> Rig:
    """The rig if `validate_rig` finds nothing, else RigError naming every bad field."""
    problems = validate_rig(rig)
    if problems:
        raise RigError("\n".join(f"{where}: {f}: {msg}" for f, msg in problems))
    return rig


def rig_from_dict(data: dict, where: str = "rig") -> Rig:
    """Validate a dict (parsed TOML) into a checked Rig, or raise RigError."""
    from microvib.proto.settings import format_validation_error

    try:
        rig = Rig.model_validate(data)
    except ValidationError as exc:
        raise RigError(format_validation_error(exc, where)) from None
    return check_rig(rig, where)


def rig_to_toml(rig: Rig) -> str:
    """The rig as TOML text (defaults included); `rig_file.load_rig` reads it back to an
    equal Rig."""
    return toml_out.dumps(rig.model_dump(mode="json", exclude_none=True))
