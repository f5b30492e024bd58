"""ros.cpu and ros.realtime_priority (wip_ros.scheduling), applied in a child process so the
test runner keeps its own scheduling."""
import json
import os
import subprocess
import sys

import pytest

from wip_core import params
from wip_ros import ros_params

CHILD = r"""
import json, os, sys, threading
from wip_core import params
from wip_ros import ros_params, scheduling
started = threading.Event(); stop = threading.Event()
def worker():          # a thread that exists before apply(), as Fast DDS's do
    started.set(); stop.wait()
t = threading.Thread(target=worker); t.start(); started.wait()
p = ros_params.validate({"ros.cpu": int(sys.argv[1]), "ros.realtime_priority": int(sys.argv[2])})
try:
    got = scheduling.apply(p, sys.argv[3] if len(sys.argv) > 3 else None)
except params.ParameterError as e:
    print(json.dumps({"error": str(e)})); stop.set(); sys.exit(0)
late = threading.Thread(target=stop.wait); late.start()     # started after apply()
tids = [threading.main_thread().native_id, t.native_id, late.native_id]
print(json.dumps({"got": got,
                  "affinity": [sorted(os.sched_getaffinity(x)) for x in tids],
                  "policy": [os.sched_getscheduler(x) for x in tids],
                  "fifo": os.SCHED_FIFO}))
stop.set()
"""


def child(cpu: int, prio: int, role: str = "") -> dict:
    argv = [sys.executable, "-c", CHILD, str(cpu), str(prio), *([role] if role else [])]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_defaults_leave_scheduling_alone():
    out = child(-1, 0)
    assert out["got"] == {"cpu": -1, "realtime_priority": 0, "refused": ""}
    assert out["affinity"][0] == sorted(os.sched_getaffinity(0))
    assert out["policy"] == [os.sched_getscheduler(0)] * 3


def test_cpu_pins_every_thread_and_those_started_later():
    cpu = max(os.sched_getaffinity(0))
    out = child(cpu, 0)
    assert out["got"]["cpu"] == cpu
    assert out["affinity"] == [[cpu]] * 3


def test_a_cpu_the_machine_lacks_is_a_parameter_error():
    out = child(4095, 0)
    assert "ros.cpu" in out["error"] and "4095" in out["error"]


def test_realtime_priority_is_fifo_for_every_thread_or_a_stated_refusal():
    out = child(-1, 7)
    if out["got"]["refused"]:
        # Not privileged here: the node runs as before and says why.
        assert "ros.realtime_priority=7" in out["got"]["refused"]
        assert out["got"]["realtime_priority"] == 0
    else:
        assert out["got"]["realtime_priority"] == 7
        assert out["policy"] == [out["fifo"]] * 3


def test_each_node_of_the_loop_runs_above_the_node_feeding_it():
    got = [child(-1, 7, role)["got"] for role in ("plant", "observer", "pid")]
    if any(g["refused"] for g in got):
        pytest.skip("SCHED_FIFO not permitted here")
    assert [g["realtime_priority"] for g in got] == [7, 8, 9]


@pytest.mark.parametrize("name,value", [("ros.cpu", -2), ("ros.realtime_priority", 99),
                                        ("ros.realtime_priority", -1)])
def test_out_of_range_scheduling_parameters_are_refused(name, value):
    with pytest.raises(params.ParameterError, match=name):
        ros_params.validate({name: value})
