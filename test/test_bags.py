"""wip-record / wip-play / wip-bag-recover: exact bags, crash recovery, replay.

ROS tests start processes: they run only inside the private network namespace
(./run-tests.sh test/test_bags.py), each with its own ROS_DOMAIN_ID, a timeout, and
cleanup of every process they started.
"""
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from wip_tools import bagio, recover

HERE = Path(__file__).resolve().parent
PY = sys.executable
N = 300
SUITE = ["/wip/imu", "/wip/wheel/joint_states", "/clock"]
in_netns = pytest.mark.skipif(os.environ.get("WIP_IN_NETNS") != "1",
                              reason="starts ROS processes: run inside scripts/in-netns.sh "
                                     "(./run-tests.sh test/test_bags.py)")
_domain = itertools.count((os.getpid() % 50) * 4 + 20)


@pytest.fixture
def ros_env():
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(next(_domain) % 230)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    procs = []

    def start(*cmd):
        p = subprocess.Popen([PY, *cmd], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
        procs.append(p)
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)


def wait_line(p, text, timeout=30.0):
    """Read p's output until a line contains text; returns everything read."""
    seen = []
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        line = p.stdout.readline()
        if not line:
            if p.poll() is not None:
                break
            continue
        seen.append(line)
        if text in line:
            return "".join(seen)
    raise AssertionError(f"'{text}' not seen; output so far:\n{''.join(seen)}")


def finish(p, sig=signal.SIGINT, timeout=30.0):
    p.send_signal(sig)
    out, _ = p.communicate(timeout=timeout)
    return out


def expected_messages():
    """The messages the publisher sends, per topic, in order."""
    sys.path.insert(0, str(HERE))
    import bag_publisher
    return {"/wip/imu": [bag_publisher.imu(i) for i in range(N)],
            "/wip/wheel/joint_states": [bag_publisher.joints(i) for i in range(N)],
            "/clock": [bag_publisher.clock(i) for i in range(N)]}


def decoded(topic, raws):
    """rclpy messages from stored CDR (rclpy's own serializer leaves padding bytes undefined,
    so the values are compared, every field, not the bytes)."""
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    cls = {"/wip/imu": Imu, "/wip/wheel/joint_states": JointState, "/clock": Clock}[topic]
    return [deserialize_message(r, cls) for r in raws]


def read_bag(path):
    with Reader(path) as r:
        data = {c.topic: [] for c in r.connections}
        for c, _ts, raw in r.messages():
            data[c.topic].append(bytes(raw))
        return r, {c.topic: c for c in r.connections}, data


def record_suite(ros_env, bag, storage, extra=(), topics=SUITE):
    sel = ["--topics", *topics] if topics else []      # none: the default discovery
    rec = ros_env("-m", "wip_tools.record", "-o", str(bag), "--storage", storage,
                  "--lockstep", *sel, *extra)
    wait_line(rec, "recording to")
    pub = ros_env(str(HERE / "bag_publisher.py"), str(N))
    assert f"published {N}" in pub.communicate(timeout=60)[0]
    return rec


@in_netns
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_lockstep_recording_is_exact(ros_env, tmp_path, storage):
    bag = tmp_path / "bag"
    rec = record_suite(ros_env, bag, storage)
    time.sleep(0.3)
    out = finish(rec, signal.SIGINT if storage == "mcap" else signal.SIGTERM)
    assert rec.returncode == 0, out
    assert "metadata.yaml written" in out
    r, conns, data = read_bag(bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == storage and meta["message_count"] == 3 * N
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy"
    exp = expected_messages()
    ts = bagio.typestore()
    for topic in SUITE:
        assert len(data[topic]) == N, (topic, len(data[topic]))
        assert conns[topic].msgcount == N
        # Raw subscriptions: the publisher's CDR stored unchanged, every message, in order.
        assert decoded(topic, data[topic]) == exp[topic]
        c = conns[topic]
        assert c.digest == ts.hash_rihs01(c.msgtype)
        assert c.msgdef.data                       # the definition is in the bag
        # The one publisher's offer (bag_publisher: reliable, volatile), although the topics
        # were subscribed before it existed (test_bag_qos.py compares every field).
        qos = c.ext.offered_qos_profiles
        assert [(q.reliability.name, q.durability.name) for q in qos] == [("RELIABLE", "VOLATILE")]
    # The values, decoded by rosbags from the stored definition.
    imu = ts.deserialize_cdr(data["/wip/imu"][123], "sensor_msgs/msg/Imu")
    assert imu.header.stamp.sec == 123 and imu.angular_velocity.y == 0.123
    assert imu.linear_acceleration.x == -0.25 * 123 and imu.orientation_covariance[0] == -1.0
    js = ts.deserialize_cdr(data["/wip/wheel/joint_states"][299], "sensor_msgs/msg/JointState")
    assert list(js.name) == ["wheel"] and js.position[0] == 0.01 * 299


@in_netns
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_hard_kill_leaves_a_recoverable_bag(ros_env, tmp_path, storage):
    bag = tmp_path / "bag"
    # Default topic discovery (the suite's /wip/..., /clock, /diagnostics as they appear).
    rec = record_suite(ros_env, bag, storage, ["--flush-period", "0.1"], topics=None)
    time.sleep(1.0)          # several flush periods after the last message
    rec.kill()
    rec.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises((ReaderError, FileNotFoundError)):
        Reader(bag).open()
    out = subprocess.run([PY, "-m", "wip_tools.recover", str(bag)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    _r, conns, data = read_bag(tmp_path / "bag.recovered")
    exp = expected_messages()
    for topic in SUITE:
        assert decoded(topic, data[topic]) == exp[topic], topic
        qos = conns[topic].ext.offered_qos_profiles
        assert [(q.reliability.name, q.durability.name) for q in qos] == [("RELIABLE", "VOLATILE")]


@in_netns
def test_play_replays_selected_remapped_topics_unchanged(ros_env, tmp_path):
    src = tmp_path / "src"
    rec = record_suite(ros_env, src, "mcap")
    time.sleep(0.3)
    finish(rec)
    dst = tmp_path / "replayed"
    rec2 = ros_env("-m", "wip_tools.record", "-o", str(dst), "--lockstep", "--topics",
                   "/replay/imu", "/wip/wheel/joint_states", "/clock")
    wait_line(rec2, "recording to")
    play = ros_env("-m", "wip_tools.play", str(src), "--topics", "/wip/imu",
                   "/wip/wheel/joint_states", "--remap", "/wip/imu:=/replay/imu",
                   "--rate", "20", "--keep-all", "--wait-subscribers", "1")
    out = play.communicate(timeout=60)[0]
    assert play.returncode == 0, out
    assert f"/replay/imu: {N}" in out
    time.sleep(0.3)
    finish(rec2)
    _r, conns, data = read_bag(dst)
    _r0, _c0, orig = read_bag(src)
    assert data["/replay/imu"] == orig["/wip/imu"]
    assert data["/wip/wheel/joint_states"] == orig["/wip/wheel/joint_states"]
    assert "/clock" not in data                     # not selected, not replayed
    # Replayed with the recorded (reliable) QoS.
    assert conns["/replay/imu"].ext.offered_qos_profiles[0].reliability.name == "RELIABLE"


# --- no ROS processes below -------------------------------------------------------------

CRASH = r"""
import os, sys
from rclpy.serialization import serialize_message
sys.path.insert(0, sys.argv[3])
import bag_publisher
from wip_tools.bagwrite import CrashSafeWriter
w = CrashSafeWriter(sys.argv[1], sys.argv[2])
w.add_topic("/wip/imu", "sensor_msgs/msg/Imu")
w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
for i in range(250):
    w.write("/wip/imu", 1000 + i, serialize_message(bag_publisher.imu(i)))
    w.write("/clock", 1000 + i, serialize_message(bag_publisher.clock(i)))
    if i == 199:
        w.flush()
os._exit(9)
"""


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_writer_death_loses_only_what_came_after_the_last_flush(tmp_path, storage):
    bag = tmp_path / "b"
    subprocess.run([PY, "-c", CRASH, str(bag), storage, str(HERE)], timeout=60)
    assert not (bag / "metadata.yaml").exists()
    if storage == "mcap":
        # Tear the last record too, as a kill in the middle of a write would.
        f = next(bag.glob("*.mcap"))
        f.write_bytes(f.read_bytes() + b"\x06\xff\xff\x00\x00\x00\x00\x00\x00garbage")
    sal, counts = recover.recover(bag, tmp_path / "out")
    assert counts == {"/wip/imu": 200, "/clock": 200}
    if storage == "mcap":
        assert any("torn record" in n for n in sal.notes)
    _r, conns, data = read_bag(tmp_path / "out")
    exp = expected_messages()
    assert decoded("/wip/imu", data["/wip/imu"]) == exp["/wip/imu"][:200]
    assert decoded("/clock", data["/clock"]) == exp["/clock"][:200]
    with Reader(tmp_path / "out") as r:
        assert [t for _c, t, _d in r.messages()][:3] == [1000, 1000, 1001]


def test_recover_cli_refuses_what_it_cannot_use(tmp_path, capsys):
    assert recover.main([str(tmp_path / "nope")]) == 2
    (tmp_path / "empty").mkdir()
    assert recover.main([str(tmp_path / "empty")]) == 2
    assert "expected .mcap or .db3 files" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(b"not an mcap")
    assert recover.main([str(bad)]) == 2
    assert "bad magic" in capsys.readouterr().err


def test_qos_round_trip_between_rclpy_and_rosbags():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    q = QoSProfile(depth=7, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
    back = bagio.qos_from_rosbags([bagio.qos_to_rosbags(q)])
    assert (back.reliability, back.durability, back.depth) == (q.reliability, q.durability, 7)
    # One best-effort publisher among reliable ones: replay best effort (REP 2003 sensors).
    mixed = bagio.qos_from_rosbags([bagio.qos_to_rosbags(q),
                                    bagio.qos_to_rosbags(qos_profile_sensor_data)])
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT
    assert mixed.durability == DurabilityPolicy.VOLATILE
    # rmw: 0 = the default (unspecified); RMW_DURATION_INFINITE as rosbag2 writes it.
    assert bagio.qos_to_rosbags(q).deadline == (0, 0)
    from rclpy.duration import Duration, Infinite
    q.deadline = Infinite
    q.lifespan = Duration(seconds=2, nanoseconds=5)
    rb = bagio.qos_to_rosbags(q)
    assert rb.deadline == bagio.INFINITE_TIME and rb.lifespan == (2, 5)
    back = bagio.qos_from_rosbags([rb])
    assert back.deadline == Infinite and back.lifespan == Duration(seconds=2, nanoseconds=5)


LIVE_TOPICS = ["/wip/imu:sensor_msgs/msg/Imu",
               "/wip/wheel/joint_states:sensor_msgs/msg/JointState",
               "/wip/paper_accel:geometry_msgs/msg/AccelWithCovarianceStamped",
               "/wip/estimate:sensor_msgs/msg/JointState",
               "/wip/effort_controller/commands:std_msgs/msg/Float64MultiArray",
               "/clock:rosgraph_msgs/msg/Clock", "/wip/true_state:sensor_msgs/msg/JointState"]


def estimates(bag):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    with Reader(bag) as r:
        return [deserialize_message(bytes(d), JointState) for c, _t, d in r.messages()
                if c.topic == "/wip/estimate"]


@in_netns
def test_recorded_sensors_replayed_into_the_observer_give_the_live_estimates(ros_env, tmp_path):
    """The node suite in lockstep (plant, inversion observer, PID), recorded; then only the
    recorded sensor topics replayed into a fresh observer node: every estimate equal."""
    live, again = tmp_path / "live", tmp_path / "again"
    config = str(HERE.parent / "config" / "wip.yaml")
    rec = ros_env("-m", "wip_tools.record", "-o", str(live), "--lockstep", "--topics",
                  *LIVE_TOPICS)
    wait_line(rec, "recording to")
    # ros.recorders=1: every node waits until the recorder's readers are matched too.
    run = ros_env("-m", "wip_bringup.bringup", "--config", config, "--mode", "lockstep",
                  "--duration", "8", "--set", "observer.method=inversion",
                  "--set", "ros.recorders=1", "--quiet")
    run_out = run.communicate(timeout=90)[0]
    assert run.returncode == 0, run_out
    assert "command timeouts=0" in run_out, run_out     # a clean lockstep run
    time.sleep(0.3)
    out = finish(rec)
    for t in LIVE_TOPICS:
        assert f"  {t.split(':')[0]}: 81" in out, out + run_out   # 80 periods: 81 samples
    live_est = estimates(live)
    assert len(live_est) == 81

    rec2 = ros_env("-m", "wip_tools.record", "-o", str(again), "--lockstep", "--topics",
                   "/wip/estimate:sensor_msgs/msg/JointState")
    wait_line(rec2, "recording to")
    obs = ros_env("-m", "wip_observer_node.observer_node", "--ros-args", "--params-file", config,
                  "-p", "ros.mode:=lockstep", "-p", "observer.method:=inversion",
                  # two estimate readers: this recorder and the player's step reply
                  "-p", "ros.recorders:=1")
    play = ros_env("-m", "wip_tools.play", str(live), "--topics", "/wip/imu",
                   "/wip/wheel/joint_states", "/wip/paper_accel", "--keep-all",
                   "--wait-subscribers", "1", "--delay", "0.5", "--step-reply", "/wip/estimate",
                   "--step-topics", "/wip/imu", "/wip/wheel/joint_states", "/wip/paper_accel")
    out = play.communicate(timeout=90)[0]
    assert play.returncode == 0, out
    assert "answered 81, unanswered 0" in out, out
    time.sleep(0.3)
    finish(obs)
    finish(rec2)
    assert estimates(again) == live_est


@in_netns
def test_recorded_imu_is_the_specific_force_of_the_recorded_true_state(ros_env, tmp_path):
    """Default parameter file (the paper's accelerometer definition): wip/imu still carries
    what an IMU reads, the body-frame specific force at the mount point, equal to the one
    computed from the recorded true state within the sensors' relative error; the paper's
    channels travel on wip/paper_accel."""
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import AccelWithCovarianceStamped
    from sensor_msgs.msg import Imu, JointState
    from wip_core import params
    from wip_core.sensing.sensors import accel_reading
    config = str(HERE.parent / "config" / "wip.yaml")
    p = params.load(config)
    assert p["sensors.accel_definition"] == "paper"
    bag = tmp_path / "bag"
    run = ros_env("-m", "wip_bringup.bringup", "--config", config, "--mode", "lockstep",
                  "--duration", "20", "--set", "observer.method=inversion", "--record",
                  str(bag), "--quiet")
    out = run.communicate(timeout=120)[0]
    assert run.returncode == 0, out
    msgs = {"/wip/imu": {}, "/wip/true_state": {}, "/wip/paper_accel": {}}
    cls = {"/wip/imu": Imu, "/wip/true_state": JointState,
           "/wip/paper_accel": AccelWithCovarianceStamped}
    with Reader(bag) as r:
        for c, _t, raw in r.messages():
            if c.topic in msgs:
                m = deserialize_message(bytes(raw), cls[c.topic])
                msgs[c.topic][(m.header.stamp.sec, m.header.stamp.nanosec)] = m
    assert (len(msgs["/wip/imu"]) == 201
            and msgs["/wip/imu"].keys() == msgs["/wip/true_state"].keys())
    assert len(msgs["/wip/paper_accel"]) == 201
    g, b = p["g"], p["sensors.error_bound"]
    for key, imu in msgs["/wip/imu"].items():
        s = dict(zip(msgs["/wip/true_state"][key].name, msgs["/wip/true_state"][key].position))
        f0, f1 = accel_reading(1, s["alpha"], s["alpha_dot"], s["beta_dot"], s["alpha_ddot"],
                               s["beta_ddot"], s["z"], 0.0, p["rho"], p["gamma"],
                               p["sensors.mount_distance"])
        for got, want in ((imu.linear_acceleration.z, f0 * g),
                          (imu.linear_acceleration.x, f1 * g)):
            assert abs(got - want) <= b * abs(want) * (1 + 1e-9) + 1e-12, (key, got, want)
        assert imu.linear_acceleration_covariance[0] >= 0.0 and imu.orientation_covariance[0] == -1
