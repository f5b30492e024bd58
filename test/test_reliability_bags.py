"""Issue 6, item 5: wip-record interrupted (Ctrl-C) or killed (SIGKILL) *while* messages are
still arriving, MCAP and sqlite3; the bag read back (after wip-bag-recover for the kill) holds
every message the recorder had written before the fault: an unbroken, unaltered prefix of what
was published, reaching at least to what was published well before the fault.

Runs only in a private network namespace (scripts/in-netns.sh); own ROS_DOMAIN_ID per test,
every process bounded and killed at teardown.
"""
import signal
import subprocess
import sys
import time

import pytest
from rosbags.rosbag2 import Reader

from ros_util import needs_netns, procs, ros_env  # noqa: F401 (procs: fixture)
from ros_util import probe  # noqa: F401  (fixture)

PY = sys.executable
FLUSH = 0.2          # --flush-period of the recorder [s]
RATE = 200.0         # messages per second per topic
pytestmark = needs_netns


def read_indices(bag):
    """topic -> the index each stored message encodes (header.stamp.sec), in bag order."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, JointState
    cls = {"/wip/imu": Imu, "/wip/wheel/joint_states": JointState}
    out = {t: [] for t in cls}
    with Reader(bag) as r:
        for c, _t, raw in r.messages():
            m = deserialize_message(bytes(raw), cls[c.topic])
            out[c.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, list(
                m.position) if c.topic != "/wip/imu" else m.angular_velocity.y))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("fault", ["ctrl-c", "sigkill"])
def test_recording_survives_a_fault_while_messages_arrive(
        procs, probe, tmp_path, storage, fault):  # noqa: F811
    from sensor_msgs.msg import Imu, JointState
    from wip_ros.contract import RELIABLE
    env = ros_env()
    node, ex = probe(env)
    bag = tmp_path / "bag"
    rec = procs.start([PY, "-m", "wip_tools.record", "-o", str(bag), "--storage", storage,
                       "--lockstep", "--flush-period", str(FLUSH), "--topics",
                       "/wip/imu:sensor_msgs/msg/Imu",
                       "/wip/wheel/joint_states:sensor_msgs/msg/JointState"],
                      env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    imu = node.create_publisher(Imu, "/wip/imu", RELIABLE)
    wheel = node.create_publisher(JointState, "/wip/wheel/joint_states", RELIABLE)
    end = time.monotonic() + 60
    while imu.get_subscription_count() < 1 or wheel.get_subscription_count() < 1:
        assert time.monotonic() < end and rec.poll() is None, "recorder did not subscribe"
        ex.spin_once(timeout_sec=0.05)
    time.sleep(0.5)

    sent = []                  # (monotonic time, index)
    t_fault = None
    i = 0
    t0 = time.monotonic()
    while True:
        now = time.monotonic()
        if t_fault is None and now - t0 > 2.0:
            if fault == "ctrl-c":
                rec.send_signal(signal.SIGINT)
            else:
                rec.send_signal(signal.SIGKILL)
            t_fault = now
        if t_fault is not None and now - t_fault > 0.5:
            break              # kept publishing after the fault: the fault hit mid-stream
        m = Imu()
        m.header.stamp.sec, m.header.stamp.nanosec = i, 7
        m.angular_velocity.y = 0.001 * i
        imu.publish(m)
        wheel.publish(JointState(header=m.header, name=["wheel_joint"], position=[0.01 * i]))
        sent.append((now, i))
        i += 1
        time.sleep(1.0 / RATE)
    out = rec.communicate(timeout=30)[0]
    n_before = sum(1 for t, _ in sent if t < t_fault)

    if fault == "ctrl-c":
        assert rec.returncode == 0, out
        assert "metadata.yaml written" in out
        path = bag
    else:
        assert rec.returncode == -signal.SIGKILL
        assert not (bag / "metadata.yaml").exists()
        r = subprocess.run([PY, "-m", "wip_tools.recover", str(bag)], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        path = tmp_path / "bag.recovered"
    got = read_indices(path)
    for topic, items in got.items():
        idx = [s for s, _ns, _v in items]
        # An unbroken prefix, in order, values intact.
        assert idx == list(range(len(idx))), (topic, idx[:5], len(idx))
        for s, ns, v in items:
            assert ns == 7 and (v == 0.001 * s if topic == "/wip/imu" else v == [0.01 * s])
        if fault == "ctrl-c":
            # Ctrl-C drains and closes: what was sent until shortly before it is all there,
            # and the recorder's own count is what the bag holds.
            assert f"  {topic}: {len(idx)}" in out, out
            slack = 0.5
        else:
            # SIGKILL: what was made durable at the last flush (every FLUSH s) survives.
            slack = FLUSH + 0.5
        must = sum(1 for t, _ in sent if t < t_fault - slack)
        assert must > 100 and len(idx) >= must, (topic, len(idx), must, n_before)
        assert len(idx) <= len(sent)
