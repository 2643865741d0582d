"""microvib: a software emulation of a 6-DOF micro-vibration test system for star sensors."""

__version__ = "0.1.0"
