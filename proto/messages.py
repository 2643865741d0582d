"""Every message that crosses a process boundary.

Conventions (see proto/README.md for the full contract):
- Time is the controller's tick counter k (int64); fs = TICK_RATE_HZ, t = k / fs. Block
  messages carry `k0` (first tick) and `n_ticks` (B); a block covers ticks [k0, k0 + B).
- Sample arrays travel as raw little-endian float64 bytes, row-major, with their shape given
  by the message's integer fields (never as lists: lists cost ten times more to code). Build
  a block with its `of(...)` constructor from arrays and read it with its `*_array()`
  accessors; nothing else touches the bytes (proto/arrays.py).
- SI units inside: N, m, s, m/s^2, rad/s^2, V. Operator units (mg, mrad/s^2) never travel.
- Every message has `schema` (must equal SCHEMA_VERSION; the default when building one) and
  a tag; each topic carries one closed union, decoded once with a Decoder built at start-up.
- States travel as their names; they decode to the enums of proto/states.py.
- Evolution: new fields are appended with defaults; removing or retyping one bumps
  SCHEMA_VERSION.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
import numpy as np
from msgspec import Meta, Struct

from microvib.proto.arrays import pack, view
from microvib.proto.states import Io, Runtime, Seq

SCHEMA_VERSION = 1
TICK_RATE_HZ = 5000
TICK_S = 1.0 / TICK_RATE_HZ
N_LEGS = 6
N_DOF = 6
AXES = ("x", "y", "z", "rx", "ry", "rz")

NonNegInt = Annotated[int, Meta(ge=0)]
# A block's first tick: int64, non-negative, and far enough below 2^63 that k0 + n_ticks and
# the receivers' arithmetic (HDF5 int64 indices) never overflow. A forged k0 near 2^63
# (msgspec alone accepts up to 2^64 - 1) is refused at decode.
MAX_TICK = 2**62
# A controller counts its ticks from 0 in every session: a block of a session other than the
# one followed may be a new controller's first only near tick 0 (10 min) and with a real
# session id; anything else is stray or forged (the plant and the DAQ refuse it alike).
NEW_SESSION_MAX_K0 = 600 * TICK_RATE_HZ


def may_start_session(session: int, k0: int) -> bool:
    """Whether a block of `session` starting at tick `k0` may begin a new controller session."""
    return session != 0 and k0 <= NEW_SESSION_MAX_K0
Tick = Annotated[int, Meta(ge=0, le=MAX_TICK)]
# A controller session: a random 63-bit id drawn at process start (never 0; 0 = unknown).
SessionId = Annotated[int, Meta(ge=0, le=2**63 - 1)]
# A plant session: the plant process's zenoh zid in hex ("" = unknown).
PlantSession = Annotated[str, Meta(max_length=64, pattern=r"^[0-9a-f]*$")]
BlockTicks = Annotated[int, Meta(ge=1, le=50_000)]
Vec3 = Annotated[list[float], Meta(min_length=3, max_length=3)]


# Subclasses repeat frozen=True: msgspec inherits it, but dataclass_transform (PEP 681),
# which type checkers follow, does not (msgspec/msgspec#657).
class _Msg(Struct, frozen=True, forbid_unknown_fields=True, tag_field="type", kw_only=True):
    """Base of every wire message: the tag names the type, `schema` the contract version."""

    schema: int = SCHEMA_VERSION


# --- the control loop: controller -> plant -> daq -> controller -----------------------------


class DriveBlock(_Msg, frozen=True, tag="drive"):
    """Leg force commands for ticks [k0, k0 + n_ticks). Published by the controller only.

    force_n: float64 (n_ticks, 6), N, positive extends the leg. `seq` counts blocks from 0
    since the controller started; `epoch` grows (the controller's start time in ms, plus one
    per I/O bring-up after a lost plant), so a plant can tell a restarted controller from
    a stale block of an old session.
    realtime: True when the controller paces on the wall clock. In fast and step pacing the
    controller holds emulated time while it is idle, so a pause in drive blocks is not a
    lost master there; only the controller's liveliness token going away is.
    session: the controller process's random id (proto/README.md, "Session identity"):
    ticks and epochs are compared only within one session, so a restarted controller, one
    whose wall clock is behind its predecessor's, never collides with an old one.
    motion: how many motions (identify, start, jog) this session has begun; a plant whose
    watchdog tripped applies no force until a block of a newer motion comes (rule 4).
    """

    seq: NonNegInt
    epoch: NonNegInt
    k0: Tick
    n_ticks: BlockTicks
    force_n: bytes
    realtime: bool = False
    session: SessionId = 0
    motion: NonNegInt = 0

    @classmethod
    def of(cls, *, seq: int, epoch: int, k0: int, force_n: np.ndarray,
           realtime: bool = False, session: int = 0, motion: int = 0) -> DriveBlock:
        """A block from its forces, (n_ticks, 6) N."""
        return cls(seq=seq, epoch=epoch, k0=k0, n_ticks=len(force_n),
                   force_n=pack(force_n, (len(force_n), N_LEGS), "force_n"), realtime=realtime,
                   session=session, motion=motion)

    def force_n_array(self) -> np.ndarray:
        """(n_ticks, 6) leg forces, N (read-only)."""
        return view(self.force_n, (self.n_ticks, N_LEGS), "force_n")


class SensorBlock(_Msg, frozen=True, tag="sensors"):
    """Raw sensor channels for ticks [k0, k0 + n_ticks). Published by the plant (or driver).

    volts: float64 (n_ticks, n_channels), V, channel order as in PlantInfo.channels.
    force_applied_n: float64 (n_ticks, 6), N, the force the actuators actually produced
    (after amplifier dynamics and saturation); empty bytes if the rig cannot measure it.
    Flags are bit masks over legs (bit j = leg j + 1).
    accel6_true: float64 (n_ticks, 6), the true noise-free [ax, ay, az] m/s^2,
    [alpha_x, alpha_y, alpha_z] rad/s^2 at O in platform axes (as the DAQ's accel6: the
    sensors ride on the platform), the same ticks as volts; a verification dataset from a
    simulated plant, empty bytes from one that does not know it (hardware).
    watchdog_tripped is also set while the plant holds its safe state after a trip (rule 4).
    drive_session: the `session` of the drive blocks the plant follows (0 before any).
    plant_session: the session id of the plant process that made the block (its zenoh
    zid, as in its PlantStatus; "" unknown): a DAQ reduces only the blocks of the plant
    session whose description it holds, so a swapped plant's channels are never read
    through its predecessor's table ("Plant identity" in proto/README.md).
    """

    seq: NonNegInt
    k0: Tick
    n_ticks: BlockTicks
    n_channels: Annotated[int, Meta(ge=1, le=256)]
    volts: bytes
    force_applied_n: bytes = b""
    saturated_legs: NonNegInt = 0
    endstop_legs: NonNegInt = 0
    watchdog_tripped: bool = False
    free_running: bool = False
    drive_epoch: NonNegInt = 0
    accel6_true: bytes = b""
    drive_session: SessionId = 0
    plant_session: PlantSession = ""

    @classmethod
    def of(cls, *, seq: int, k0: int, volts: np.ndarray,
           force_applied_n: np.ndarray | None = None, accel6_true: np.ndarray | None = None,
           saturated_legs: int = 0, endstop_legs: int = 0, watchdog_tripped: bool = False,
           free_running: bool = False, drive_epoch: int = 0,
           drive_session: int = 0, plant_session: str = "") -> SensorBlock:
        """A block from its channels, (n_ticks, n_channels) V, and the optional arrays."""
        n, c = np.shape(volts)
        return cls(seq=seq, k0=k0, n_ticks=n, n_channels=c, volts=pack(volts, (n, c), "volts"),
                   force_applied_n=b"" if force_applied_n is None
                   else pack(force_applied_n, (n, N_LEGS), "force_applied_n"),
                   accel6_true=b"" if accel6_true is None
                   else pack(accel6_true, (n, N_DOF), "accel6_true"),
                   saturated_legs=saturated_legs, endstop_legs=endstop_legs,
                   watchdog_tripped=watchdog_tripped, free_running=free_running,
                   drive_epoch=drive_epoch, drive_session=drive_session,
                   plant_session=plant_session)

    def volts_array(self) -> np.ndarray:
        """(n_ticks, n_channels) channel voltages, V (read-only)."""
        return view(self.volts, (self.n_ticks, self.n_channels), "volts")

    def force_applied_n_array(self) -> np.ndarray | None:
        """(n_ticks, 6) applied leg forces, N, or None when the plant does not report them."""
        if not self.force_applied_n:
            return None
        return view(self.force_applied_n, (self.n_ticks, N_LEGS), "force_applied_n")

    def accel6_true_array(self) -> np.ndarray | None:
        """(n_ticks, 6) true acceleration at O, platform axes, SI; None from hardware."""
        if not self.accel6_true:
            return None
        return view(self.accel6_true, (self.n_ticks, N_DOF), "accel6_true")


class Accel6Block(_Msg, frozen=True, tag="accel6"):
    """6-DOF acceleration at O for ticks [k0, k0 + n_ticks). Published by the DAQ.

    accel: float64 (n_ticks, 6): [ax, ay, az] m/s^2, [alpha_x, alpha_y, alpha_z] rad/s^2.
    valid is False when the healthy channels no longer span six DOF: the controller aborts.
    session: the sensor block's drive_session (a controller ignores another session's);
    plant_tripped: the sensor block's watchdog_tripped (the plant holds zero force).
    plant_session: the sensor block's plant_session. A block of a plant session other than
    the one the DAQ's table describes is not reduced: zeros, valid False, stamped with that
    session, so that the controller learns of a swapped plant from its first block.
    """

    seq: NonNegInt
    k0: Tick
    n_ticks: BlockTicks
    accel: bytes
    valid: bool = True
    excluded_channels: list[int] = []
    cond: float = 0.0
    source_seq: NonNegInt = 0
    session: SessionId = 0
    plant_tripped: bool = False
    plant_session: PlantSession = ""

    @classmethod
    def of(cls, *, seq: int, k0: int, accel: np.ndarray, valid: bool = True,
           excluded_channels: list[int] | None = None, cond: float = 0.0,
           source_seq: int = 0, session: int = 0, plant_tripped: bool = False,
           plant_session: str = "") -> Accel6Block:
        """A block from its 6-DOF acceleration, (n_ticks, 6) SI."""
        return cls(seq=seq, k0=k0, n_ticks=len(accel),
                   accel=pack(accel, (len(accel), N_DOF), "accel"), valid=valid,
                   excluded_channels=list(excluded_channels or []), cond=cond,
                   source_seq=source_seq, session=session, plant_tripped=plant_tripped,
                   plant_session=plant_session)

    def accel_array(self) -> np.ndarray:
        """(n_ticks, 6) acceleration at O, SI (read-only)."""
        return view(self.accel, (self.n_ticks, N_DOF), "accel")


# --- plant description (queryable plant/info) ----------------------------------------------


class ChannelInfo(Struct, frozen=True, forbid_unknown_fields=True):
    """One accelerometer channel: where it is, what it measures, how it converts.

    position_m: sensor location relative to O in the platform frame, m.
    direction: unit vector of the sensing axis in the platform frame.
    sensitivity_v_per_m_s2: V per m/s^2. range_v: ADC full scale +/-, V. bits: ADC bits.
    noise_density_m_s2_rthz: sensor noise density, (m/s^2)/sqrt(Hz) (0 if unknown).
    sensitivity_tol_rel: standard uncertainty of the sensitivity, relative (0 if unknown).
    alignment_tol_rad: standard uncertainty of each of the two tilt angles of the sensing
    axis away from `direction`, rad (0 if unknown).
    """

    name: str
    position_m: Vec3
    direction: Vec3
    sensitivity_v_per_m_s2: Annotated[float, Meta(gt=0)]
    range_v: Annotated[float, Meta(gt=0)]
    bits: Annotated[int, Meta(ge=1, le=32)]
    noise_density_m_s2_rthz: Annotated[float, Meta(ge=0)] = 0.0
    sensitivity_tol_rel: Annotated[float, Meta(ge=0)] = 0.0
    alignment_tol_rad: Annotated[float, Meta(ge=0)] = 0.0


class LegLimits(Struct, frozen=True, forbid_unknown_fields=True):
    """Actuator limits, same for every leg. Forces in N, stroke in m (+/-), speed in m/s."""

    peak_force_n: Annotated[float, Meta(gt=0)]
    continuous_force_n: Annotated[float, Meta(gt=0)]
    stroke_m: Annotated[float, Meta(gt=0)]
    max_speed_m_s: Annotated[float, Meta(gt=0)]


class ModeInfo(Struct, frozen=True, forbid_unknown_fields=True):
    """One natural mode of the rig at home: frequency (Hz), the DOF that holds most of its
    kinetic energy (x, y, z, rx, ry, rz) and a Table 1-style description."""

    n: int
    freq_hz: float
    dominant: str
    description: str


class PlantInfo(_Msg, frozen=True, tag="plant_info"):
    """The reply of plant/info: enough for the DAQ and controller to work with any plant.

    jacobian: float64 (6, 6), row i = [u_i, a_i x u_i] at home (leg rate per pose rate).
    band_hz: the rig's usable test band [f_min, f_max], Hz.
    rig_toml: the full rig description as the plant loaded it (for recordings).
    modes: the rig's six natural modes at home, if the plant knows them (a model does; a
    hardware driver may leave this empty or report measured ones).
    model_m / model_c / model_k: the rig's linear model at home in pose coordinates about
    O, float64 (6, 6) little-endian each: M (kg, kg m, kg m^2), C (N s/m ...), K (N/m ...)
    with M qdd + C qd + K q = J^T f for leg forces f (N); empty when unknown. The
    controller predicts leg motion from it before anything is identified.
    """

    rig: str
    kind: str
    tick_rate_hz: int
    channels: list[ChannelInfo]
    limits: LegLimits
    jacobian: bytes
    band_hz: Annotated[list[float], Meta(min_length=2, max_length=2)]
    watchdog_s: Annotated[float, Meta(gt=0)]
    seed: int = 0
    rig_toml: str = ""
    software_version: str = ""
    modes: list[ModeInfo] = []
    model_m: bytes = b""
    model_c: bytes = b""
    model_k: bytes = b""

    def jacobian_array(self) -> np.ndarray:
        """(6, 6) leg-rate-per-pose-rate Jacobian at home (read-only)."""
        return view(self.jacobian, (N_LEGS, N_DOF), "jacobian")

    def model_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(M, C, K), each (6, 6) in pose coordinates about O, or None when unknown."""
        if not (self.model_m and self.model_c and self.model_k):
            return None
        return (view(self.model_m, (N_DOF, N_DOF), "model_m"),
                view(self.model_c, (N_DOF, N_DOF), "model_c"),
                view(self.model_k, (N_DOF, N_DOF), "model_k"))


def pack_matrix(a: np.ndarray) -> bytes:
    """A (6, 6) matrix of PlantInfo (jacobian, model_m/c/k) as its wire bytes."""
    return pack(a, (N_DOF, N_DOF), "matrix")


class PlantStatus(_Msg, frozen=True, tag="plant_status"):
    """Plant health, ~5 Hz wall: its tick, watchdog, counters (blocks in, stale drive blocks
    dropped, decode errors per key). session: the plant's session id (its zenoh zid): a
    new one is a new plant, seen by the controller even while the old one's liveliness
    token (the same key) is still present."""

    k: int
    free_running: bool
    watchdog_tripped: bool
    blocks_in: int
    stale_dropped: int
    decode_errors: dict[str, int]
    saturated_legs: int = 0
    endstop_legs: int = 0
    # Drive meters, per leg (6 each, empty when the plant cannot tell): the largest
    # |applied force| (N) and |coil current| (A) since the previous status, and the leg's
    # |stroke| from home (m) at the end of its last block; current_limit_a is the current
    # at the actuator's peak force.
    leg_force_n: list[float] = []
    leg_current_a: list[float] = []
    leg_stroke_m: list[float] = []
    current_limit_a: float = 0.0
    session: str = ""
    # the drive handler's block statistics (proto/loopstats.py; lateness in realtime)
    loop: TaskInfo | None = None


# --- DAQ products for the UI and the recorder ----------------------------------------------


class LineEstimate(Struct, frozen=True, forbid_unknown_fields=True):
    """Amplitude (SI, peak) and phase (rad, cosine reference at t = k/fs) per axis at one line."""

    freq_hz: float
    amplitude: list[float]
    phase_rad: list[float]
    n_periods: int
    uncertainty: list[float] = []  # standard uncertainty per axis, SI (proto.estimation)


class LinesMsg(_Msg, frozen=True, tag="lines"):
    """Line estimates over an integer number of periods ending at tick k_end."""

    k_end: int
    window_ticks: int
    lines: list[LineEstimate]


class SpectrumMsg(_Msg, frozen=True, tag="spectrum"):
    """Amplitude-correct (peak) windowed spectrum of accel6 ending at tick k_end.

    amplitude: float64 (n_bins, 6), SI units; bin b is at b * df_hz.
    """

    k_end: int
    df_hz: float
    n_bins: int
    window: str
    amplitude: bytes

    @classmethod
    def of(cls, *, k_end: int, df_hz: float, window: str, amplitude: np.ndarray) -> SpectrumMsg:
        return cls(k_end=k_end, df_hz=df_hz, n_bins=len(amplitude), window=window,
                   amplitude=pack(amplitude, (len(amplitude), N_DOF), "amplitude"))

    def amplitude_array(self) -> np.ndarray:
        """(n_bins, 6) peak amplitudes, SI (read-only)."""
        return view(self.amplitude, (self.n_bins, N_DOF), "amplitude")


class StreamMsg(_Msg, frozen=True, tag="stream"):
    """Decimated accel6 time stream for live plots: float64 (n, 6) at tick_rate/decimation."""

    k0: int
    decimation: int
    n: int
    accel: bytes

    @classmethod
    def of(cls, *, k0: int, decimation: int, accel: np.ndarray) -> StreamMsg:
        return cls(k0=k0, decimation=decimation, n=len(accel),
                   accel=pack(accel, (len(accel), N_DOF), "accel"))

    def accel_array(self) -> np.ndarray:
        """(n, 6) decimated acceleration at O, SI (read-only)."""
        return view(self.accel, (self.n, N_DOF), "accel")


class DaqStatus(_Msg, frozen=True, tag="daq_status"):
    """DAQ health: channels, reduction condition number, recording, decode errors per key."""

    k: int
    excluded_channels: list[int]
    cond: float
    valid: bool
    recording: str
    blocks_in: int
    gaps: int
    decode_errors: dict[str, int]
    # the sensor handler's block statistics (proto/loopstats.py; lateness in realtime)
    loop: TaskInfo | None = None


# --- controller status, events, commands ---------------------------------------------------


class TaskInfo(Struct, frozen=True, forbid_unknown_fields=True):
    """TwinCAT-style task statistics. Times in microseconds of wall clock."""

    cycle_count: int
    last_exec_us: float
    max_exec_us: float
    exceed_count: int
    lateness_p50_us: float = 0.0
    lateness_p99_us: float = 0.0
    lateness_max_us: float = 0.0
    slip_count: int = 0  # realtime: stalls after which the deadlines moved on (no burst)
    slipped_ms: float = 0.0  # how far emulated time fell behind the wall clock by them
    # max_exec_us is since the controller started (start-up and warm-up included); this
    # one since the current (or last) run started, which is what a run is judged by
    max_exec_run_us: float = 0.0


class ControllerStatus(_Msg, frozen=True, tag="controller_status"):
    """Published by the controller a few times per second (and on every state change)."""

    k: int
    pace: str
    block_ticks: int
    runtime_state: Runtime
    io_state: Io
    sequencer_state: Seq
    test_name: str
    phase: str
    progress: float
    task: TaskInfo
    fault_cause: str = ""
    counters: dict[str, int] = {}
    epoch: int = 0
    session: SessionId = 0


Severity = Literal["info", "warning", "error"]


class Event(_Msg, frozen=True, tag="event"):
    """Something that happened, stamped with the emulated tick. `data` is JSON-like."""

    k: int
    source: str
    kind: str
    message: str
    severity: Severity = "info"
    data: dict[str, object] = {}


class RunDoc(_Msg, frozen=True, tag="run_doc"):
    """A run's start or stop document (bluesky style), published by the controller.

    On "start": spec_json, plant_info (encoded bytes), seeds. On "stop": exit_status
    ("success", "abort", "fault") and reason.
    """

    kind: Literal["start", "stop"]
    run_uid: str
    k: int
    test_name: str
    spec_json: str = ""
    exit_status: str = ""
    reason: str = ""
    metadata: dict[str, object] = {}
    session: SessionId = 0  # the controller session whose ticks `k` counts


class FrfMsg(_Msg, frozen=True, tag="frf"):
    """An FRF set: H[f, i, j] = DOF i per unit force on leg j, (SI per N).

    h_re, h_im: float64 (n_freq, 6, 6); coherence: float64 (n_freq, 6, 6) or empty;
    cond: float64 (n_freq,) condition numbers in SI.
    plant_id: the identity of the plant it was identified on, "<info hash>/<session>"
    (proto/README.md, "Plant identity"); "" for an FRF of no particular plant session
    (a model FRF loaded with LoadFrf: it is bound to the plant present then).
    """

    run_uid: str
    method: str
    freqs_hz: list[float]
    h_re: bytes
    h_im: bytes
    cond: bytes
    coherence: bytes = b""
    emulated_s: float = 0.0
    plant_id: str = ""

    @classmethod
    def of(cls, *, run_uid: str, method: str, freqs_hz: np.ndarray | list[float],
           h: np.ndarray, cond: np.ndarray, coherence: np.ndarray | None = None,
           emulated_s: float = 0.0, plant_id: str = "") -> FrfMsg:
        """An FRF set from H (n_freq, 6, 6) complex, cond (n_freq,), coherence or None."""
        n = len(freqs_hz)
        shape = (n, N_DOF, N_LEGS)
        return cls(run_uid=run_uid, method=method,
                   freqs_hz=[float(f) for f in freqs_hz],
                   h_re=pack(np.real(h), shape, "h_re"), h_im=pack(np.imag(h), shape, "h_im"),
                   cond=pack(cond, (n,), "cond"),
                   coherence=b"" if coherence is None else pack(coherence, shape, "coherence"),
                   emulated_s=emulated_s, plant_id=plant_id)

    def h_array(self) -> np.ndarray:
        """(n_freq, 6, 6) complex H, DOF i per unit force on leg j, SI per N (a new array)."""
        shape = (len(self.freqs_hz), N_DOF, N_LEGS)
        h = np.empty(shape, complex)
        h.real, h.imag = view(self.h_re, shape, "h_re"), view(self.h_im, shape, "h_im")
        return h

    def cond_array(self) -> np.ndarray:
        """(n_freq,) condition numbers (read-only)."""
        return view(self.cond, (len(self.freqs_hz),), "cond")

    def coherence_array(self) -> np.ndarray | None:
        """(n_freq, 6, 6) coherence, or None when not estimated (read-only)."""
        if not self.coherence:
            return None
        return view(self.coherence, (len(self.freqs_hz), N_DOF, N_LEGS), "coherence")


class LineResult(Struct, frozen=True, forbid_unknown_fields=True):
    """The measured result of one axis at one line, SI units (m/s^2 or rad/s^2, peak).

    error_pct = 100 (actual - target) / target (signed); offaxis_pct: for an axis with zero
    target, its amplitude in % of the largest target of the same kind on that line.
    uncertainty: standard uncertainty of `actual` (same unit): the fit's noise part and
    the channels' calibration tolerances, root sum of squares (proto.estimation).
    status (computed once, by the controller; see `LINE_STATUSES`): "pass" (inside the
    alarm band by more than 2 u), "alarm" / "abort" (outside that band by more than 5 u),
    "uncertain" (in between: the measurement cannot decide).
    window_s, window_k0, window_taper: the joint least-squares window the estimate comes
    from: its length, s, its first tick (-1 unknown) and its weighting ("rect", "hann").
    """

    axis: str
    freq_hz: float
    target: float
    actual: float
    phase_rad: float
    error_pct: float
    offaxis_pct: float
    status: str
    uncertainty: float = 0.0
    window_s: float = 0.0
    window_k0: int = -1
    window_taper: str = ""


class SweepProfile(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A sweep pass's profile beyond its LineResults (which hold 6 per point, x..rz, in
    point order): per point (n points) the spec's reference amplitude (n, 6) SI, the
    notch factor applied (n,) (1: none; the LineResults' target is the notched reference),
    the commanded peak force per leg (n, 6) N, and the limit channels (L: limit_names,
    e.g. "leg_force" then response channels; limit_units their SI units): their values
    (n, L) (leg force: the largest leg's commanded, N; a response: its tracked
    amplitude) and their limit profiles there (n, L). live: an increment for the live
    view (the pass's complete profile comes later); False: the pass's complete profile."""

    n: NonNegInt
    reference: bytes
    notch: bytes
    leg_force_n: bytes
    limit_names: list[str] = []
    limit_units: list[str] = []
    limit_value: bytes = b""
    limit: bytes = b""
    live: bool = False

    @classmethod
    def of(cls, *, reference: np.ndarray, notch: np.ndarray, leg_force_n: np.ndarray,
           limit_names: list[str], limit_units: list[str], limit_value: np.ndarray,
           limit: np.ndarray, live: bool = False) -> SweepProfile:
        """From arrays: reference (n, 6), notch (n,), leg_force_n (n, 6), limit_value and
        limit (n, L)."""
        n, nl = len(notch), len(limit_names)
        return cls(n=n, reference=pack(reference, (n, N_DOF), "reference"),
                   notch=pack(notch, (n,), "notch"),
                   leg_force_n=pack(leg_force_n, (n, N_LEGS), "leg_force_n"),
                   limit_names=limit_names, limit_units=limit_units,
                   limit_value=pack(limit_value, (n, nl), "limit_value"),
                   limit=pack(limit, (n, nl), "limit"), live=live)

    def arrays(self) -> dict[str, np.ndarray]:
        """{"reference" (n, 6), "notch" (n,), "leg_force_n" (n, 6), "limit_value",
        "limit" (n, L)} (read-only)."""
        nl = len(self.limit_names)
        return {"reference": view(self.reference, (self.n, N_DOF), "reference"),
                "notch": view(self.notch, (self.n,), "notch"),
                "leg_force_n": view(self.leg_force_n, (self.n, N_LEGS), "leg_force_n"),
                "limit_value": view(self.limit_value, (self.n, nl), "limit_value"),
                "limit": view(self.limit, (self.n, nl), "limit")}


class ResultsMsg(_Msg, frozen=True, tag="results"):
    """A test's results, published by the controller on controller/results at the end of
    the dwell (and per iteration, with `iteration` counting from 0). sweep: a sweep
    pass's profile beyond its lines (iteration = pass index), None for a line test."""

    run_uid: str
    test_name: str
    k: int
    iteration: int
    lines: list[LineResult]
    identification: dict[str, object] = {}
    emulated_s: float = 0.0
    final: bool = True
    status: str = ""  # the worst line status (LINE_STATUSES)
    estimator: str = ""  # how the lines were estimated, e.g. "joint least squares, rect, 2 s"
    sweep: SweepProfile | None = None


LINE_STATUSES = ("pass", "uncertain", "alarm", "abort")  # in rising severity


# --- commands on controller/cmd (a queryable) ----------------------------------------------


class _Cmd(Struct, frozen=True, forbid_unknown_fields=True, tag_field="cmd", kw_only=True):
    schema: int = SCHEMA_VERSION


class LoadTest(_Cmd, frozen=True, tag="load_test"):
    """Load a test spec (the TestSpec model as JSON) into the sequencer; nothing moves."""

    spec_json: str


class CheckTest(_Cmd, frozen=True, tag="check_test"):
    """Validate a spec against the rig and the current FRF without loading it."""

    spec_json: str


class Identify(_Cmd, frozen=True, tag="identify"):
    method: Literal["stepped", "multisine"] = "stepped"


class LoadFrf(_Cmd, frozen=True, tag="load_frf"):
    """Use this FRF (for instance a model FRF) instead of identifying one."""

    frf: FrfMsg


class Start(_Cmd, frozen=True, tag="start"):
    iterations: Annotated[int, Meta(ge=0, le=20)] | None = None


class Stop(_Cmd, frozen=True, tag="stop"):
    """Ramp down normally and end the run as DONE."""


class Abort(_Cmd, frozen=True, tag="abort"):
    reason: str = "operator abort"


class EStop(_Cmd, frozen=True, tag="estop"):
    """Emergency stop: fastest ramp down, FAULT latched."""


class Reset(_Cmd, frozen=True, tag="reset"):
    """Clear a latched FAULT or ABORTED/DONE state back to IDLE (test spec kept)."""


class GetStatus(_Cmd, frozen=True, tag="status"):
    pass


class GetFrf(_Cmd, frozen=True, tag="get_frf"):
    pass


class Jog(_Cmd, frozen=True, tag="jog"):
    """Maintenance drive: a sine of amplitude_n (N, peak) at freq_hz on one leg (1-6) for
    duration_s of emulated time, with cosine ramps; allowed only when no test is running.
    Checks one leg's chain end to end, and feeds the pipeline in benchmarks."""

    leg: Annotated[int, Meta(ge=1, le=6)]
    freq_hz: Annotated[float, Meta(gt=0, le=2000)]
    amplitude_n: Annotated[float, Meta(ge=0, le=1000)]
    duration_s: Annotated[float, Meta(gt=0, le=86_400)]


class StepTicks(_Cmd, frozen=True, tag="step"):
    """In `step` pacing: advance n_ticks (a multiple of the block size) and reply when done."""

    n_ticks: Annotated[int, Meta(ge=1, le=10_000_000)]


class Shutdown(_Cmd, frozen=True, tag="shutdown"):
    """Ramp down and end the controller process cleanly."""


class GetLog(_Cmd, frozen=True, tag="get_log"):
    """The controller's events log (a ring of its last events, oldest first), those with
    a sequence number above `since`; read-only. Reply data: "events" (each an Event as a
    dict plus "seq"), "last_seq"."""

    since: Annotated[int, Meta(ge=0)] = 0


class Note(_Cmd, frozen=True, tag="note"):
    """Put an operator's note in the controller's events log (and so in the recording),
    e.g. which station took control; nothing moves. kind: a short word; message: free."""

    kind: Annotated[str, Meta(min_length=1, max_length=32, pattern=r"^[a-z_]+$")]
    message: Annotated[str, Meta(max_length=500)]


Command = (
    LoadTest | CheckTest | Identify | LoadFrf | Start | Stop | Abort | EStop | Reset
    | GetStatus | GetFrf | Jog | StepTicks | Shutdown | GetLog | Note
)


class CmdReply(Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The answer to every command. On refusal ok is False, `error` says why and `field`
    names the offending field (dotted path) when one is to blame. `state` is the sequencer
    state's name after the command ("SHUTDOWN" once the controller is ending)."""

    schema: int = SCHEMA_VERSION
    ok: bool
    state: str = ""
    error: str = ""
    field: str = ""
    data: dict[str, object] = {}


def to_builtins(msg: Struct) -> object:
    """A message as JSON-compatible builtins (bytes become base64), for logs and the UI."""
    return msgspec.to_builtins(msg)
