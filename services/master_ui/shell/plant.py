"""plant/info: the rig description every service works from."""

from __future__ import annotations

import logging

from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.transport import Link

log = logging.getLogger("microvib.ui")


def fetch_plant_info(link: Link, timeout_s: float = 1.0) -> m.PlantInfo | None:
    """Ask plant/info once; the decoded PlantInfo, or None (no plant, or a bad reply)."""
    codec: Codec[m.PlantInfo] = Codec(m.PlantInfo)
    key = link.keys.plant_info
    for reply in link.session.get(key, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            return codec.decode(reply.ok.payload.to_bytes())
        except ProtoError as exc:
            link.count_error(key, exc)
    return None


def jacobian(info: m.PlantInfo):
    """The (6, 6) Jacobian at home (leg rate per pose rate)."""
    return info.jacobian_array()


def info_json(info: m.PlantInfo) -> dict[str, object]:
    """The rig description for the page: every field, the Jacobian as a 6x6 list."""
    return {
        "rig": info.rig, "kind": info.kind, "tick_rate_hz": info.tick_rate_hz,
        "band_hz": list(info.band_hz), "watchdog_s": info.watchdog_s, "seed": info.seed,
        "software_version": info.software_version,
        "limits": {"peak_force_n": info.limits.peak_force_n,
                   "continuous_force_n": info.limits.continuous_force_n,
                   "stroke_m": info.limits.stroke_m,
                   "max_speed_m_s": info.limits.max_speed_m_s},
        "channels": [{"name": c.name, "position_m": list(c.position_m),
                      "direction": list(c.direction),
                      "sensitivity_v_per_m_s2": c.sensitivity_v_per_m_s2,
                      "range_v": c.range_v, "bits": c.bits,
                      "noise_density_m_s2_rthz": c.noise_density_m_s2_rthz}
                     for c in info.channels],
        "jacobian": jacobian(info).round(6).tolist(),
        "rig_toml": info.rig_toml,
        "modes": [{"n": x.n, "freq_hz": x.freq_hz, "dominant": x.dominant,
                   "description": x.description} for x in info.modes],
    }
