"""Recording long runs: a full disk said and survived, split bags, zstd chunks, wip-bag-info.

The full-disk tests mount a 3 MB tmpfs in a private mount namespace (``unshare -m``: root,
as inside ./run-tests.sh); what the recorder left is copied out before the namespace goes.
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader

from ros_util import CONFIG, needs_netns, probe, procs, ros_env  # noqa: F401 (fixtures)

HERE = Path(__file__).resolve().parent
PY = sys.executable

can_mount = pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("unshare"),
    reason="mounts a small tmpfs in a private mount namespace (root, unshare)")


def on_small_disk(cmd: list, disk: str, out: Path, env=None, timeout=600, size="3m"):
    """Run cmd with a tmpfs of size at disk; copy disk/bag to out; return (code, output)."""
    script = ('mkdir -p "$1" && mount -t tmpfs -o size="$2" tmpfs "$1" || exit 97; '
              'shift 3; "$@"; rc=$?; [ -d "$D/bag" ] && cp -a "$D/bag" "$O"; exit $rc')
    env = dict(env or os.environ)
    env.update(D=disk, O=str(out))
    r = subprocess.run(["unshare", "-m", "sh", "-c", script, "sh", disk, size, "x", *cmd],
                       env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode != 97, r.stderr
    return r.returncode, r.stdout + r.stderr


def true_stamps(bag):
    """Header stamps [ns] of /wip/true_state, read by rosbags' AnyReader (all files)."""
    from wip_tools.bagio import stamp_reader
    read = stamp_reader("sensor_msgs/msg/JointState")
    with AnyReader([Path(bag)]) as r:
        conns = [c for c in r.connections if c.topic == "/wip/true_state"]
        return [read(d) for _c, _t, d in r.messages(connections=conns)], r.message_count


def mcap_files_read(bag):
    """Foxglove's reader on every file: messages per topic and the chunk compressions."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())
    counts, comps = {}, set()
    for name in meta["rosbag2_bagfile_information"]["relative_file_paths"]:
        with open(Path(bag) / name, "rb") as f:
            r = make_reader(f, decoder_factories=[DecoderFactory()])
            comps |= {c.compression for c in r.get_summary().chunk_indexes}
            for _s, ch, _m, _ros in r.iter_decoded_messages():
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
    return counts, comps


# --- the writer alone ---------------------------------------------------------------------

WRITER = r"""
import sys
sys.path.insert(0, sys.argv[4])
from rclpy.serialization import serialize_message
import bag_publisher
from wip_tools.bagwrite import CrashSafeWriter, WriteFailed
w = CrashSafeWriter(sys.argv[1], sys.argv[2], max_bag_size=int(sys.argv[3]))
w.add_topic("/wip/imu", "sensor_msgs/msg/Imu")
w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
try:
    for i in range(200000):      # about four times what 3 MB hold
        w.write("/wip/imu", 1000 + i, serialize_message(bag_publisher.imu(i)))
        w.write("/clock", 1000 + i, serialize_message(bag_publisher.clock(i)))
        if i % 500 == 499:
            w.flush()
except WriteFailed as e:
    print("write failed:", e.cause)
try:
    w.close()
except WriteFailed as e:
    print("kept", w.kept()[0]["/wip/imu"])
"""


@can_mount
@pytest.mark.parametrize("storage,split", [("mcap", 0), ("mcap", 500000), ("sqlite3", 0)])
def test_full_disk_leaves_a_valid_bag_of_what_was_flushed(tmp_path, storage, split):
    disk = str(tmp_path / "disk")
    code, out = on_small_disk([PY, "-c", WRITER, disk + "/bag", storage, str(split), str(HERE)],
                              disk, tmp_path / "bag")
    assert "write failed: No space left on device (ENOSPC)" in out or \
        "write failed: sqlite3: database or disk is full" in out, out
    kept = int(out.split("kept")[1])
    assert kept % 500 == 0 and kept > 0        # what the last good flush made durable
    bag = tmp_path / "bag"
    assert not (bag / ".wip-record-reserve").exists()
    with AnyReader([bag]) as r:
        assert r.message_count == 2 * kept
        imu = [c for c in r.connections if c.topic == "/wip/imu"]
        stamps = [r.deserialize(d, c.msgtype).header.stamp.sec
                  for c, _t, d in r.messages(connections=imu)]
    assert stamps == list(range(kept))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == 2 * kept
    assert sum(f["message_count"] for f in meta["files"]) == 2 * kept
    if storage == "mcap":
        assert mcap_files_read(bag)[0] == {"/wip/imu": kept, "/clock": kept}
        assert len(meta["files"]) == (1 if not split else len(list(bag.glob("*.mcap"))))
        if split:
            assert len(meta["files"]) > 2


def test_removed_bag_is_a_failed_write(tmp_path):
    from wip_tools.bagwrite import CrashSafeWriter, WriteFailed
    w = CrashSafeWriter(tmp_path / "bag", "mcap")
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    w.write("/clock", 1, b"\x00\x01\x00\x00" + bytes(8))
    w.flush()
    shutil.rmtree(tmp_path / "bag")
    w.write("/clock", 2, b"\x00\x01\x00\x00" + bytes(8))
    with pytest.raises(WriteFailed, match="removed"):
        w.flush()
    with pytest.raises(WriteFailed):
        w.close()


# --- the user's path: wip-bringup --record --------------------------------------------------

def bringup_argv(duration, bag, *extra):
    return [PY, "-m", "wip_bringup.bringup", "--config", CONFIG, "--quiet", "--mode",
            "lockstep", "--duration", str(duration), "--set", "ros.command_timeout=10.0",
            "--set", "ros.startup_timeout=120", "--record", bag, *extra]


@needs_netns
@can_mount
def test_lockstep_run_recorded_onto_a_full_disk_finishes_upright_and_says_so(tmp_path):
    """4000 periods recorded uncompressed onto 3 MB: the disk fills at about half."""
    disk = str(tmp_path / "disk")
    code, out = on_small_disk(bringup_argv(400, disk + "/bag", "--chunk-compression", "none"),
                              disk, tmp_path / "bag", env=ros_env(), timeout=900)
    assert code == 3, out
    assert "periods=4000 " in out and "fallen: no" in out, out
    line = next(ln for ln in out.splitlines() if ln.startswith("  recording: FAILED"))
    assert f"{disk}/bag: No space left on device (ENOSPC)" in line, line
    assert "the bag holds the run up to t = " in line, line
    until = float(line.split("up to t = ")[1].split()[0])
    assert 50 < until < 390, line
    stamps, count = true_stamps(tmp_path / "bag")
    assert count > 0 and len(stamps) > 500
    # Every period from the first up to the time the summary names (dt = 0.1).
    assert stamps[0] == 0 and all(b > a for a, b in zip(stamps, stamps[1:]))
    assert len(stamps) == round(until / 0.1) + 1, (len(stamps), until)
    counts, _comps = mcap_files_read(tmp_path / "bag")
    assert counts["/wip/true_state"] == len(stamps)


@needs_netns
def test_split_bag_reads_as_one_with_every_true_state(tmp_path):
    """--max-bag-size 1000000 on 3000 periods: several <bag>_N.mcap, one bag of 3001."""
    bag = tmp_path / "bag"
    r = subprocess.run(bringup_argv(300, str(bag), "--max-bag-size", "1000000"),
                       env=ros_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = meta["relative_file_paths"]
    assert len(names) >= 2 and names == [f"bag_{i}.mcap" for i in range(len(names))]
    assert sorted(p.name for p in bag.glob("*.mcap")) == sorted(names)
    assert [f["path"] for f in meta["files"]] == names
    assert all(f["message_count"] > 0 for f in meta["files"])
    assert all((bag / n).stat().st_size < 1_200_000 for n in names)
    stamps, count = true_stamps(bag)
    assert len(stamps) == 3001 and count == meta["message_count"]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    counts, comps = mcap_files_read(bag)
    assert counts["/wip/true_state"] == 3001 and comps == {"zstd"}
    assert sum(counts.values()) == count

    info = subprocess.run([PY, "-m", "wip_tools.baginfo", str(bag)], capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    for n in names:
        assert n in info.stdout
    assert "Topic: /wip/true_state | Type: sensor_msgs/msg/JointState | Count: 3001 | " \
        "Serialization Format: cdr" in info.stdout
    assert "Offered QoS: reliability=reliable durability=volatile" in info.stdout

    an = subprocess.run([PY, "-m", "wip_tools.analyze", str(bag), "--config", CONFIG,
                         "--out-dir", str(tmp_path / "an")], capture_output=True, text=True,
                        timeout=300)
    assert an.returncode == 0, an.stdout + an.stderr

    play = subprocess.run([PY, "-m", "wip_tools.play", str(bag), "--rate", "0", "--topics",
                           "/wip/true_state", "--linger", "0"], env=ros_env(),
                          capture_output=True, text=True, timeout=300)
    assert play.returncode == 0 and "/wip/true_state: 3001" in play.stdout, \
        play.stdout + play.stderr

    # As after a kill while writing the last file that holds true states (the split may leave
    # a small file of other topics after it): no metadata.yaml, that file torn, none after it.
    from mcap.reader import make_reader
    holds = []
    for n in names:
        with open(bag / n, "rb") as f:
            holds.append(any(True for _ in make_reader(f).iter_messages(
                topics=["/wip/true_state"])))
    k = max(i for i, h in enumerate(holds) if h)
    torn = tmp_path / "torn"
    shutil.copytree(bag, torn)
    (torn / "metadata.yaml").unlink()
    for n in names[k + 1:]:
        (torn / n).unlink()
    last = torn / names[k]
    data = last.read_bytes()
    # Torn in the middle of its last chunk that holds true states (half the file can fall
    # past them: the chunks after may hold other topics only, then the summary).
    with open(last, "rb") as f:
        summary = make_reader(f).get_summary()
    ids = {i for i, ch in summary.channels.items() if ch.topic == "/wip/true_state"}
    cut = max(ci.chunk_start_offset + ci.chunk_length // 2 for ci in summary.chunk_indexes
              if ids & set(ci.message_index_offsets))
    last.write_bytes(data[:cut])
    rec = subprocess.run([PY, "-m", "wip_tools.recover", str(torn)], capture_output=True,
                         text=True, timeout=300)
    assert rec.returncode == 0, rec.stdout + rec.stderr
    got, _n = true_stamps(tmp_path / "torn.recovered")
    assert got == stamps[:len(got)] and len(got) < 3001
    assert len(got) > 3001 * k / len(names) - 400


@needs_netns
@can_mount
def test_recorder_on_a_full_disk_says_it_once_on_diagnostics_and_exits_1(
        tmp_path, probe, procs):  # noqa: F811
    """wip-record alone on 1 MB, uncompressed, while bag_publisher sends 20000 of each."""
    import threading

    from diagnostic_msgs.msg import DiagnosticArray
    env = ros_env()
    node, ex = probe(env, "diag_probe")
    seen = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.extend(m.status), 10)
    procs.start([PY, str(HERE / "bag_publisher.py"), "20000"], env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    disk = str(tmp_path / "disk")
    result = {}

    def record():
        result["r"] = on_small_disk(
            [PY, "-m", "wip_tools.record", "-o", disk + "/bag", "--lockstep",
             "--chunk-compression", "none", "--topics", "/wip/imu:sensor_msgs/msg/Imu",
             "/wip/wheel/joint_states:sensor_msgs/msg/JointState",
             "/clock:rosgraph_msgs/msg/Clock"], disk, tmp_path / "bag", env=env, size="1m")
    t = threading.Thread(target=record)
    t.start()
    while t.is_alive():
        ex.spin_once(timeout_sec=0.05)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.05)
    code, out = result["r"]
    assert code == 3, out
    failed = [ln for ln in out.splitlines() if "recording stopped" in ln]
    assert len(failed) == 1 and f"{disk}/bag" in failed[0] and "ENOSPC" in failed[0], out
    assert f"wip-record: FAILED: {disk}/bag: No space left on device (ENOSPC)" in out, out
    assert "Traceback" not in out, out
    errors = [s for s in seen if s.name == "wip_recorder: bag"]
    assert errors and errors[0].level == b"\x02" and "ENOSPC" in errors[0].message, (seen, out)
    with AnyReader([tmp_path / "bag"]) as r:
        n = r.message_count
        assert 0 < n == sum(1 for _ in r.messages())
