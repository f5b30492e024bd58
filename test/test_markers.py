"""Issue 14, item 4: Foxglove-ready bags.

ROS-free: the robot's geometry (wip_sim_node.markers) on level, inclined, sinusoidal and
piecewise ground, the marker schedule, the MarkerArray packing, and the shipped Foxglove
layout against the topic contract. Over DDS (./run-tests.sh test/test_markers.py): a short
lockstep bring-up with ros.markers_hz, recorded; the MCAP is read with Foxglove's own mcap
reader and mcap-ros2-support decoder, independently of rosbags.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ros_util import CONFIG, ROOT, bringup, needs_netns, procs, ros_env  # noqa: F401 (fixture)
from wip_core.dynamics import kernel
from wip_ros import ros_params
from wip_core.dynamics.model import TRUE_STATE_NAMES, TrueSample, surface_arrays
from wip_ros import contract
from wip_sim_node.markers import (SURFACE_HALF_SPAN, SURFACE_POINTS, MarkerSchedule,
                                  RobotShape, Surface)

LAYOUT = Path(ROOT) / "docs" / "foxglove-layout.json"


def sample(alpha=0.0, beta=0.0, **kw):
    base = dict(t=1.0, A=0.2, alpha=alpha, alpha_dot=0.0, beta=beta, beta_dot=0.3,
                alpha_ddot=0.0, beta_ddot=0.0, u=0.04, contact=1, z=0.0)
    base.update(kw)
    return TrueSample(**base)


def params(**over):
    return ros_params.load(CONFIG, [f"{k}={v}" for k, v in over.items()])


# --- geometry -----------------------------------------------------------------------------

@pytest.mark.parametrize("alpha, beta", [(0.0, 0.0), (0.3, 2.5), (-1.1, -40.0), (0.02, 1437.2)])
def test_level_ground_wheel_rod_bob_spoke_and_surface(alpha, beta):
    p = params()
    r, rod = p["wheel_radius"], p["wheel_radius"] / p["rho"]
    g = RobotShape(p).geometry(sample(alpha, beta), 0.5)
    assert g.radius == r and g.rod_length == pytest.approx(rod)
    # The wheel centre stands r above level ground, r beta along it.
    assert g.centre == (pytest.approx(r * beta, abs=1e-12), pytest.approx(r, abs=1e-15))
    dx, dz = g.tip[0] - g.centre[0], g.tip[1] - g.centre[1]
    assert math.hypot(dx, dz) == pytest.approx(rod, rel=1e-12)        # rod length l
    assert math.atan2(dx, dz) == pytest.approx(alpha, abs=1e-12)      # leaning alpha (+x)
    sx, sz = g.spoke[0] - g.centre[0], g.spoke[1] - g.centre[1]
    assert math.hypot(sx, sz) == pytest.approx(r)
    assert math.atan2(sx, sz) == pytest.approx(math.remainder(beta, 2 * math.pi), abs=1e-9)
    xs = np.array([q[0] for q in g.surface])
    zs = np.array([q[1] for q in g.surface])
    assert len(g.surface) == SURFACE_POINTS and np.all(np.diff(xs) > 0)
    assert np.allclose(zs, 0.0, atol=1e-15)
    assert xs[0] == pytest.approx(r * beta - SURFACE_HALF_SPAN * rod)
    assert xs[-1] == pytest.approx(r * beta + SURFACE_HALF_SPAN * rod)
    assert g.surface[SURFACE_POINTS // 2][0] == pytest.approx(r * beta)   # under the axle


def test_inclined_ground_the_wheel_rolls_along_it_radius_r_above_it():
    z0 = 0.1
    p = params(**{"surface.z0": z0})
    r = p["wheel_radius"]
    shape = RobotShape(p)
    a, b = shape.geometry(sample(beta=0.0), 0.0), shape.geometry(sample(beta=3.0), 0.0)
    step = np.subtract(b.centre, a.centre)
    assert step == pytest.approx([3.0 * r * math.cos(z0), 3.0 * r * math.sin(z0)])
    for g in (a, b):
        # Every surface point lies on the one line through the origin at angle z0, and the
        # centre is r from it.
        pts = np.array(g.surface)
        normal = np.array([-math.sin(z0), math.cos(z0)])
        assert np.allclose(pts @ normal, 0.0, atol=1e-12)
        assert np.dot(g.centre, normal) == pytest.approx(r)


@pytest.mark.parametrize("over", [
    {"surface.kind": "sinusoid", "surface.amplitude": 0.08, "surface.wavenumber": 0.7,
     "surface.phase": 0.3},
    {"surface.kind": "piecewise", "surface.breaks": "[1.0, 4.0]",
     "surface.values": "[0.0, 0.1, -0.05]"},
])
def test_uneven_ground_follows_the_kernels_profile(over):
    p = params(**over)
    r = p["wheel_radius"]
    zk, zp = surface_arrays(p)
    s = Surface(p, r)
    for b in (-7.0, -0.5, 0.0, 0.99, 1.0, 2.5, 4.0, 11.0):
        assert s.z(b) == kernel.surface_z(b, zk, zp)
    # dC/dbeta = r (cos z, sin z) (wip_core.sensing.sensors): against a fine trapezoid from 0.
    for b in (-6.0, 2.7, 9.5):
        bb = np.linspace(0.0, b, 400001)
        z = np.array([kernel.surface_z(x, zk, zp) for x in bb])
        want = (s._origin[0] + r * np.trapezoid(np.cos(z), bb),
                s._origin[1] + r * np.trapezoid(np.sin(z), bb))
        fresh = Surface(p, r).centre(b)
        # (1 um: the trapezoid itself errs by ~1e-7 m at the steps of a piecewise profile)
        assert fresh == (pytest.approx(want[0], abs=1e-6), pytest.approx(want[1], abs=1e-6))
        # ... and the same whatever angles were asked for before (the sinusoid integrates on).
        assert s.centre(b) == (pytest.approx(fresh[0], abs=1e-12),
                               pytest.approx(fresh[1], abs=1e-12))
    g = RobotShape(p).geometry(sample(beta=2.2), 0.0)
    zc = kernel.surface_z(2.2, zk, zp)
    under = g.surface[SURFACE_POINTS // 2]
    assert under == (pytest.approx(g.centre[0] + r * math.sin(zc)),
                     pytest.approx(g.centre[1] - r * math.cos(zc)))


@pytest.mark.parametrize("hz, duration_s", [(10.0, 4.516), (3.0, 100.0), (60.0, 2.0)])
def test_schedule_counts_plant_time(hz, duration_s):
    period = 0.1 * 0.225807     # one control period of the paper's loop [s]
    n = int(duration_s / period) + 1
    sched = MarkerSchedule(hz)
    due = [i for i in range(n) if sched.due(i * period)]
    if hz * period < 1.0:
        assert len(due) == math.floor((n - 1) * period * hz + 1e-9) + 1
        # Each is the first period at or after k / hz.
        for k, i in enumerate(due):
            assert i == math.ceil(k / (hz * period) - 1e-9)
    else:
        assert due == list(range(n))         # at most one per period
    assert not any(MarkerSchedule(0.0).due(i * period) for i in range(100))


# --- message packing ----------------------------------------------------------------------

def test_marker_array_layout():
    from visualization_msgs.msg import Marker

    from wip_sim_node.marker_msgs import RobotMarkers
    p = params()
    shape = RobotShape(p)
    g = shape.geometry(sample(alpha=0.2, beta=5.0, u=-0.0123), 1.25)
    rm = RobotMarkers(shape.r, shape.rod)
    ma = rm.array(g, 1.25)
    types = [m.type for m in ma.markers]
    assert types == [Marker.CYLINDER, Marker.LINE_LIST, Marker.SPHERE, Marker.LINE_STRIP,
                     Marker.LINE_LIST, Marker.TEXT_VIEW_FACING]
    assert [m.id for m in ma.markers] == list(range(6))
    for m in ma.markers:
        assert m.ns == "wip" and m.header.frame_id == contract.MARKER_FRAME == "world"
        assert m.action == Marker.ADD and not m.frame_locked
        assert (m.lifetime.sec, m.lifetime.nanosec) == (0, 0)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 250_000_000)
    wheel = ma.markers[0]
    assert (wheel.pose.position.x, wheel.pose.position.z) == g.centre
    assert wheel.scale.x == wheel.scale.y == pytest.approx(2 * shape.r)
    # The cylinder's axis (its local z) lies along the axle (y): a quarter turn about x.
    q = wheel.pose.orientation
    z_axis = (2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x),
              1 - 2 * (q.x ** 2 + q.y ** 2))
    assert abs(z_axis[1]) == pytest.approx(1.0) and math.hypot(q.x, q.w) == pytest.approx(1.0)
    rod = ma.markers[1]
    assert [(pt.x, pt.z) for pt in rod.points] == [g.centre, g.tip]
    assert (ma.markers[2].pose.position.x, ma.markers[2].pose.position.z) == g.tip
    assert [(pt.x, pt.z) for pt in ma.markers[3].points] == list(g.surface)
    spoke = ma.markers[4]
    assert [(pt.x, pt.z) for pt in spoke.points] == [g.centre, g.spoke]
    assert all(pt.y < -0.5 * g.width for pt in spoke.points)        # on the wheel's -y face
    text = ma.markers[5].text
    assert "t = 1.0 (1.25 s)" in text and "u = -0.01230" in text
    tf = rm.wheel_frame(g, 1.25)
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", contract.WHEEL_FRAME)
    assert (tf.transform.translation.x, tf.transform.translation.z) == g.centre


# --- the Foxglove layout ------------------------------------------------------------------

def test_foxglove_layout_shows_the_markers_and_plots_the_contracts_fields():
    lay = json.loads(LAYOUT.read_text())
    panels = lay["configById"]

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(lay["layout"])) == sorted(panels)
    three = [v for k, v in panels.items() if k.startswith("3D!")]
    assert len(three) == 1
    assert three[0]["topics"]["/" + contract.MARKERS]["visible"] is True
    assert three[0]["followTf"] == contract.WHEEL_FRAME
    paths = {p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]}
    est = contract.ESTIMATE_NAMES
    want = {f"/{contract.TRUE_STATE}.position[{TRUE_STATE_NAMES.index('alpha')}]",
            f"/{contract.ESTIMATE}.position[{est.index('alpha')}]",
            f"/{contract.COMMAND}.data[0]",
            f"/{contract.TRUE_STATE}.position[{TRUE_STATE_NAMES.index('beta_dot')}]",
            f"/{contract.ESTIMATE}.position[{est.index('beta_dot')}]"}
    assert paths == want
    suite = {"/" + t.lstrip("/") for t, _ in contract.SUITE_TOPICS}
    assert {v.split(".")[0] for v in paths} <= suite
    assert {"/" + contract.MARKERS, "/" + contract.MARKERS_WHEEL_FRAME} <= suite


# --- over DDS -----------------------------------------------------------------------------

@needs_netns
def test_lockstep_bag_holds_the_robot_markers(procs, tmp_path):  # noqa: F811
    """wip-bringup --mode lockstep --duration 20 --set ros.markers_hz=10 --record: 10 arrays
    per second of plant time, each the geometry of the true state it is stamped with."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    duration, hz = 20.0, 10.0
    bag = tmp_path / "bag"
    code, s, out = bringup(procs, ros_env(), ["--mode", "lockstep", "--duration", str(duration),
                                              "--set", f"ros.markers_hz={hz}",
                                              "--record", str(bag)], 120, tmp_path)
    assert code == 0, out
    p = params()
    T = math.sqrt(p["wheel_radius"] / p["rho"] / (p["gamma"] * p["g"]))
    r = p["wheel_radius"]
    decoded = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _msg, ros in reader.iter_decoded_messages(
                topics=["/wip/markers", "/wip/markers/wheel_frame", "/wip/true_state"]):
            decoded.setdefault(channel.topic, []).append((schema.name, ros))
    markers, frames = decoded["/wip/markers"], decoded["/wip/markers/wheel_frame"]
    assert {name for name, _ in markers} == {"visualization_msgs/msg/MarkerArray"}
    assert {name for name, _ in frames} == {"geometry_msgs/msg/TransformStamped"}
    assert abs(len(markers) - duration * T * hz) <= 1, len(markers)
    assert len(frames) == len(markers)

    def ns(stamp):
        return stamp.sec * 10**9 + stamp.nanosec

    truth = {ns(m.header.stamp): dict(zip(m.name, m.position))
             for _, m in decoded["/wip/true_state"]}
    assert len(truth) == round(duration / p["dt"]) + 1
    period = p["dt"] * T
    betas = []
    for k, (_, ma) in enumerate(markers):
        types = [m.type for m in ma.markers]
        assert types == [3, 5, 2, 4, 5, 9], types    # CYLINDER, LINE_LIST, SPHERE, ...
        st = ns(ma.markers[0].header.stamp)
        # The first control period at or after k / hz of plant time (deterministic).
        i = math.ceil(k / (hz * period) - 1e-9)
        assert abs(st - i * period * 1e9) < 2, (k, st)
        x = truth[st]
        wheel = ma.markers[0].pose.position
        assert wheel.x == pytest.approx(r * x["beta"], abs=1e-12)     # x follows r beta
        assert wheel.z == pytest.approx(r)
        bob = ma.markers[2].pose.position
        assert math.atan2(bob.x - wheel.x, bob.z - wheel.z) == pytest.approx(x["alpha"])
        fr = frames[k][1]
        assert ns(fr.header.stamp) == st and fr.child_frame_id == contract.WHEEL_FRAME
        assert fr.transform.translation.x == wheel.x
        betas.append(x["beta"])
    assert betas[-1] > betas[0] + 5.0                    # the wheel rolled on (beta' ~ 0.5)
