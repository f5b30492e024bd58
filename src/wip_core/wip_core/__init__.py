"""wip_core: the ROS-free core of the WIP suite (model, integrator, PID, closed loop)."""
