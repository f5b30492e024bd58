"""The Fast DDS profile that makes the suite's processes find each other at once (no rclpy).

fastdds_discovery.xml says why. It is the default profile of every process of ours unless the
user gives their own (FASTRTPS_DEFAULT_PROFILES_FILE, the name Jazzy's Fast DDS 2.14 reads).
"""
from __future__ import annotations

import os

PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fastdds_discovery.xml")
VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_profile(environ=os.environ) -> None:
    """Make PROFILE the default profile in environ, unless one is set; before rclpy.init."""
    if not environ.get(VARIABLE) and os.path.exists(PROFILE):
        environ[VARIABLE] = PROFILE
