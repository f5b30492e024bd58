"""Issue 6: bad input on every subscriber, bad parameters, killed nodes, falls, message loss.

The property tests (hypothesis) need no DDS. The others start nodes and run only inside a
private network namespace (scripts/in-netns.sh), each with its own ROS_DOMAIN_ID; every
process has a timeout and is killed at teardown (Procs). Recording under faults:
test_reliability_bags.py.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ros_util import (bringup, CONFIG, needs_netns, Procs, procs, read_trace,  # noqa: F401
                      ros_env)                                               # (procs: fixture)
from ros_util import probe  # noqa: F401  (fixture)

from sensor_msgs.msg import JointState
from wip_ros import ros_params
from wip_ros import convert

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
PY = sys.executable


# -- 1. property tests: conversions and the observer node's pipeline, no DDS ---------------------
@settings(max_examples=300, deadline=None)
@given(names=st.lists(st.sampled_from(["wheel_joint", "other", ""]), max_size=3),
       pos=st.lists(floats, max_size=3), vel=st.lists(floats, max_size=3),
       eff=st.lists(floats, max_size=3))
def test_parse_wheel_lets_only_a_rejection_escape(names, pos, vel, eff):
    m = JointState(name=names, position=pos, velocity=vel, effort=eff)
    try:
        angle, v, effort = convert.parse_wheel(m, "wheel_joint", 1000.0)
    except convert.Rejected as e:
        assert e.kind in ("bad_length", "wrong_frame", "not_finite", "out_of_range")
        return
    assert math.isfinite(angle) and (math.isnan(v) if not vel else math.isfinite(v))
    assert abs(v) <= 1000.0 or math.isnan(v)
    assert math.isfinite(effort) or math.isnan(effort)


_params = {}
TOPICS = {"imu": "/wip/imu", "accel": "/wip/accel", "paper_accel": "/wip/paper_accel",
          "wheel": "/wip/wheel/joint_states"}


def bridge(method):
    """The observer node's bridge to the core (no ROS), fresh for each example."""
    from wip_observer_node import core_bridge
    if method not in _params:
        _params[method] = ros_params.load(CONFIG, [f"observer.method={method}",
                                                   "ros.mode=lockstep"])
    return core_bridge.make_bridge(_params[method], TOPICS)


reading = st.tuples(floats, floats, floats, floats, floats, st.booleans())


@pytest.mark.parametrize("method", ["inversion", "small_angle", "ukf"])
@settings(max_examples=60, deadline=None)
@given(readings=st.lists(reading, min_size=1, max_size=8))
def test_observer_node_pipeline_never_raises_nor_publishes_nan(method, readings):
    """Arbitrary gyro, accelerometer and encoder values (NaN, Inf, huge, lost) through the
    node's path: message -> parse (range checks) -> fusion front end -> core observer ->
    estimate message. Only counted rejections leave it, every lockstep instant gets its
    estimate, and no estimate or covariance message carries a NaN."""
    b = bridge(method)
    estimates = 0
    for k, (gyro, a0, a1, angle, vel, lost) in enumerate(readings):
        ns = k * b.period_ns
        t = ns * 1e-9
        msgs = {"imu": lambda: {"gyro": convert.parse_imu(
                    convert.imu_msg(t, "imu_link", gyro, None, 0.0, (0.0, 0.0)), "imu_link", 34.9,
                    156.9)[0]},
                "paper_accel": lambda: {"accel": convert.parse_paper_accel(
                    convert.paper_accel_msg(t, (a0, a1), (0.0, 0.0)), 156.9)},
                "wheel": lambda: dict(zip(("angle", "rate", "effort"), convert.parse_wheel(
                    JointState(name=["wheel_joint"], position=[angle], velocity=[vel]),
                    "wheel_joint", 1000.0)))}
        for role, parse in msgs.items():
            try:
                if lost:
                    raise convert.Rejected("dropped", "lost")
                b.sensor(role, ns, ns, **parse())
            except convert.Rejected:
                b.refused(role, ns)
        if b.takes_command and k:
            b.command(0.0, ns)
        for t_k in b.due(ns):
            est = b.estimate(t_k)
            estimates += 1
            msg = convert.named_msg(t_k, convert.estimate_values(est))
            assert all(math.isfinite(x) for x in msg.position)
            assert "valid" in msg.name
            if est.valid:
                assert {"alpha", "alpha_dot", "u"} <= set(msg.name)
            cov = getattr(est, "covariance", None)
            if cov is not None and est.valid:
                data = convert.covariance_msg(list("abcde"), cov).data
                assert all(math.isfinite(x) for x in data)
    assert estimates == len(readings)


# -- 1. bad input on every subscriber, over DDS --------------------------------------------------
def start_node(procs, module, env, *params, config=CONFIG):  # noqa: F811
    argv = [PY, "-m", module, "--ros-args", "--params-file", config]
    for p in params:
        argv += ["-p", p]
    return procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def stop_and_summary(pr, sig=signal.SIGINT):
    pr.send_signal(sig)
    out, err = pr.communicate(timeout=30)
    line = [x for x in out.splitlines() if x.startswith("WIP_SUMMARY ")]
    assert line, f"no summary:\n{out}\n{err}"
    return json.loads(line[-1][len("WIP_SUMMARY "):]), err


def spin_for(ex, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)


def wait_for(ex, cond, timeout, what):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        ex.spin_once(timeout_sec=0.05)


def diag_values(statuses, name):
    """key -> value of the newest /diagnostics status called name."""
    mine = [s for s in statuses if s.name == name]
    return ({kv.key: kv.value for kv in mine[-1].values}, mine[-1]) if mine else ({}, None)


@pytest.mark.serial
@needs_netns
def test_every_subscriber_rejects_counts_and_throttles_bad_input(procs, probe):  # noqa: F811
    """PID (estimate), plant (command), observer (IMU, encoder and, for the UKF, the command):
    each bad message is rejected with its kind, counted in the summary and in /diagnostics,
    logged at most once a second per kind, and the node keeps working."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64MultiArray
    from wip_ros.contract import RELIABLE
    env = ros_env()
    node, ex = probe(env)
    common = ("ros.diagnostics_period:=0.3",)
    # ros.recorders:=1: the PID reads estimates only once its command is matched by the plant
    # *and* the UKF observer, so neither misses one of its two commands.
    pid = start_node(procs, "wip_pid_node.pid_node", env, "ros.watchdog_timeout:=5.0",
                     "ros.recorders:=1", *common)
    # ros.controller:='': the probe's commands are taken (and checked), not refused as foreign.
    plant = start_node(procs, "wip_sim_node.plant_node", env, "ros.mode:=lockstep",
                       "torque_limit:=1.0", "ros.controller:=''", *common)
    # lockstep: reliable subscriptions, so every message sent is received and counted.
    obs = start_node(procs, "wip_observer_node.observer_node", env, "observer.method:=ukf",
                     "ros.mode:=lockstep", "ros.controller:=''", *common)
    est = node.create_publisher(JointState, "/wip/estimate", RELIABLE)
    cmd = node.create_publisher(Float64MultiArray, "/wip/effort_controller/commands", RELIABLE)
    imu = node.create_publisher(Imu, "/wip/imu", RELIABLE)
    wheel = node.create_publisher(JointState, "/wip/wheel/joint_states", RELIABLE)
    diags = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: diags.extend(m.status), 50)
    # The plant and the observer (UKF) both subscribe to the command topic.
    wait_for(ex, lambda: (est.get_subscription_count() >= 1 and imu.get_subscription_count() >= 1
                          and wheel.get_subscription_count() >= 1
                          and cmd.get_subscription_count() >= 2), 60, "the nodes to subscribe")
    spin_for(ex, 0.5)
    now = time.time()

    def estimate(t, **v):
        est.publish(convert.named_msg(t, {"valid": 1.0, **v}))

    estimate(now, alpha=0.05, alpha_dot=0.0)                 # good: a command follows
    bad_estimates = [
        JointState(header=convert.named_msg(now + 0.1, {}).header,
                   name=["valid", "alpha", "alpha_dot"],
                   position=[1.0, math.nan, 0.0]),    # named_msg itself never carries a NaN
        JointState(name=["valid", "alpha", "alpha_dot"], position=[1.0, 0.1]),     # length
        convert.named_msg(now + 0.2, {"valid": 1.0, "alpha": 5.0, "alpha_dot": 0.0}),    # > pi
        convert.named_msg(now + 0.3, {"valid": 1.0, "alpha": 0.0, "alpha_dot": 1e4}),    # rate
        convert.named_msg(now - 10.0, {"valid": 1.0, "alpha": 0.0, "alpha_dot": 0.0}),   # order
        convert.named_msg(now + 100.0, {"valid": 1.0, "alpha": 0.0, "alpha_dot": 0.0}),  # future
        convert.named_msg(now + 0.4, {"valid": 1.0, "alpha": 0.0}),                   # no alpha'
    ]
    for m in bad_estimates:
        est.publish(m)
    for data in ([], [1.0, 2.0], [math.nan], [math.inf], [5.0]):   # 5 > torque_limit
        cmd.publish(Float64MultiArray(data=data))
    for k in range(40):                                            # a burst of one kind
        m = convert.imu_msg(now + 0.01 * k, "imu_link", math.nan, (9.8, 0.0), 0.0, (0.0, 0.0))
        imu.publish(m)
        spin_for(ex, 0.005)
    imu.publish(convert.imu_msg(now + 1.0, "camera_link", 0.0, (9.8, 0.0), 0.0, (0.0, 0.0)))
    wheel.publish(JointState(name=["wheel_joint"], position=[0.1, 0.2]))
    wheel.publish(convert.wheel_msg(now + 2.0, "wheel_joint", 0.1, 5e3))
    spin_for(ex, 0.3)
    estimate(time.time(), alpha=-0.05, alpha_dot=0.0)        # still working after all that
    spin_for(ex, 1.5)                                        # several diagnostics periods
    pid_s, pid_err = stop_and_summary(pid)
    plant_s, _ = stop_and_summary(plant)
    obs_s, obs_err = stop_and_summary(obs)

    assert pid_s["commands"] == 2, pid_s
    assert pid_s["rejected_by_kind"] == {"not_finite": 1, "bad_length": 2, "out_of_range": 2,
                                         "out_of_order": 1, "future_stamp": 1}
    # The plant counts what the probe sent plus the PID's two commands as good ones.
    assert plant_s["rejected_by_kind"] == {"bad_length": 2, "not_finite": 2, "out_of_range": 1}
    assert plant_s["commands"] >= 2
    ok = obs_s["rejected_by_kind"]
    # The UKF observer also reads the command topic: 2 NaN/Inf and 2 bad-length commands.
    assert ok["not_finite"] == 40 + 2 and ok["wrong_frame"] == 1, ok
    assert ok["bad_length"] == 1 + 2 and ok["out_of_range"] == 1, ok
    # Throttled: 40 NaN readings in well under a second give one log line for that kind.
    assert obs_err.count("rejected (not_finite") <= 2, obs_err
    assert pid_err.count("rejected (") <= 5
    # Counted on /diagnostics too, per kind.
    v, st_pid = diag_values(diags, "wip_pid: control")
    assert v.get("rejected.out_of_range") == "2" and v.get("rejected.future_stamp") == "1", v
    assert st_pid.level == bytes([convert.WARN])
    v, _ = diag_values(diags, "wip_plant: loop")
    assert v.get("rejected.not_finite") == "2" and v.get("rejected.out_of_range") == "1", v
    v, _ = diag_values(diags, "wip_observer: estimate")
    assert v.get("rejected.not_finite") == "42" and v.get("rejected.wrong_frame") == "1", v


# -- 2. invalid parameters in the parameter file --------------------------------------------------
def bad_config(tmp_path, replace: dict):
    with open(CONFIG, encoding="utf-8") as fh:
        text = fh.read()
    for old, new in replace.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return str(path)


BAD_FILES = [
    ("wip_sim_node.plant_node", {"    dt: 0.1 ": "    dt: -0.1 "}, "dt", "(0.0"),
    ("wip_pid_node.pid_node", {"    h: 0.01 ": "    h: 0.5 "}, "h", "h <= dt"),
    ("wip_observer_node.observer_node", {"model: paper_relative ": "model: gaussian "},
     "sensors.model", "'paper_relative'"),
    ("wip_pid_node.pid_node", {"    k1: 1.7": "    k1: fast"}, "k1", "float"),
    ("wip_pid_node.pid_node", {"    k2: 0.2": "    k2: [1.0, 2.0]"}, "k2", "float"),
]


@needs_netns
@pytest.mark.parametrize("module, replace, name, allowed", BAD_FILES,
                         ids=["negative-dt", "h-above-dt", "unknown-noise-model",
                              "gain-string", "gain-list"])
def test_a_bad_value_in_the_parameter_file_stops_the_node_naming_it(tmp_path, module, replace,
                                                                    name, allowed):
    path = bad_config(tmp_path, replace)
    r = subprocess.run([PY, "-m", module, "--ros-args", "--params-file", path],
                       env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"'{name}'" in r.stderr and "allowed" in r.stderr and allowed in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


@needs_netns
def test_a_parameter_file_that_is_not_yaml_stops_node_and_bringup_naming_it(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("/**:\n  ros__parameters:\n    dt: [0.1\n")
    r = subprocess.run([PY, "-m", "wip_pid_node.pid_node", "--ros-args", "--params-file",
                        str(path)], env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and str(path) in r.stderr and "valid YAML" in r.stderr, r.stderr
    assert "line 4" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([PY, "-m", "wip_bringup.bringup", "--config", str(path)], env=ros_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and str(path) in r.stderr and "valid YAML" in r.stderr, r.stderr
    assert "line 4" in r.stderr and "Traceback" not in r.stderr


def test_bringup_refuses_a_bad_parameter_file_before_starting_anything(tmp_path):
    path = bad_config(tmp_path, {"model: paper_relative ": "model: gaussian "})
    r = subprocess.run([PY, "-m", "wip_bringup.bringup", "--config", path], env=ros_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "'sensors.model'" in r.stderr and "allowed" in r.stderr
    assert "wip-bringup: mode=" not in r.stdout          # nothing ran


# -- 3. faults: the observer killed and restarted, the PID killed (realtime) --------------------
# A tall robot (wheel_radius 40 m: T = 4.52 s, a 452 ms control period) so that restarting a
# node on a loaded machine (5 s here: imports, warm-up, discovery) is short against the
# pendulum's time constant: the lean it gathers meanwhile at zero torque stays small enough
# to be caught (at 10 m it reached 0.8 rad and the robot fell in one run of four). The
# dynamics in model units are the paper's.
TALL = ("ros.mode:=realtime", "wheel_radius:=40.0", "ros.sensor_rate_hz:=50.0",
        "ros.watchdog_timeout:=0.6", "ros.torque_zero_after:=1.5", "observer.method:=inversion")


@pytest.mark.serial
@needs_netns
def test_killed_observer_zero_torque_then_resume_killed_pid_hold_then_zero(
        procs, probe, tmp_path):  # noqa: F811
    from std_msgs.msg import Float64MultiArray
    from wip_ros.contract import BEST_EFFORT
    env = ros_env()
    node, ex = probe(env)
    got = []
    node.create_subscription(Float64MultiArray, "/wip/effort_controller/commands",
                             lambda m: got.append((time.monotonic(), m.data[0])), BEST_EFFORT)
    trace = tmp_path / "trace.csv"
    plant = start_node(procs, "wip_sim_node.plant_node", env, *TALL,
                       f"ros.trace_csv:={trace}")
    obs = start_node(procs, "wip_observer_node.observer_node", env, *TALL)
    pid = start_node(procs, "wip_pid_node.pid_node", env, *TALL)
    nonzero = lambda since: [u for t, u in got if t > since and u != 0.0]  # noqa: E731
    wait_for(ex, lambda: len(nonzero(0.0)) >= 8, 90, "the loop to run")

    os.killpg(obs.pid, signal.SIGKILL)                       # observer gone
    obs.wait(10)
    t_kill = time.monotonic()
    spin_for(ex, 2.5)
    gone = [u for t, u in got if t > t_kill + 1.2]           # watchdog 0.6 s + a period + slack
    assert len(gone) >= 3 and all(u == 0.0 for u in gone), gone
    assert plant.poll() is None, "plant ended during the outage"

    t_back = time.monotonic()
    start_node(procs, "wip_observer_node.observer_node", env, *TALL)       # restarted
    wait_for(ex, lambda: len(nonzero(t_back)) >= 5, 90, "control to resume")
    assert plant.poll() is None

    os.killpg(pid.pid, signal.SIGKILL)                       # PID gone
    pid.wait(10)
    spin_for(ex, 4.0)                                  # > torque_zero_after + 4 periods
    s, _ = stop_and_summary(plant)
    assert s["zeroed"] >= 1 and s["deadline_misses"] >= 6        # 4 s without the PID: ~8
    rows = read_trace(trace)
    u = [float(r[6]) for r in rows]
    # The tail: the last command held for ~torque_zero_after (1.5 s = 3.3 periods), then zero.
    # The last command is the trace's: the PID may send one more after the probe's last
    # sample and before the kill.
    k = len(u)
    while k and u[k - 1] == 0.0:
        k -= 1
    held = k
    while held and u[held - 1] == u[k - 1]:
        held -= 1
    assert len(u) - k >= 3, u[-20:]
    assert 3 <= k - held <= 10 and u[k - 1] != 0.0, u[-20:]
    # The plant says whether the pendulum fell, and the trace agrees.
    fell = max(abs(float(r[2])) for r in rows) > 1.2
    assert s["fallen"] is fell and (s["fall"] is None) is (not fell)


@pytest.mark.serial
@needs_netns
def test_killed_pid_in_lockstep_plant_holds_exactly_torque_zero_after_then_zeroes(
        procs, probe, tmp_path):  # noqa: F811
    """Lockstep: without commands the plant times each period out (ros.command_timeout),
    holds the last torque while the plant clock since the last command is within
    ros.torque_zero_after (0.5 s = 22 periods of 22.58 ms), then zeroes it."""
    from std_msgs.msg import Float64MultiArray
    from wip_ros.contract import RELIABLE
    env = ros_env()
    node, ex = probe(env)
    got = []
    node.create_subscription(Float64MultiArray, "/wip/effort_controller/commands",
                             lambda m: got.append(m.data[0]), RELIABLE)
    trace = tmp_path / "trace.csv"
    ls = ("ros.mode:=lockstep", "ros.command_timeout:=0.05")
    plant = start_node(procs, "wip_sim_node.plant_node", env, *ls, f"ros.trace_csv:={trace}")
    start_node(procs, "wip_observer_node.observer_node", env, *ls)
    pid = start_node(procs, "wip_pid_node.pid_node", env, *ls, "use_sim_time:=true")
    wait_for(ex, lambda: len(got) >= 100, 90, "the lockstep loop to run")
    os.killpg(pid.pid, signal.SIGKILL)
    pid.wait(10)
    # >= 23 timed-out periods of 0.05 s, then zeros. After a SIGKILL the plant's first
    # publishes can each wait about 1 s while Fast DDS's shared-memory transport checks that
    # the dead reader's port is gone (two such waits, in about one run in ten here).
    spin_for(ex, 6.0)
    s, _ = stop_and_summary(plant)
    u = [float(r[6]) for r in read_trace(trace)]
    k = len(u)
    while k and u[k - 1] == 0.0:
        k -= 1
    held = k
    while held and u[held - 1] == u[k - 1]:
        held -= 1
    assert len(u) - k >= 5 and u[k - 1] != 0.0, u[-40:]
    # The last commanded period, then 22 held (22 x 22.58 ms = 0.497 s <= 0.5 s), then zero.
    assert k - held == 1 + 22, (k - held, u[-40:])
    assert s["timeouts"] >= 22 + 5 and s["zeroed"] >= 5
    # Unpowered, it may well have fallen by now: the plant says so, as its trace does.
    fell = max(abs(float(r[2])) for r in read_trace(trace)) > 1.2
    assert s["fallen"] is fell


# -- 3. a fall ends the run cleanly, on /diagnostics and in the summary -------------------------
@needs_netns
def test_a_fall_is_reported_on_diagnostics_and_ends_the_run_with_code_1(
        procs, probe, tmp_path):  # noqa: F811
    from diagnostic_msgs.msg import DiagnosticArray
    env = ros_env()
    node, ex = probe(env)
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64MultiArray
    from wip_ros.contract import RELIABLE
    diags = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(m.status),
                             50)
    # The probe subscribes like a recorder (ros.recorders = 1), so the plant, whose run lasts
    # a fraction of a second, starts only once this participant is matched.
    from geometry_msgs.msg import AccelWithCovarianceStamped
    for typ, topic in ((Imu, "/wip/imu"), (JointState, "/wip/wheel/joint_states"),
                       (AccelWithCovarianceStamped, "/wip/paper_accel"),
                       (JointState, "/wip/true_state"), (Clock, "/clock"),
                       (Float64MultiArray, "/wip/effort_controller/commands"),
                       (JointState, "/wip/estimate")):
        node.create_subscription(typ, topic, lambda m: None, RELIABLE)
    js = tmp_path / "s.json"
    argv = [PY, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet", "--json", str(js),
            "--mode", "lockstep", "--duration", "100", "--set", "k1=0.0", "--set", "k2=0.0",
            "--set", "k3=0.0", "--set", "allow_unstable_gains=true",   # no control: it falls
            "--set", "ros.recorders=1"]
    pr = procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    end = time.monotonic() + 120
    while pr.poll() is None:
        assert time.monotonic() < end, "wip-bringup did not end"
        ex.spin_once(timeout_sec=0.05)
    out = pr.communicate(timeout=30)[0]
    spin_for(ex, 0.3)
    assert pr.returncode == 1, out
    s = json.loads(js.read_text())
    pl = s["plant"]
    assert pl["fallen"] is True and abs(pl["fall"]["alpha"]) > 1.2 and pl["t"] < 100
    assert pl["fall"]["t"] == pytest.approx(pl["t"])
    assert "fallen: YES: |alpha| = " in out and "> fall_limit 1.2" in out
    assert s["observer"] is not None and s["pid"] is not None   # every node stopped cleanly
    falls = [st for st in diags
             if st.name == "wip_plant: loop" and st.level == bytes([convert.ERROR])]
    assert falls and falls[-1].message.startswith("fallen: |alpha|"), [d.message for d in diags]
    v = {kv.key: kv.value for kv in falls[-1].values}
    assert v["fallen"] == "True" and float(v["fall.alpha"]) == pl["fall"]["alpha"]


# -- 4. message loss ------------------------------------------------------------------------------
@needs_netns
@pytest.mark.parametrize("method", ["ukf", "inversion"])
def test_sensor_loss_degrades_gracefully(procs, tmp_path, method):  # noqa: F811
    """30 % of the sensor messages dropped, each topic on its own: the UKF fuses whatever came
    and forecasts through a period that lost everything (invalid only when nothing came for
    observer.fusion.max_age), the inversion uses a value one period old and is invalid when a
    quantity is older (the PID holds its command); the lockstep loop never stalls and stays
    upright."""
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", "60",
                                              "--set", f"observer.method={method}",
                                              "--set", "ros.sensor_drop_rate=0.3",
                                              # a loaded machine must not time a period out
                                              "--set", "ros.command_timeout=10.0"], 120,
                           tmp_path)
    assert code == 0, out
    pl, ob, pid = s["plant"], s["observer"], s["pid"]
    assert pl["fallen"] is False and pl["periods"] == 600 and pl["timeouts"] == 0
    topics = ("/wip/imu", "/wip/paper_accel", "/wip/wheel/joint_states")
    assert set(ob["dropped"]) == set(topics)
    assert 0.25 * 3 * 601 < sum(ob["dropped"].values()) < 0.35 * 3 * 601
    assert ob["updates"] == 601 and pid["commands"] == 601
    assert pid["invalid_estimates"] == ob["invalid_estimates"]
    if method == "ukf":
        # all three lost in two periods running: 0.027^2 per period
        assert ob["invalid_estimates"] <= 5
    else:
        # some quantity lost in two periods running: 1 - (1 - 0.09)^3 = 0.25 per period
        assert 0.15 * 601 < ob["invalid_estimates"] < 0.35 * 601
    assert "injected loss: dropped" in out
