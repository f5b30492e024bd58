"""Plant node: the simulated WIP publishing its sensors and true state, taking the torque."""
