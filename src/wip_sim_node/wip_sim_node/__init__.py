"""Plant node: the soft-surface WIP simulated by wip_core, publishing IMU, wheel encoder, true state and /clock, applying the effort command."""
