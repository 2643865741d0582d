"""The plant's self-description (the reply of plant/info) built from a Rig.

The channel table carries what a datasheet and a mounting drawing give: nominal positions
(relative to O, platform frame), nominal sensing directions and sensitivities. The emulated
misalignment and sensitivity spread are not in it, just as a real rig's are unknown; their
statistics are, as a calibration certificate states them: sensitivity_tol_rel (the
spread's 1-sigma, 0 when the spread is off) and alignment_tol_rad (the misalignment's
1-sigma per tilt angle: phi ~ N(0, misalignment_rad^2) per component, so each of the two
tilts perpendicular to the axis has that standard deviation).
"""

from __future__ import annotations

from microvib import __version__ as _version
from microvib.plant_sim.core.kinematics import jacobian
from microvib.plant_sim.core.modes import modes
from microvib.plant_sim.core.rig import Rig, rig_to_toml
from microvib.proto import messages as m


def channel_infos(rig: Rig) -> list[m.ChannelInfo]:
    """One ChannelInfo per channel, in the order of the volts columns."""
    s, sp = rig.sensors, rig.spread
    sens_tol = sp.sensitivity_rel if sp.enabled else 0.0
    return [m.ChannelInfo(name=name, position_m=[float(v) for v in pos],
                          direction=[float(v) for v in d],
                          sensitivity_v_per_m_s2=s.sensitivity_v_per_m_s2,
                          range_v=s.adc_range_v, bits=s.adc_bits,
                          noise_density_m_s2_rthz=s.noise_density_m_s2_rthz,
                          sensitivity_tol_rel=float(sens_tol),
                          alignment_tol_rad=float(s.misalignment_rad))
            for name, pos, d in rig.channels()]


def plant_info(rig: Rig, kind: str, key_rig: str | None = None) -> m.PlantInfo:
    """The PlantInfo of `rig` run as `kind`; `key_rig` names the rig key (default rig.name)."""
    a = rig.actuator
    top, base = rig.joints()
    return m.PlantInfo(
        rig=key_rig or rig.name, kind=kind,
        tick_rate_hz=m.TICK_RATE_HZ, channels=channel_infos(rig),
        limits=m.LegLimits(peak_force_n=a.peak_force_n, continuous_force_n=a.continuous_force_n,
                           stroke_m=a.stroke_m, max_speed_m_s=a.max_speed_m_s),
        jacobian=m.pack_matrix(jacobian(top, base)),
        band_hz=[float(rig.band_hz[0]), float(rig.band_hz[1])], watchdog_s=a.watchdog_s,
        seed=rig.seed, rig_toml=rig_to_toml(rig),
        software_version=f"microvib-plant_sim {_version}", modes=mode_infos(rig),
        **model_fields(rig))


def model_fields(rig: Rig) -> dict[str, bytes]:
    """PlantInfo's model_m, model_c, model_k: the nominal linearisation at home (no per-leg
    spread, as a design model knows the rig), float64 (6, 6) little-endian each."""
    from microvib.plant_sim.core.linear import mck  # lazily, as modes() does
    from microvib.plant_sim.core.params import plant_params

    nominal = rig.model_copy(update={"spread": rig.spread.model_copy(update={"enabled": False})})
    m_, c_, k_, _jac = mck(plant_params(nominal))
    return {"model_m": m.pack_matrix(m_), "model_c": m.pack_matrix(c_),
            "model_k": m.pack_matrix(k_)}


def mode_infos(rig: Rig) -> list[m.ModeInfo]:
    """The six modes of the rig's linearisation at home (empty if it has none: unstable)."""
    try:
        found = modes(rig)
    except ValueError:
        return []
    return [m.ModeInfo(n=x.n, freq_hz=x.freq_hz, dominant=x.dominant,
                       description=x.description) for x in found]
