"""CPU pinning and SCHED_FIFO for a whole node process (ros.cpu, ros.realtime_priority).

Applied to every thread the process has (rclpy's and Fast DDS's included: a FIFO callback
thread waiting on a normally scheduled DDS receive thread gains nothing); threads started
later inherit it from their creator. Linux only; elsewhere, or without the privilege, the node
runs as before and says why.
"""
from __future__ import annotations

import os

from wip_core import params


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


# Each node of the chain one priority above the node that feeds it: a message wakes a node
# that preempts its sender at once, instead of waiting until the sender's period work is done
# (with equal FIFO priorities on one CPU the woken thread queues behind the running one).
CHAIN_RANK = {"plant": 0, "observer": 1, "pid": 2}


def check(cfg: params.Config) -> None:
    """Raise ParameterError if ros.cpu names a CPU this process may not use.

    wip-bringup calls it before it starts anything; a node calls it through apply.
    """
    cfg = params.config(cfg)
    cpu = cfg.ros.cpu
    if cpu < 0:
        return
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return          # apply says why it cannot pin
    if cpu not in allowed:
        raise params.ParameterError("ros.cpu", cpu, "-1 or one of the CPUs this process may "
                                    f"use: {sorted(allowed)}")


def apply(cfg: params.Config, role: str | None = None) -> dict:
    """Pin and prioritise this process as cfg asks.

    role (CHAIN_RANK) raises the priority by the node's place in the loop. Returns what took
    effect, for the summary: {"cpu": int, "realtime_priority": int, "refused": str}. An
    impossible request (a CPU this machine lacks) raises ParameterError.
    """
    cfg = params.config(cfg)
    out = {"cpu": -1, "realtime_priority": 0, "refused": ""}
    cpu, prio = cfg.ros.cpu, cfg.ros.realtime_priority
    if prio > 0:
        prio += CHAIN_RANK.get(role, 0)
    refused = []
    if cpu >= 0:
        try:
            os.sched_getaffinity(0)
        except (AttributeError, OSError) as e:
            refused.append(f"ros.cpu: {e}")
        else:
            check(cfg)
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
        except (AttributeError, OSError) as e:    # EPERM without CAP_SYS_NICE
            refused.append(f"ros.realtime_priority={prio}: {e}")
    out["refused"] = "; ".join(refused)
    return out


def yield_to_loop(idle: bool, nice: int = 0) -> str:
    """Put every thread of this process under SCHED_IDLE (idle) or niceness +nice.

    For a process beside the loop that must never delay it (wip-foxglove): under SCHED_IDLE it
    runs only on CPU time the loop leaves, and any wake-up of a normal thread preempts it at
    once. Returns why it was refused, or "".
    """
    try:
        for tid in _threads():
            try:
                if idle:
                    os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
                elif nice:
                    os.setpriority(os.PRIO_PROCESS, tid,
                                   os.getpriority(os.PRIO_PROCESS, tid) + nice)
            except ProcessLookupError:
                pass    # a thread that has just ended
    except (AttributeError, OSError) as e:
        return f"{'SCHED_IDLE' if idle else f'niceness +{nice}'}: {e}"
    return ""
