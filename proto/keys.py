"""Key expressions. Every key is built here; no service types one inline.

All keys live under `microvib/<rig>/`; `<rig>` names one test stand so that several labs can
share a router without seeing each other's traffic.
"""

from __future__ import annotations

import re

PREFIX = "microvib"
_RIG_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_rig_name(rig: str) -> str:
    """The rig name if it is a legal single key chunk, else ValueError naming the rule."""
    if not _RIG_NAME.match(rig):
        raise ValueError(f"rig name {rig!r}: 1-64 characters from A-Z a-z 0-9 _ -")
    return rig


class Keys:
    """The key expressions of one rig."""

    def __init__(self, rig: str) -> None:
        self.rig = check_rig_name(rig)
        self.root = f"{PREFIX}/{rig}"

    def _k(self, suffix: str) -> str:
        return f"{self.root}/{suffix}"

    # control loop
    @property
    def drive(self) -> str:
        return self._k("plant/drive")

    @property
    def sensors(self) -> str:
        return self._k("plant/sensors")

    @property
    def accel6(self) -> str:
        return self._k("daq/accel6")

    # descriptions and products
    @property
    def plant_info(self) -> str:
        return self._k("plant/info")

    @property
    def plant_status(self) -> str:
        return self._k("plant/status")

    @property
    def daq_lines(self) -> str:
        return self._k("daq/lines")

    @property
    def daq_spectrum(self) -> str:
        return self._k("daq/spectrum")

    @property
    def daq_stream(self) -> str:
        return self._k("daq/stream")

    @property
    def daq_status(self) -> str:
        return self._k("daq/status")

    @property
    def controller_status(self) -> str:
        return self._k("controller/status")

    @property
    def controller_events(self) -> str:
        return self._k("controller/events")

    @property
    def controller_cmd(self) -> str:
        return self._k("controller/cmd")

    @property
    def controller_frf(self) -> str:
        return self._k("controller/frf")

    @property
    def controller_results(self) -> str:
        return self._k("controller/results")

    @property
    def controller_run(self) -> str:
        return self._k("controller/run")

    def events(self, service: str) -> str:
        return self._k(f"{service}/events")

    # presence
    def alive(self, service: str) -> str:
        return self._k(f"alive/{service}")

    @property
    def alive_all(self) -> str:
        return self._k("alive/*")


SERVICES = ("controller", "plant", "daq", "ui")
