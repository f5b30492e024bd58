"""A real robot's sensors over real DDS: three driver processes (test/sensor_driver.py, not
the plant) at 200 / 100 / 50 Hz with their own stamp offsets, jitter and RELIABLE QoS,
re-publishing a realtime plant's readings on the topic names of typical drivers; the observer
reads them through remaps, as a user would wire a robot."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from ros_util import CONFIG, ROOT, needs_netns, procs, ros_env  # noqa: F401 (procs: fixture)
from ros_util import probe, spin_until  # noqa: F401  (probe: fixture)

pytestmark = needs_netns
PY = sys.executable
DRIVER = os.path.join(ROOT, "test", "sensor_driver.py")
# kind, rate [Hz], stamp offset [s], jitter [s], topic
DRIVERS = (("gyro", 200, 0.0004, 0.0001, "/robot/imu"),
           ("accel", 100, 0.0007, 0.0002, "/robot/accel"),
           ("encoder", 50, 0.0011, 0.0002, "/robot/joint_states"))
OBSERVER_REMAPS = ("wip/imu:=/robot/imu", "wip/accel:=/robot/accel",
                   "wip/paper_accel:=/robot/paper_accel",
                   "wip/wheel/joint_states:=/robot/joint_states")
PLANT_REMAPS = ("wip/imu:=/sim/imu", "wip/paper_accel:=/sim/paper_accel",
                "wip/wheel/joint_states:=/sim/wheel")
SETUPS = {"ukf": ("observer.method:=ukf", "sensors.model:=datasheet",
                  "sensors.accel_definition:=body"),
          "inversion": ("observer.method:=inversion",)}     # the paper's sensors (file default)


def node(procs, module, env, params, remaps=()):  # noqa: F811
    argv = [PY, "-m", module, "--ros-args", "--params-file", CONFIG]
    for p in params:
        argv += ["-p", p]
    for r in remaps:
        argv += ["-r", r]
    return procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def driver(procs, env, kind, rate, offset, jitter, topic, seed=0):  # noqa: F811
    return procs.start([PY, DRIVER, kind, str(rate), str(offset), str(jitter), topic, str(seed)],
                       env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def lifecycle(node, ex, name, label):
    """Make one lifecycle transition of node name through its change_state service."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    cli = node.create_client(ChangeState, f"{name}/change_state")
    spin_until(ex, cli.service_is_ready, 60, f"{name}/change_state")
    fut = cli.call_async(ChangeState.Request(transition=Transition(label=label)))
    spin_until(ex, fut.done, 30, f"{name} {label}")
    assert fut.result().success, f"{name}: {label} failed"


def summary(pr, sig=signal.SIGINT):
    if pr.poll() is None:
        pr.send_signal(sig)
    out, err = pr.communicate(timeout=30)
    print(f"--- pid {pr.pid} stderr tail:\n{err[-4000:]}")
    line = [x for x in out.splitlines() if x.startswith("WIP_SUMMARY ")]
    assert line, f"no summary:\n{out}\n{err[-3000:]}"
    return json.loads(line[-1][len("WIP_SUMMARY "):])


@pytest.mark.parametrize("setup", ["ukf", "inversion"])
def test_three_unsynchronised_drivers_keep_the_loop_upright(procs, probe, setup):  # noqa: F811
    """Realtime: one estimate per control period, upright, and the summary says what each topic
    gave and how much of it was used. With the UKF the encoder driver is also stopped for 2 s
    and started again: /diagnostics goes WARN within 1 s and back to OK within 6 s of the
    restart, so that run is 80 time units (18.1 s: the stop 8 s in, the restart 2 s later, and
    the 6 s allowed for the return end 2 s before the run), the inversion's 60 (13.5 s)."""
    from diagnostic_msgs.msg import DiagnosticArray
    env = ros_env()
    n, ex = probe(env)
    levels = []          # (monotonic time, level, message) of the observer's status
    values = {}          # the newest observer status's key/values

    def on_diag(m):
        for st in m.status:
            if st.name == "wip_observer: estimate":
                levels.append((time.monotonic(), st.level[0], st.message))
                values.update({kv.key: kv.value for kv in st.values})
    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    params = (*SETUPS[setup], "ros.mode:=realtime", "ros.diagnostics_period:=0.5")
    duration = 80.0 if setup == "ukf" else 60.0
    periods = round(duration / 0.1)
    drivers = {d[0]: driver(procs, env, *d) for d in DRIVERS}
    obs = node(procs, "wip_observer_node.observer_node", env, params, OBSERVER_REMAPS)
    pid = node(procs, "wip_pid_node.pid_node", env, params)
    # A robot is held until its controller runs: the plant (the robot) is configured, so the
    # PID's command is matched and the chain subscribes down to the observer's driver topics,
    # and activated (lifecycle_msgs, as a manager would) once the observer reads every driver.
    wired = [d[4] for d in DRIVERS] + (["/robot/paper_accel"] if setup == "inversion" else [])
    # 200 Hz of plant samples for the drivers to take theirs from (at most 5 ms old, each
    # stamped as it was taken): the 2-core machine runs seven processes here, and at 500 Hz
    # the plant and the drivers' callbacks took both cores (the plant then skipped a fifth of
    # its samples), which tests the machine, not the observer.
    plant = node(procs, "wip_sim_node.plant_node", env,
                 (*params, f"ros.duration:={duration}", "ros.sensor_rate_hz:=200.0",
                  "ros.autostart:=false"), PLANT_REMAPS)
    lifecycle(n, ex, "/wip_plant", "configure")
    t_end = time.monotonic() + 60
    while not all(n.count_publishers(t) and n.count_subscribers(t) for t in wired):
        assert time.monotonic() < t_end, "the observer did not subscribe to the drivers"
        ex.spin_once(timeout_sec=0.05)
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    lifecycle(n, ex, "/wip_plant", "activate")
    stopped_at = restarted_at = None
    t_end = time.monotonic() + 120
    started = None
    while plant.poll() is None:
        assert time.monotonic() < t_end, "the plant did not finish"
        ex.spin_once(timeout_sec=0.05)
        if started is None and levels:
            started = time.monotonic()
        if setup != "ukf" or started is None:
            continue
        now = time.monotonic()
        if stopped_at is None and now - started > 8.0:
            # Stopped, not killed: a process killed by SIGKILL can leave Fast DDS's
            # shared-memory transport stalled for the other readers of its peers (Fast-DDS
            # #5469; here every driver's topic went silent at the observer within 0.5 s, in
            # one run of three), which is the middleware's fault and not the observer's.
            drivers["encoder"].send_signal(signal.SIGINT)
            stopped_at = now
        elif stopped_at and restarted_at is None and now - stopped_at > 2.0:
            drivers["encoder"] = driver(procs, env, *DRIVERS[2], seed=1)
            restarted_at = now
    pl = summary(plant)
    ob = summary(obs)
    pi = summary(pid)
    for k, pr in drivers.items():
        if pr.poll() is None:
            pr.send_signal(signal.SIGINT)
            out, err = pr.communicate(timeout=20)
            assert "published" in out, (k, pr.returncode, err[-2000:])
    brief = ({k: pl[k] for k in ("t", "fallen", "deadline_misses", "zeroed", "fall")},
             {k: ob.get(k) for k in ("updates", "invalid_estimates", "instants_without_estimate",
                                     "status", "fusion")},
             {k: pi.get(k) for k in ("commands", "watchdog_trips", "latency_p50_ms",
                                     "latency_p99_ms", "latency_max_ms")},
             [(round(t - (stopped_at or 0), 2), lv, m) for t, lv, m in levels])
    print(json.dumps({"plant": pl, "observer": ob, "pid": pi, "levels": brief[3]}, default=str))
    assert pl["fallen"] is False and pl["periods"] == periods, brief
    assert 0.9 * periods <= ob["updates"] <= 1.1 * periods, (brief, ob)
    assert ob["invalid_estimates"] <= 20, (brief, ob)
    fu = ob["fusion"]
    for topic, measures in (("/robot/imu", "gyro"), ("/robot/accel", "accel"),
                            ("/robot/joint_states", "encoder")):
        if setup == "inversion" and topic == "/robot/accel":
            assert fu[topic + ".measures"] == "nothing"        # the paper's channels are used
            topic, measures = "/robot/paper_accel", "accel"
        assert fu[topic + ".measures"] == measures and fu[topic + ".used"] > periods / 2, \
            (topic, fu)
        # /diagnostics says the same, per topic
        assert values[topic + ".measures"] == measures and \
            int(values[topic + ".used"]) > periods / 2
    assert pi["commands"] >= 0.9 * periods
    if stopped_at is not None:
        warn = [t for t, lv, _m in levels if stopped_at < t and lv >= 1]
        assert warn and warn[0] - stopped_at <= 1.0, (levels, stopped_at)
        # A fresh driver process takes a second or two to start and be matched.
        back = [t for t, lv, _m in levels if t > restarted_at and lv == 0]
        assert back and back[0] - restarted_at < 6.0, [
            (round(t - stopped_at, 2), lv, m) for t, lv, m in levels]
