"""Issue 13, item 3: bags keep what ROS tools need.

Every recorded topic carries the QoS profiles its publishers offered, in rosbag2 Jazzy's
format (metadata version 9), in metadata.yaml and in the storage (MCAP channel metadata,
read here with Foxglove's own `mcap` reader; sqlite3 topics table); the bag says
`ros_distro: jazzy`; wip-play offers the recorded profiles again. "What the publishers
offered" is what a ROS node sees of them over DDS (get_publishers_info_by_topic): a probe
node in the test watches the graph while the run goes on, as the recorder does.

The DDS tests run only in a private network namespace (./run-tests.sh test/test_bag_qos.py);
each has its own ROS_DOMAIN_ID, bounded processes, all killed at teardown.
"""
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader

from ros_util import CONFIG, needs_netns, probe, procs, ros_env  # noqa: F401 (fixtures)

HERE = Path(__file__).resolve().parent
PY = sys.executable
N = 200
# rosbag2_storage's Rosbag2QoS YAML (version 9): these keys, in this order.
QOS_KEYS = ["history", "depth", "reliability", "durability", "deadline", "lifespan",
            "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
INF = (9223372036, 854775807)       # RMW_DURATION_INFINITE as rosbag2 writes it


# --- comparable offers ------------------------------------------------------------------

def _t(d):
    ns = d.nanoseconds
    return (ns // 10**9, ns % 10**9)


def offer_of(q):
    """An rclpy QoSProfile, as the tuple of the nine fields rosbag2 stores (its spelling)."""
    return (q.history.name.lower(), int(q.depth), q.reliability.name.lower(),
            q.durability.name.lower(), _t(q.deadline), _t(q.lifespan), q.liveliness.name.lower(),
            _t(q.liveliness_lease_duration), bool(q.avoid_ros_namespace_conventions))


def offer_from_yaml(d):
    """One profile as rosbag2 v9 YAML holds it -> the same tuple (checks the format, too)."""
    assert sorted(d) == sorted(QOS_KEYS), d
    for key in ("history", "reliability", "durability", "liveliness"):
        assert isinstance(d[key], str), (key, d)           # v9: policy names, not numbers
    return (d["history"], d["depth"], d["reliability"], d["durability"],
            (d["deadline"]["sec"], d["deadline"]["nsec"]),
            (d["lifespan"]["sec"], d["lifespan"]["nsec"]), d["liveliness"],
            (d["liveliness_lease_duration"]["sec"], d["liveliness_lease_duration"]["nsec"]),
            d["avoid_ros_namespace_conventions"])


def storage_offers(text):
    """A storage's offered_qos_profiles string (MCAP channel, sqlite3 column) -> tuples."""
    items = yaml.safe_load(text)
    assert isinstance(items, list), text
    for d in items:
        assert list(d) == QOS_KEYS, list(d)                   # rosbag2's own key order
    return [offer_from_yaml(d) for d in items]


def metadata_yaml(bag):
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy", meta
    return meta, {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}


def mcap_contents(bag):
    """Foxglove's reader on the bag's MCAP file: header, channels' offers and hashes, the
    rosbag2 metadata record, and the decoded messages per topic."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = next(Path(bag).glob("*.mcap"))
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        header = r.get_header()
        summary = r.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        records = [m for m in r.iter_metadata() if m.name == "rosbag2"]
        decoded = {}
        for _schema, channel, _msg, ros in r.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append(ros)
    assert header.profile == "ros2"
    assert summary.statistics.metadata_count == 1 and len(records) == 1
    rec = records[0].metadata
    assert rec["ROS_DISTRO"] == "jazzy"
    assert yaml.safe_load(rec["serialized_metadata"])["ros_distro"] == "jazzy"
    return channels, decoded


def check_storage_matches_metadata(bag, storage, topics):
    """The storage holds the same offers and hashes as metadata.yaml, and says jazzy."""
    meta, by_topic = metadata_yaml(bag)
    if storage == "mcap":
        channels, _ = mcap_contents(bag)
        for t in topics:
            ch = channels[t]
            assert storage_offers(ch.metadata["offered_qos_profiles"]) == [
                offer_from_yaml(d)
                for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
            assert (ch.metadata["topic_type_hash"]
                    == by_topic[t]["topic_metadata"]["type_description_hash"])
    else:
        con = sqlite3.connect(next(Path(bag).glob("*.db3")))
        try:
            assert con.execute("SELECT ros_distro FROM schema").fetchall() == [("jazzy",)]
            (stored,), = con.execute("SELECT metadata FROM metadata").fetchall()
            assert yaml.safe_load(stored)["ros_distro"] == "jazzy"
            rows = dict(con.execute("SELECT name, offered_qos_profiles FROM topics").fetchall())
        finally:
            con.close()
        for t in topics:
            assert storage_offers(rows[t]) == [
                offer_from_yaml(d) for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
    with Reader(bag) as r:
        assert r.ros_distro == "jazzy"
    return by_topic


# --- no ROS processes: the writer's format ------------------------------------------------

def _rb_profiles():
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from wip_tools import bagio
    latched = QoSProfile(depth=3, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    latched.deadline = Duration(seconds=1, nanoseconds=25)
    return [bagio.qos_to_rosbags(latched), bagio.qos_to_rosbags(qos_profile_sensor_data)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_writer_stores_rosbag2_jazzy_metadata_and_recovery_keeps_it(tmp_path, storage):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu

    from wip_tools import bagwrite, recover
    profiles = _rb_profiles()
    want = [("keep_last", 3, "reliable", "transient_local", (1, 25), (0, 0), "system_default",
             (0, 0), False),
            ("keep_last", 5, "best_effort", "volatile", (0, 0), (0, 0), "system_default",
             (0, 0), False)]
    for bag, close in ((tmp_path / "closed", True), (tmp_path / "killed", False)):
        w = bagwrite.CrashSafeWriter(bag, storage)
        w.add_topic("/wip/imu", "sensor_msgs/msg/Imu", profiles)
        for i in range(5):
            m = Imu()
            m.header.stamp.sec = i
            w.write("/wip/imu", 1000 + i, serialize_message(m))
        w.flush()
        if close:
            w.close()
        else:
            # As after SIGKILL: storage durable up to the flush, no metadata.yaml; recover.
            recover.recover(bag, tmp_path / "recovered")
            w.writer.abort()
            bag = tmp_path / "recovered"
        _meta, by_topic = metadata_yaml(bag)
        got = [offer_from_yaml(d)
               for d in by_topic["/wip/imu"]["topic_metadata"]["offered_qos_profiles"]]
        assert got == want, (bag, got)
        check_storage_matches_metadata(bag, storage, ["/wip/imu"])
        with Reader(bag) as r:
            (conn,) = r.connections
            assert list(conn.ext.offered_qos_profiles) == profiles
            assert conn.msgcount == 5
        if storage == "mcap":
            _, decoded = mcap_contents(bag)
            assert [m.header.stamp.sec for m in decoded["/wip/imu"]] == list(range(5))


def test_player_profile_from_recorded_offers():
    """What wip-play offers for recorded profiles: history/depth are not visible over DDS
    (recorded "unknown", 0), so the player keeps its own depth; the rest as recorded."""
    from rclpy.duration import Infinite
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    from wip_tools import bagio
    seen = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
               bagio.INFINITE_TIME, bagio.QosTime(30, 0), QosLiveliness.AUTOMATIC,
               bagio.INFINITE_TIME, False)
    q = bagio.qos_from_rosbags([seen])
    assert q.history == HistoryPolicy.KEEP_LAST and q.depth == bagio.DEFAULT_DEPTH
    assert q.reliability == ReliabilityPolicy.RELIABLE
    assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert q.deadline == Infinite and q.lifespan.nanoseconds == 30 * 10**9


# --- over DDS -----------------------------------------------------------------------------

def watch(node, topics, proc, timeout, exclude=()):
    """Until proc exits: topic -> {publisher endpoint: offer} as the graph shows them.

    Endpoints in exclude (an earlier process's, which a loaded machine's graph can still show
    after it exited) are left out. By endpoint, not by node name: the graph learns a node's
    name from another discovery message than its endpoints, and until then shows it unknown.
    """
    seen = {t: {} for t in topics}
    t_end = time.monotonic() + timeout
    while proc.poll() is None:
        assert time.monotonic() < t_end, "process did not finish in time"
        for t in topics:
            for i in node.get_publishers_info_by_topic(t):
                if bytes(i.endpoint_gid) not in exclude:
                    seen[t][bytes(i.endpoint_gid)] = offer_of(i.qos_profile)
        time.sleep(0.05)
    return seen


def start(procs, env, argv, log):  # noqa: F811
    return procs.start([PY, *argv], env, stdout=open(log, "w"), stderr=subprocess.STDOUT)


def wait_for(log, text, proc, timeout=30.0):
    t_end = time.monotonic() + timeout
    while text not in Path(log).read_text():
        assert proc.poll() is None and time.monotonic() < t_end, Path(log).read_text()
        time.sleep(0.05)


def stop(proc, log, timeout=30.0):
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=timeout)
    out = Path(log).read_text()
    assert proc.returncode == 0, out
    return out


def replayed_offers(procs, env, node, bag, topics, tmp_path, earlier):  # noqa: F811
    """wip-play the bag (its recorded QoS, nothing forced); the player's offers as seen.

    earlier: what watch() saw of the recording run (its endpoints are not the player's).
    """
    from rclpy.qos import qos_profile_sensor_data
    from wip_tools.bagio import import_msg_class
    with Reader(bag) as r:
        types = {c.topic: c.msgtype for c in r.connections}
    # Best-effort, volatile readers match any offer; the player waits for them.
    subs = [node.create_subscription(import_msg_class(types[t]), t, lambda _m: None,
                                     qos_profile_sensor_data) for t in topics]
    log = tmp_path / "play.log"
    play = start(procs, env, ["-m", "wip_tools.play", str(bag), "--topics", *topics, "--rate", "0",
                              "--wait-subscribers", "1", "--linger", "1.5"], log)
    gone = {gid for offers in earlier.values() for gid in offers}
    seen = watch(node, topics, play, 90, exclude=gone)
    assert play.returncode == 0, log.read_text()
    for s in subs:
        node.destroy_subscription(s)
    return seen


@needs_netns
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_declared_topics_keep_their_publishers_qos_and_replay_offers_it(
        procs, probe, tmp_path, storage):  # noqa: F811
    """wip-record --topics TOPIC:TYPE (subscribed before any publisher exists, as wip-bringup
    does): three publishers with three different profiles (sensor data; reliable with a
    deadline and a lifespan; transient-local). Each topic's recorded offer is its
    publisher's, in metadata.yaml and in the storage; wip-play offers it again."""
    sys.path.insert(0, str(HERE))
    import qos_publisher
    env = ros_env()
    node, _ex = probe(env, "qos_probe")
    topics = list(qos_publisher.profiles())
    bag, rlog = tmp_path / "bag", tmp_path / "rec.log"
    rec = start(procs, env, ["-m", "wip_tools.record", "-o", str(bag), "-s", storage, "--topics",
                             "/wip/imu:sensor_msgs/msg/Imu",
                             "/wip/wheel/joint_states:sensor_msgs/msg/JointState",
                             "/clock:rosgraph_msgs/msg/Clock"], rlog)
    wait_for(rlog, "recording to", rec)
    # The probe subscribes too and the publisher waits for both readers: then the probe has
    # discovered it before the first message (discovery can take a few seconds here).
    from rclpy.qos import qos_profile_sensor_data
    subs = [node.create_subscription(cls, t, lambda _m: None, qos_profile_sensor_data)
            for t, (cls, _q) in qos_publisher.profiles().items()]
    plog = tmp_path / "pub.log"
    pub = start(procs, env, [str(HERE / "qos_publisher.py"), str(N), "2"], plog)
    seen = watch(node, topics, pub, 60)
    for s in subs:
        node.destroy_subscription(s)
    assert f"published {N}" in plog.read_text(), plog.read_text()
    time.sleep(0.3)
    out = stop(rec, rlog)

    by_topic = check_storage_matches_metadata(bag, storage, topics)
    for t in topics:
        assert len(seen[t]) == 1, (t, seen[t])                 # one publisher per topic
        (pub_offer,) = seen[t].values()
        recorded = [offer_from_yaml(d)
                    for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
        assert recorded == [pub_offer], (t, recorded, pub_offer)
        # ... and that is what the publisher set (history and depth are not visible over
        # DDS: every ROS graph reports them "unknown", 0, and so does ros2 bag record).
        _cls, q = qos_publisher.profiles()[t]
        assert pub_offer[2:4] == (q.reliability.name.lower(), q.durability.name.lower())
        assert pub_offer[:2] == ("unknown", 0)
        assert by_topic[t]["message_count"] > 0, out
    timed = by_topic["/wip/wheel/joint_states"]["topic_metadata"]["offered_qos_profiles"][0]
    assert (timed["deadline"], timed["lifespan"]) == ({"sec": 2, "nsec": 500},
                                                      {"sec": 30, "nsec": 0})
    imu = by_topic["/wip/imu"]["topic_metadata"]["offered_qos_profiles"][0]
    assert (imu["deadline"]["sec"], imu["deadline"]["nsec"]) == INF

    # Replayed: the player's publishers offer the recorded profiles, every field.
    played = replayed_offers(procs, env, node, bag, topics, tmp_path, seen)
    for t in topics:
        recorded = [offer_from_yaml(d)
                    for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
        assert list(played[t].values()) == recorded, (t, played[t], recorded)


@needs_netns
def test_lockstep_bringup_record_keeps_every_nodes_qos_and_replay_offers_it(
        procs, probe, tmp_path):  # noqa: F811
    """The README's path: wip-bringup --mode lockstep --record (plant, observer, PID; the
    recorder on every suite topic declared TOPIC:TYPE). Every recorded topic holds the
    offers of all its publishers (three on /diagnostics), every message from the first, and
    wip-play offers the recorded profiles."""
    env = ros_env()
    node, _ex = probe(env, "qos_probe")
    bag, log = tmp_path / "bag", tmp_path / "bringup.log"
    from wip_bringup.bringup import SUITE_TOPICS
    topics = [t for t, _ty in SUITE_TOPICS]
    run = start(procs, env, ["-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet",
                             "--mode", "lockstep", "--duration", "10", "--record", str(bag),
                             "--set", "ros.command_timeout=10.0"], log)
    seen = watch(node, topics, run, 120)
    assert run.returncode == 0, log.read_text()

    meta, by_topic = metadata_yaml(bag)
    published = {t for t in topics if seen[t]}
    assert set(by_topic) == published, (sorted(by_topic), sorted(published))
    assert len(seen["/diagnostics"]) == 3                   # one per node
    for t in published:
        recorded = [offer_from_yaml(d)
                    for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
        if t == "/diagnostics":
            # Every node publishes it from its start: the connection, written at the first
            # message, lists the publishers known then (at least that message's).
            assert recorded and set(recorded) <= set(seen[t].values()), (t, recorded, seen[t])
        else:
            assert recorded == list(seen[t].values()), (t, recorded, seen[t])
        assert all(o[2] == "reliable" for o in recorded), (t, recorded)   # lockstep contract
    for t in ("/clock", "/wip/imu", "/wip/wheel/joint_states", "/wip/true_state",
              "/wip/estimate", "/wip/effort_controller/commands"):
        assert by_topic[t]["message_count"] == 101, (t, by_topic[t]["message_count"])
    check_storage_matches_metadata(bag, "mcap", sorted(published))
    _, decoded = mcap_contents(bag)
    # Foxglove's decoder reads every message from the stored definitions.
    assert len(decoded["/wip/true_state"]) == 101 and "alpha" in decoded["/wip/true_state"][0].name

    replay = ["/clock", "/wip/imu", "/wip/effort_controller/commands", "/diagnostics"]
    played = replayed_offers(procs, env, node, bag, replay, tmp_path, seen)
    for t in replay:
        recorded = [offer_from_yaml(d)
                    for d in by_topic[t]["topic_metadata"]["offered_qos_profiles"]]
        assert len(set(recorded)) == 1, (t, recorded)     # the suite's publishers agree
        assert list(played[t].values()) == recorded[:1], (t, played[t], recorded)
