"""wip_core: the ROS-free core of the WIP suite, one subpackage per role.

dynamics (the model and its integrator), sensing, estimation, control (the PID and the gain
check), harness (the closed loop, wip-simulate), analysis (dwell statistics, the dwell-time
law) and compiled (numba's cache); params declares every parameter. docs/architecture.md
draws the layout.
"""
