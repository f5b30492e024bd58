"""Shared ROS 2 helpers of the WIP suite.

Topic contract, message conversions, parameter descriptors from wip_core.params.SPECS,
diagnostics.
"""
