"""Realtime mode, topic remapping and runtime parameters over real DDS (private netns)."""
import signal
import subprocess
import sys
import time

import pytest

from ros_util import (bringup, CONFIG, needs_netns, probe, procs, read_trace,  # noqa: F401
                      ros_env)                                     # (probe, procs: fixtures)

pytestmark = needs_netns


@pytest.mark.serial
def test_realtime_paper_run_stays_upright(procs, tmp_path):  # noqa: F811
    """Wall-clock timers, 1 kHz sensors (rounded to 23 samples per 22.58 ms period)."""
    trace = tmp_path / "trace.csv"
    code, s, out = bringup(procs, ros_env(), ["--mode", "realtime", "--duration", "22",
                                              "--trace", str(trace)], 90, tmp_path)
    assert code == 0, out
    pl = s["plant"]
    assert pl["fallen"] is False
    assert pl["periods"] == 220
    assert pl["commands"] > 150            # most periods got their command
    assert pl["samples"] > 1000            # loaded machines publish fewer than 5060
    rows = read_trace(trace)
    assert max(abs(float(r[2])) for r in rows) < 0.2
    assert "deadline misses=" in out and "fallen: no" in out
    # The end of the run is not a fault (the manager deactivates the PID as the plant ends).
    assert s["pid"]["watchdog_trips"] == 0 and "watchdog trips=0" in out, s["pid"]
    assert s["observer"]["lifecycle_state"] == "inactive"


@pytest.mark.serial
def test_sensor_topics_remap_the_ros_way(procs, probe, tmp_path):  # noqa: F811
    """--remap wip/imu:=/real/imu (passed to every node as -r): the sensor observer runs on
    the remapped names and nothing is published on the defaults."""
    from sensor_msgs.msg import Imu, JointState
    from wip_ros.contract import BEST_EFFORT
    env = ros_env()
    node, ex = probe(env)
    got = {"imu": 0, "wheel": 0, "default": 0}
    node.create_subscription(Imu, "/real/imu", lambda m: got.__setitem__("imu", got["imu"] + 1),
                             BEST_EFFORT)
    node.create_subscription(JointState, "/real/wheel",
                             lambda m: got.__setitem__("wheel", got["wheel"] + 1), BEST_EFFORT)
    node.create_subscription(Imu, "/wip/imu",
                             lambda m: got.__setitem__("default", got["default"] + 1), BEST_EFFORT)
    # This probe reads the loop's topics like a recorder (ros.recorders=1), so the nodes wait
    # for it too instead of taking its sensor subscriptions for the observer's.
    from std_msgs.msg import Float64MultiArray
    from geometry_msgs.msg import AccelWithCovarianceStamped
    for typ, name in ((JointState, "/wip/true_state"), (JointState, "/wip/estimate"),
                      (AccelWithCovarianceStamped, "/wip/paper_accel"),
                      (Float64MultiArray, "/wip/effort_controller/commands")):
        node.create_subscription(typ, name, lambda m: None, BEST_EFFORT)
    js = tmp_path / "s.json"
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet",
            "--json", str(js), "--mode", "realtime", "--duration", "15",
            "--set", "observer.method=inversion", "--set", "ros.recorders=1",
            "--remap", "wip/imu:=/real/imu", "--remap", "wip/wheel/joint_states:=/real/wheel"]
    pr = procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    seen_topics = set()
    while pr.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        seen_topics |= {n for n, _ in node.get_topic_names_and_types()}
    out = pr.communicate(timeout=30)[0]
    assert pr.returncode == 0, out
    import json
    s = json.loads(js.read_text())
    assert got["imu"] > 100 and got["wheel"] > 100
    assert got["default"] == 0 and node.count_publishers("/wip/imu") == 0
    assert "/real/imu" in seen_topics and "/real/wheel" in seen_topics
    assert s["observer"]["updates"] > 100 and s["observer"]["method"].startswith("inversion")
    assert s["plant"]["fallen"] is False


def _call(node, ex, srv_type, service, request, what):
    """Call a service, asking again where no answer came.

    Fast DDS drops a response whose client reply reader the server has not matched yet
    (wait_for_service only sees the request side), which a loaded start-up makes likely;
    the parameter calls here are idempotent, so a repeat is safe.
    """
    cli = node.create_client(srv_type, service)
    assert cli.wait_for_service(timeout_sec=30)
    for _ in range(4):
        fut = cli.call_async(request)
        ex.spin_until_future_complete(fut, timeout_sec=10)
        if fut.done():
            node.destroy_client(cli)
            return fut.result()
        cli.remove_pending_request(fut)
    raise AssertionError(f"no answer {what}")


def _set(node, ex, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return _call(node, ex, SetParameters, "/wip_pid/set_parameters", req,
                 f"setting {name}").results[0]


def _get(node, ex, name):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    res = _call(node, ex, GetParameters, "/wip_pid/get_parameters",
                GetParameters.Request(names=[name]), f"getting {name}")
    return parameter_value_to_python(res.values[0])


def test_gain_changes_at_runtime_and_bad_values_are_refused(procs, probe, tmp_path):  # noqa: F811
    """On a lockstep run that lasts until Ctrl-C (which the test then sends: a clean stop with
    a summary), ros2-param-style calls on /wip_pid change k1 and are refused bad values."""
    env = ros_env()
    node, ex = probe(env)
    js = tmp_path / "s.json"
    argv = [sys.executable, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet",
            "--json", str(js), "--mode", "lockstep", "--duration", "1e6"]
    pr = procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    ok = _set(node, ex, "k1", 2)            # an integer for a float: the way people type it
    assert ok.successful, ok.reason
    unstable = _set(node, ex, "k1", -1.0)   # in its declared range, but the loop diverges
    assert not unstable.successful and "spectral radius" in unstable.reason, unstable.reason
    bad_type = _set(node, ex, "k1", "fast")
    assert not bad_type.successful
    too_big = _set(node, ex, "k2", 5e6)
    assert not too_big.successful and too_big.reason
    negative = _set(node, ex, "torque_limit", -1.0)
    assert not negative.successful
    timeout0 = _set(node, ex, "ros.watchdog_timeout", 0.0)   # open lower bound: Spec.check
    assert not timeout0.successful and "ros.watchdog_timeout" in timeout0.reason
    frozen = _set(node, ex, "zeta", 5.0)
    assert not frozen.successful                              # model parameters are read-only
    assert _get(node, ex, "k1") == 2.0 and _get(node, ex, "k2") == 0.2
    from rcl_interfaces.srv import ListParameters
    names = set(_call(node, ex, ListParameters, "/wip_pid/list_parameters",
                      ListParameters.Request(), "listing").result.names)
    # ros2 param list /wip_pid: the PID's groups (wip_ros.ros_params.NODE_GROUPS) only.
    assert {"k1", "dt", "model", "initial.A", "ros.watchdog_timeout"} <= names
    assert not any(n.startswith(("sensors.", "observer.", "slip.")) for n in names)
    # Ctrl-C only once the loop runs (lockstep publishes /clock), however slow the start-up.
    from rosgraph_msgs.msg import Clock as ClockMsg
    ticks = []
    node.create_subscription(ClockMsg, "/clock", ticks.append, 10)
    spin_until = time.monotonic() + 60.0
    while len(ticks) < 20 and time.monotonic() < spin_until and pr.poll() is None:
        ex.spin_once(timeout_sec=0.05)
    assert len(ticks) >= 20, "the lockstep loop did not start"
    pr.send_signal(signal.SIGINT)                       # Ctrl-C ends the run cleanly
    out = pr.communicate(timeout=60)[0]
    assert pr.returncode == 0, out
    assert "fallen: no" in out
    import json
    pid = json.loads(js.read_text())["pid"]
    assert pid["k1"] == 2.0 and pid["k2"] == 0.2


@pytest.mark.parametrize("module, arg, name", [
    ("wip_pid_node.pid_node", "k1:=fast", "k1"),
    ("wip_sim_node.plant_node", "dt:=-0.1", "dt"),
    ("wip_observer_node.observer_node", "ros.mode:=sometimes", "ros.mode"),
])
def test_a_bad_start_up_parameter_stops_the_node_naming_it(module, arg, name):
    r = subprocess.run([sys.executable, "-m", module, "--ros-args", "--params-file", CONFIG,
                        "-p", arg], env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert f"'{name}'" in r.stderr and "allowed" in r.stderr


def test_bringup_refuses_a_bad_parameter_before_starting_anything():
    r = subprocess.run([sys.executable, "-m", "wip_bringup.bringup", "--config", CONFIG,
                        "--set", "h=0.5"], env=ros_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "'h'" in r.stderr
