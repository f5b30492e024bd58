"""Bring-up of the WIP closed loop over DDS: wip-bringup console script and a launch file."""
