"""CPU pinning and SCHED_FIFO for a whole node process (ros.cpu, ros.realtime_priority).

Applied to every thread the process has (rclpy's and Fast DDS's included: a FIFO callback
thread waiting on a normally scheduled DDS receive thread gains nothing); threads started
later inherit it from their creator. Linux only; elsewhere, or without the privilege, the node
runs as before and says why.
"""
from __future__ import annotations

import os

from wip_core import params as P


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def apply(p: dict) -> dict:
    """Pin and prioritise this process as p asks. Returns what took effect, for the summary
    and the diagnostics: {"cpu": int, "realtime_priority": int, "refused": str}. An
    impossible request (a CPU this machine lacks) raises ParameterError."""
    out = {"cpu": -1, "realtime_priority": 0, "refused": ""}
    cpu, prio = p["ros.cpu"], p["ros.realtime_priority"]
    refused = []
    if cpu >= 0:
        try:
            allowed = os.sched_getaffinity(0)
        except (AttributeError, OSError) as e:
            refused.append(f"ros.cpu: {e}")
        else:
            if cpu not in allowed:
                raise P.ParameterError("ros.cpu", cpu, "-1 or one of the CPUs this process may "
                                       f"use: {sorted(allowed)}")
            for tid in _threads():
                try:
                    os.sched_setaffinity(tid, {cpu})
                except OSError:
                    pass    # a thread that has just ended
            out["cpu"] = cpu
    if prio > 0:
        try:
            param = os.sched_param(prio)
            for tid in _threads():
                try:
                    os.sched_setscheduler(tid, os.SCHED_FIFO, param)
                except ProcessLookupError:
                    pass
            out["realtime_priority"] = prio
        except (AttributeError, PermissionError, OSError) as e:
            refused.append(f"ros.realtime_priority={prio}: {e}")
    out["refused"] = "; ".join(refused)
    return out
