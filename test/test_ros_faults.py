"""Single nodes fed over DDS by this test: the observer's rejections, the PID's watchdog."""
import json
import math
import signal
import subprocess
import sys
import time

from ros_util import CONFIG, needs_netns, procs, ros_env  # noqa: F401 (procs: fixture)
from ros_util import probe  # noqa: F401  (fixture)

pytestmark = needs_netns


def start_node(procs, module, env, *params):  # noqa: F811
    argv = [sys.executable, "-m", module, "--ros-args", "--params-file", CONFIG]
    for p in params:
        argv += ["-p", p]
    return procs.start(argv, env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def stop_and_summary(pr) -> dict:
    pr.send_signal(signal.SIGINT)
    out, err = pr.communicate(timeout=30)
    line = [x for x in out.splitlines() if x.startswith("WIP_SUMMARY ")]
    assert line, f"no summary:\n{out}\n{err}"
    return json.loads(line[-1][len("WIP_SUMMARY "):])


def spin_for(ex, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)


def wait_matched(ex, pubs, timeout=30):
    end = time.monotonic() + timeout
    while any(p.get_subscription_count() < 1 for p in pubs):
        assert time.monotonic() < end, "node did not subscribe"
        ex.spin_once(timeout_sec=0.05)
    spin_for(ex, 0.5)


def test_observer_rejects_and_counts_bad_readings(procs, probe):  # noqa: F811
    from sensor_msgs.msg import Imu, JointState
    from wip_ros import convert
    from wip_ros.contract import RELIABLE
    env = ros_env()
    node, ex = probe(env)
    obs = start_node(procs, "wip_observer_node.observer_node", env,
                     "observer.method:=inversion", "sensors.accel_definition:=body")
    imu = node.create_publisher(Imu, "/wip/imu", RELIABLE)
    wheel = node.create_publisher(JointState, "/wip/wheel/joint_states", RELIABLE)
    # The observer reads its inputs once its estimate has a reader (the PID's place).
    node.create_subscription(JointState, "/wip/estimate", lambda m: None, RELIABLE)
    wait_matched(ex, [imu, wheel])
    t0 = time.time()

    def good(t):
        imu.publish(convert.imu_msg(t, "imu_link", 0.01, (9.8, -0.1), 1e-6, (1e-4, 1e-4)))
        wheel.publish(convert.wheel_msg(t, "wheel_joint", 0.1, 0.5))

    good(t0)
    good(t0 + 0.0226)
    bad = [convert.imu_msg(t0 + 0.03, "imu_link", math.nan, (9.8, 0.0), 0.0, (0.0, 0.0)),
           convert.imu_msg(t0 + 0.031, "base_link", 0.0, (9.8, 0.0), 0.0, (0.0, 0.0)),
           convert.imu_msg(t0 + 0.032, "imu_link", 99.0, (9.8, 0.0), 0.0, (0.0, 0.0)),
           convert.imu_msg(t0 - 5.0, "imu_link", 0.0, (9.8, 0.0), 0.0, (0.0, 0.0)),
           convert.imu_msg(t0 + 100.0, "imu_link", 0.0, (9.8, 0.0), 0.0, (0.0, 0.0))]
    for m in bad:
        imu.publish(m)
        spin_for(ex, 0.05)
    wheel.publish(JointState(name=["wheel_joint"], position=[], velocity=[]))
    wheel.publish(convert.wheel_msg(t0 + 0.04, "other_joint", 0.1, 0.5))
    spin_for(ex, 0.5)
    s = stop_and_summary(obs)
    kinds = s["rejected_by_kind"]
    for k in ("not_finite", "wrong_frame", "out_of_range", "out_of_order", "future_stamp",
              "bad_length"):
        assert kinds.get(k, 0) >= 1, (k, kinds)
    assert kinds["wrong_frame"] >= 2 and s["updates"] == 2


def test_pid_watchdog_zeroes_the_torque_and_resumes(procs, probe):  # noqa: F811
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from wip_ros import convert
    from wip_ros.contract import BEST_EFFORT, RELIABLE
    env = ros_env()
    node, ex = probe(env)
    # A watchdog well above this (loaded) test's own scheduling hiccups.
    pid = start_node(procs, "wip_pid_node.pid_node", env, "ros.watchdog_timeout:=0.3")
    est = node.create_publisher(JointState, "/wip/estimate", RELIABLE)
    got = []
    node.create_subscription(Float64MultiArray, "/wip/effort_controller/commands",
                             lambda m: got.append((time.monotonic(), m.data[0])), BEST_EFFORT)
    wait_matched(ex, [est])
    period = 0.02258

    def feed(seconds, alpha=0.05):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            est.publish(convert.named_msg(time.time(), {"alpha": alpha, "alpha_dot": 0.0,
                                                        "valid": 1.0}))
            spin_for(ex, period)

    feed(0.5)
    live = [u for _, u in got]
    assert live and live[-1] != 0.0
    stop = time.monotonic()
    spin_for(ex, 1.2)                                   # no estimates: watchdog after 0.3 s
    stale = [u for t, u in got if t > stop + 0.6]
    assert stale and all(u == 0.0 for u in stale)
    feed(0.3)
    assert got[-1][1] != 0.0                            # resumed
    s = stop_and_summary(pid)
    assert s["watchdog_trips"] >= 1 and s["stale"] is False


def fed_observer(procs, probe, *params, on_estimate=lambda m: None):  # noqa: F811
    """Start a realtime inversion observer on this test's IMU and encoder publishers (sensor
    QoS, as drivers publish); return (observer process, node, executor, imu, wheel)."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, JointState
    from wip_ros.contract import RELIABLE
    env = ros_env()
    node, ex = probe(env)
    obs = start_node(procs, "wip_observer_node.observer_node", env,
                     "observer.method:=inversion", "sensors.accel_definition:=body", *params)
    imu = node.create_publisher(Imu, "/wip/imu", qos_profile_sensor_data)
    wheel = node.create_publisher(JointState, "/wip/wheel/joint_states", qos_profile_sensor_data)
    node.create_subscription(JointState, "/wip/estimate", on_estimate, RELIABLE)
    wait_matched(ex, [imu, wheel])
    return obs, node, ex, imu, wheel


def feed_upright(ex, imu, wheel, seconds, pause=0.002) -> int:
    """Publish an upright robot's IMU and encoder messages, stamped now; return how many."""
    from wip_ros import convert
    sent = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = time.time()
        imu.publish(convert.imu_msg(t, "imu_link", 0.0, (9.80665, 0.0), 1e-6, (1e-4, 1e-4)))
        wheel.publish(convert.wheel_msg(t, "wheel_joint", 0.1, 0.0))
        sent += 1
        ex.spin_once(timeout_sec=0.0)
        time.sleep(pause)
    return sent


def test_observer_reads_its_sensor_topics_once_per_period(procs, probe):  # noqa: F811
    """Realtime, ros.sensor_read 'period' (the default): a queue too short for a period's
    messages is counted as possibly lossy, a message rosbags cannot build is built by rclpy,
    one neither can build is rejected as malformed, and the estimates keep coming."""
    from rclpy.serialization import serialize_message
    from wip_ros import convert
    estimates = []
    obs, node, ex, imu, wheel = fed_observer(procs, probe, "ros.sensor_queue_depth:=3",
                                             on_estimate=estimates.append)
    sent = feed_upright(ex, imu, wheel, 2.0)     # about 400 Hz: 9 messages per topic a period
    # rclpy's serialize_message pads a JointState so that rosbags refuses it; the other is
    # not CDR at all. Sent apart, so that the short queues keep them.
    spin_for(ex, 0.1)
    wheel.publish(serialize_message(convert.wheel_msg(time.time(), "wheel_joint", 0.1, 0.0)))
    spin_for(ex, 0.1)
    imu.publish(b"\x00\x01\x00\x00" + b"\xff" * 10)
    spin_for(ex, 0.5)
    s = stop_and_summary(obs)
    kinds = s["rejected_by_kind"]
    fusion = s["fusion"]
    assert s["sensor_read"] == "period"
    assert kinds.get("sensor_queue_full", 0) >= 5 and s["/wip/imu.queue_full"] >= 5, s
    assert kinds.get("malformed") == 1 and s["sensor_messages_built_by_rclpy"] == 1, s
    received = fusion["/wip/imu.received"] + fusion["/wip/wheel/joint_states.received"]
    assert s["sensor_messages_read"] == received < 2 * sent + 2   # the queues dropped some
    # One estimate per control period (22.6 ms), each after a read at its instant.
    assert 50 <= s["updates"] <= 100 and len(estimates) >= s["updates"] - 5, s
    assert s["sensor_reads"] >= s["updates"]


def test_observer_read_per_period_is_in_the_graph_and_survives_reactivation(
        procs, probe):  # noqa: F811
    """The period read's subscriptions are the node's own (what `ros2 node info` lists); a
    deactivation drops them and an activation makes fresh ones that read again."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    obs, node, ex, imu, wheel = fed_observer(procs, probe)
    subs = dict(node.get_subscriber_names_and_types_by_node("wip_observer", "/"))
    assert subs.get("/wip/imu") == ["sensor_msgs/msg/Imu"], subs
    assert subs.get("/wip/wheel/joint_states") == ["sensor_msgs/msg/JointState"], subs
    cli = node.create_client(ChangeState, "/wip_observer/change_state")

    def change(label):
        assert cli.wait_for_service(timeout_sec=30)
        fut = cli.call_async(ChangeState.Request(transition=Transition(label=label)))
        end = time.monotonic() + 30
        while not fut.done():
            assert time.monotonic() < end, label
            ex.spin_once(timeout_sec=0.05)
        assert fut.result().success, label

    feed_upright(ex, imu, wheel, 1.0, pause=0.004)
    change("deactivate")
    feed_upright(ex, imu, wheel, 0.5, pause=0.004)        # not read: inactive
    change("activate")
    wait_matched(ex, [imu, wheel])
    feed_upright(ex, imu, wheel, 1.0, pause=0.004)
    s = stop_and_summary(obs)
    assert s["activations"] == 2 and s["sensor_read"] == "period", s
    assert s["rejected"] == 0, s["rejected_by_kind"]
    # The second activation's estimator (a fresh one) made about a period's worth per 22.6 ms.
    assert 25 <= s["fusion"]["estimates"] <= 50, s["fusion"]
    assert s["updates"] >= 60, s
