"""Payload generators for the fuzz test: random bytes, mutated valid messages (fields and
bytes), other schema versions, wrong array lengths, wrong types, other topics' messages.

Every payload returned is invalid for its topic's codec (candidates that still decode are
dropped), so each one must be counted by every receiver of the topic. Deterministic: one
numpy Generator with a fixed seed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np

from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec, ProtoError

Mutation = Callable[[np.random.Generator, dict[str, Any]], dict[str, Any] | None]


def _arr(n: int) -> bytes:
    return pack(np.linspace(-1.0, 1.0, n))


def samples() -> dict[str, list[Any]]:
    """Valid messages of each topic (suffix of the key under microvib/<rig>/)."""
    line = m.LineResult(axis="x", freq_hz=10.0, target=1.0, actual=1.01, phase_rad=0.1,
                        error_pct=1.0, offaxis_pct=0.0, status="pass")
    frf = m.FrfMsg(run_uid="r1", method="stepped", freqs_hz=[10.0, 20.0],
                   h_re=_arr(72), h_im=_arr(72), cond=_arr(2))
    event = m.Event(k=10, source="x", kind="k", message="hello", data={"a": 1})
    task = m.TaskInfo(cycle_count=1, last_exec_us=1.0, max_exec_us=2.0, exceed_count=0)
    return {
        "plant/drive": [m.DriveBlock(seq=3, epoch=7, k0=100, n_ticks=25,
                                     force_n=_arr(150))],
        "plant/sensors": [m.SensorBlock(seq=3, k0=100, n_ticks=25, n_channels=12,
                                        volts=_arr(300), force_applied_n=_arr(150))],
        "daq/accel6": [m.Accel6Block(seq=3, k0=100, n_ticks=25, accel=_arr(150))],
        "controller/run": [m.RunDoc(kind="start", run_uid="r1", k=0,
                                    test_name="t", spec_json="{}")],
        "controller/frf": [frf],
        "controller/results": [m.ResultsMsg(run_uid="r1", test_name="t", k=5,
                                            iteration=0, lines=[line])],
        "controller/status": [m.ControllerStatus(
            k=0, pace="fast", block_ticks=25, runtime_state="RUN", io_state="OP",
            sequencer_state="IDLE", test_name="", phase="", progress=0.0, task=task)],
        "controller/events": [event],
        "plant/events": [event],
        "daq/events": [event],
        "plant/status": [m.PlantStatus(k=0, free_running=False,
                                       watchdog_tripped=False, blocks_in=0, stale_dropped=0,
                                       decode_errors={})],
        "daq/status": [m.DaqStatus(k=0, excluded_channels=[], cond=1.0, valid=True,
                                   recording="", blocks_in=0, gaps=0, decode_errors={})],
        "daq/lines": [m.LinesMsg(k_end=10, window_ticks=10, lines=[
            m.LineEstimate(freq_hz=10.0, amplitude=[0.0] * 6, phase_rad=[0.0] * 6,
                           n_periods=2)])],
        "daq/spectrum": [m.SpectrumMsg(k_end=10, df_hz=1.0, n_bins=4,
                                       window="hann", amplitude=_arr(24))],
        "daq/stream": [m.StreamMsg(k0=0, decimation=5, n=4, accel=_arr(24))],
        "controller/cmd": [
            m.LoadTest(spec_json="{}"), m.CheckTest(spec_json="{}"),
            m.Identify(), m.LoadFrf(frf=frf), m.Start(),
            m.Stop(), m.Abort(), m.EStop(), m.Reset(),
            m.GetStatus(), m.GetFrf(),
            m.Jog(leg=1, freq_hz=10.0, amplitude_n=1.0, duration_s=1.0),
            m.StepTicks(n_ticks=25), m.Shutdown()],
    }


def _builtins(msg: Any) -> dict[str, Any]:
    return msgspec.to_builtins(msg, builtin_types=(bytes,))  # type: ignore[no-any-return]


def _pick(rng: np.random.Generator, d: dict[str, Any], kinds: tuple[type, ...]) -> str | None:
    keys = [k for k, v in d.items() if isinstance(v, kinds) and not isinstance(v, bool)
            and k not in ("type", "cmd")]
    return keys[int(rng.integers(len(keys)))] if keys else None


def m_schema(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any]:
    values = [0, 2, 3, -1, 255, 2**31, -(2**40)]
    d["schema"] = values[int(rng.integers(len(values)))]
    return d


def m_missing(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any] | None:
    k = _pick(rng, d, (object,))
    if k is None:
        return None
    del d[k]
    return d


def m_unknown(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any]:
    d[f"bogus_{int(rng.integers(1000))}"] = int(rng.integers(-5, 5))
    return d


def m_type(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any] | None:
    k = _pick(rng, d, (object,))
    if k is None:
        return None
    wrong: list[Any] = ["x", [1, 2], {"a": 1}, None, 1.5, True, b"\x00", -3]
    d[k] = wrong[int(rng.integers(len(wrong)))]
    return d


def m_array(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any] | None:
    k = _pick(rng, d, (bytes,))
    if k is None:
        return None
    n = len(d[k])
    cut = int(rng.choice([1, 7, 8, 16, n // 2])) if n else 0
    d[k] = d[k][:n - cut] if n and rng.random() < 0.5 else d[k] + bytes(int(rng.choice(
        [1, 8, 48, 400])))
    return d


def m_range(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any] | None:
    k = _pick(rng, d, (int,))
    if k is None:
        return None
    values = [-1, -(2**63), 2**64 - 1, 0, 50_001, 10**12]
    d[k] = values[int(rng.integers(len(values)))]
    return d


def m_tag(rng: np.random.Generator, d: dict[str, Any]) -> dict[str, Any]:
    tag = "cmd" if "cmd" in d else "type"
    d[tag] = str(rng.choice(["nope", "", "drive", "sensors", "event", "status", "jog"]))
    return d


MUTATIONS: tuple[Mutation, ...] = (m_schema, m_missing, m_unknown, m_type, m_array, m_range,
                                   m_tag)


def _bytes_mutation(rng: np.random.Generator, raw: bytes) -> bytes:
    b = bytearray(raw)
    match int(rng.integers(4)):
        case 0:  # flip a few bytes
            for i in rng.integers(0, len(b), int(rng.integers(1, 6))):
                b[int(i)] ^= int(rng.integers(1, 256))
        case 1:  # truncate
            del b[int(rng.integers(0, len(b))):]
        case 2:  # junk appended
            b += rng.bytes(int(rng.integers(1, 64)))
        case _:  # junk inserted
            i = int(rng.integers(0, len(b)))
            b[i:i] = rng.bytes(int(rng.integers(1, 16)))
    return bytes(b)


class Fuzzer:
    """Invalid payloads for one topic, drawn from several generators in turn."""

    def __init__(self, type_: Any, valid: list[Any], others: list[Any], seed: int) -> None:
        self.codec: Codec[Any] = Codec(type_)
        self.valid = valid
        self.others = others  # valid messages of other topics
        self.rng = np.random.default_rng(seed)
        self.kinds: dict[str, int] = {}

    def _candidate(self) -> tuple[str, bytes | None]:
        rng = self.rng
        choice = int(rng.integers(5))
        if choice == 0:
            return "random", rng.bytes(int(rng.choice([0, 1, 2, 8, 64, 512, 3000])))
        if choice == 1 and self.others:
            return "other_topic", msgspec.msgpack.encode(
                self.others[int(rng.integers(len(self.others)))])
        base = self.valid[int(rng.integers(len(self.valid)))]
        if choice == 2:
            return "bytes", _bytes_mutation(rng, msgspec.msgpack.encode(base))
        mut = MUTATIONS[int(rng.integers(len(MUTATIONS)))]
        d = mut(rng, _builtins(base))
        return mut.__name__, None if d is None else msgspec.msgpack.encode(d)

    def invalid(self) -> bytes:
        """The next payload that the topic's codec refuses."""
        while True:
            kind, raw = self._candidate()
            if raw is None:
                continue
            try:
                self.codec.decode(raw)
            except ProtoError:
                self.kinds[kind] = self.kinds.get(kind, 0) + 1
                return raw
            except Exception as exc:  # the receivers would not count this one: a bug
                raise AssertionError(f"codec raised {type(exc).__name__}, not ProtoError, "
                                     f"for {raw[:64]!r}") from exc
