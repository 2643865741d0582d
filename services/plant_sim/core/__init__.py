"""The plant's pure core: rig, kinematics, dynamics, linearisation, actuators, sensors."""

from microvib.plant_sim.core import _cache_guard

_cache_guard.check()  # before any numba kernel of this package loads its on-disk cache
