"""The plant's pure core: rig, kinematics, dynamics, linearisation, actuators, sensors."""
