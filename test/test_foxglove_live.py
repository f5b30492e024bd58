"""wip-bringup --foxglove in realtime, watched and tuned by a Foxglove client we did not write.

@foxglove/ws-protocol's FoxgloveClient (npm, installed here from package-lock.json with
``npm ci`` into the git-ignored test/foxglove_client/node_modules by scripts/ensure-venv.sh,
since the tests run without network) decodes the CDR payloads with
@foxglove/rosmsg2-serialization; the same run is recorded and read back with Foxglove's mcap
reader and mcap_ros2's decoder, so the values are compared between two independent decoders of
two subscriptions. The client sets k1 = 1.5 (a larger stability margin than the file's 1.7) and
an unstable k1 = -1.0 (a JavaScript number: JSON carries it as the integer -1, which the server
coerces to the double k1 is), and a second client subscribes
to everything, sends garbage and vanishes in the middle of a frame.
"""
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from ros_util import ROOT, bringup, needs_netns, procs, ros_env  # noqa: F401 (procs: fixture)
from wip_foxglove.book import ABRUPT

pytestmark = needs_netns
CLIENT = Path(ROOT) / "test" / "foxglove_client"
# Model time: 24.8 s wall. The client needs about 6 s of the loop after it connects (3 s of
# state, then the gains, then the second client), and the server starts only once the nodes
# are active: on a loaded machine 22.6 s once left too little of the run.
DURATION = 110.0
WANTED = {"/wip/true_state", "/wip/markers", "/wip/markers/wheel_frame", "/diagnostics",
          "/wip/estimate", "/wip/effort_controller/commands"}
LAYOUT = Path(ROOT) / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def node_client():
    """The client, its npm packages installed by scripts/ensure-venv.sh (npm ci)."""
    assert shutil.which("node"), "Node.js 20 is needed (apt-get install nodejs npm)"
    assert (CLIENT / "node_modules" / ".installed").exists(), \
        "the client's npm packages are not installed: run scripts/ensure-venv.sh (npm ci)"
    return CLIENT / "live_client.js"


def bag_messages(bag, topic):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = []
    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, ros in reader.iter_decoded_messages(topics=[topic]):
            out.append(ros)
    return out


def stamp_ns(h):
    return h.stamp.sec * 10**9 + h.stamp.nanosec


def ns(pair):
    return pair[0] * 10**9 + pair[1]


def test_a_foreign_client_watches_and_tunes_a_realtime_run(procs, node_client, tmp_path):  # noqa: F811,E501
    env = ros_env()
    bag = tmp_path / "bag"
    result = tmp_path / "client.json"
    client = procs.start(["node", str(node_client), "ws://127.0.0.1:8765", "400", "1.5", "-1.0",
                          str(result)], env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    code, s, out = bringup(procs, env, ["--mode", "realtime", "--duration", str(DURATION),
                                        "--foxglove", "--record", str(bag)], 400, tmp_path)
    got_out, got_err = client.communicate(timeout=60)
    assert code == 0, out
    assert result.exists(), got_out + got_err
    got = json.loads(result.read_text())
    fox, pl, pid = s["foxglove"], s["plant"], s["pid"]

    # Connected through the subprotocols it offers; every channel ros2msg/cdr.
    assert got["connected"] and got["ended"] == "server closed", got_err
    assert got["protocol"] in ("foxglove.websocket.v1", "foxglove.sdk.v1")
    assert "parameters" in got["server"]["capabilities"]
    assert got["channels"]["/wip/true_state"] == ["sensor_msgs/msg/JointState", "cdr", "ros2msg"]
    assert set(got["channels"]) >= {"/wip/true_state", "/wip/markers", "/diagnostics",
                                    "/wip/imu", "/wip/markers/wheel_frame"}
    assert not got["errors"], got["errors"]

    # The state at the rate published: every bag message within the client's window came.
    bag_state = bag_messages(bag, "/wip/true_state")
    mine = {ns(m[0]): m for m in got["true_state"]}
    lo, hi = min(mine), max(mine)
    window = [m for m in bag_state if lo <= stamp_ns(m.header) <= hi]
    assert len(window) > 200
    assert len(mine) >= 0.95 * len(window), (len(mine), len(window))
    # ... decoding to the values the bag holds, to the last bit. In realtime the recorder's
    # reliable KEEP_LAST reader can lose a sample to a starved moment, as the client can: the
    # two decoders are compared on what both hold, nearly all of the client's.
    by_stamp = {stamp_ns(m.header): m for m in bag_state}
    both = [m for m in got["true_state"] if ns(m[0]) in by_stamp]
    assert len(both) >= 0.99 * len(mine), (len(both), len(mine))
    for st, names, pos in both:
        ref = by_stamp[ns(st)]
        assert names == list(ref.name) and pos == list(ref.position)
    # Markers (world frame, six of them) and the wheel frame the 3D view follows.
    assert len(got["markers"]) > 50 and {m[1:3] == [6, "world"] for m in got["markers"]} == {True}
    wf = got["wheel_frame"]
    assert len(wf) > 50 and {(f[1], f[2]) for f in wf} == {("world", "wip_wheel")}
    bag_wf = {stamp_ns(m.header): m.transform.translation.x
              for m in bag_messages(bag, "/wip/markers/wheel_frame")}
    wf_both = [f for f in wf if ns(f[0]) in bag_wf]
    assert len(wf_both) >= 0.99 * len(wf) and all(bag_wf[ns(f[0])] == f[3] for f in wf_both)
    assert any(name == "wip_plant: loop" for name, _, _ in got["diagnostics"])

    # docs/foxglove-layout.json works live: its 3D topic and every plotted path are served,
    # and each path's index is inside the arrays that arrived.
    panels = json.loads(LAYOUT.read_text())["configById"]
    assert set(panels["3D!wip"]["topics"]) <= set(got["received"])
    for path in (p["value"] for k, v in panels.items() if k.startswith("Plot!")
                 for p in v["paths"]):
        topic, _, field = path.partition(".")
        index = int(field.split("[")[1].rstrip("]"))
        n = len(got["true_state"][0][2]) if topic == "/wip/true_state" else got["lengths"][topic]
        assert got["received"][topic] > 200 and index < n, path

    # k1 set from the client (an integer on the wire, coerced to the double it is) reaches the
    # PID; the unstable one is refused by the PID's own check, and the client is told.
    assert got["params"]["set-stable"] == [["/wip_pid.k1", "float64", 1.5]]
    assert got["params"]["set-unstable"] == [["/wip_pid.k1", "float64", 1.5]]
    assert dict((n, v) for n, _, v in got["params"]["get-after"])["/wip_pid.k1"] == 1.5
    assert pid["k1"] == 1.5
    refusals = [m for lvl, m in got["status"] if lvl == 2 and "/wip_pid.k1" in m]
    assert refusals and "unstable" in refusals[0] and "-1.0" in refusals[0], got["status"]

    # The second client vanished mid-frame after garbage: counted, the loop stayed upright.
    assert got["vanished"]
    assert fox["invalid_message"] >= 2 and sum(fox.get(k, 0) for k in ABRUPT) >= 1, fox
    assert fox["clients_admitted"] == 2 and fox["parameter_refusals"] == 1
    assert pl["fallen"] is False and pl["periods"] == round(DURATION / 0.1)
    # DDS subscriptions only for what a client holds: the vanished client's went with it, the
    # first client's four remained until their topics left the graph at the end.
    extra = set(fox["received"]) - WANTED
    assert WANTED < set(fox["received"]) and fox["dds_subscribed"] == len(fox["received"])
    assert fox["dds_unsubscribed_no_client"] == len(extra), fox
    assert fox["dds_unsubscribed_topic_gone"] == len(WANTED), fox
