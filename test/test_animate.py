"""wip-animate: the wheel and pendulum rolling on z(beta), from a CSV or a bag, as a GIF."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from PIL import Image

from conftest import CONFIG
from wip_core.dynamics import kernel
from wip_core.harness import loop
from wip_core import params
from wip_core.dynamics.model import surface_arrays
from wip_tools import animate

BIN = os.path.dirname(sys.executable)


@pytest.fixture(scope="module")
def csv(tmp_path_factory):
    """50 time units at dt 0.1 (501 rows): the wheel stops at t = 2.2 and sticks to 3.3."""
    p = params.load(CONFIG, ["initial.beta_dot=0.05"])
    res = loop.closed_loop(p, 50.0)
    path = tmp_path_factory.mktemp("anim") / "short.csv"
    loop.write_csv(str(path), res.rows)
    assert len(res.rows) == 501
    return path


def frames(path) -> int:
    with Image.open(path) as im:
        return im.n_frames


def test_gif_has_the_expected_frame_count(csv, tmp_path, capsys):
    gif = tmp_path / "a.gif"
    assert animate.main([str(csv), "--config", CONFIG, "--every", "10", "--out", str(gif)]) == 0
    assert gif.stat().st_size > 0 and frames(gif) == 51          # samples 0, 10, ..., 500
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith(f"wip-animate: wrote {gif}: 51 frames")
    # a time window and a frame count; the default name beside the input
    assert animate.main([str(csv), "--config", CONFIG, "--start", "10", "--end", "20",
                         "--frames", "7"]) == 0
    assert frames(csv.with_suffix(".gif")) == 7
    assert "7 frames" in capsys.readouterr().out


def test_stops_adds_a_frame_where_the_stride_skips_the_sticking(csv):
    d = animate.load(str(csv), params.load(CONFIG))
    stuck = np.flatnonzero(d["contact"] == 0)
    s0 = int(stuck[0])                                    # one stop, near t = 2.3, ~1 unit
    assert stuck.tolist() == list(range(s0, s0 + stuck.size)) and 20 < s0 and stuck[-1] < 50
    t, c = d["t"], d["contact"]
    assert animate.frame_indices(t, every=10, contact=c).size == 51      # sample 30 shows it
    assert animate.frame_indices(t, every=50).tolist() == list(range(0, 501, 50))
    got = animate.frame_indices(t, every=50, contact=c).tolist()
    assert got == sorted([*range(0, 501, 50), s0])
    assert animate.frame_indices(t, start=25.0, end=30.0, every=7, contact=c).size == 8


def test_each_frame_shows_time_torque_and_contact(csv):
    p = params.load(CONFIG)
    d = animate.load(str(csv), p)
    idx = animate.frame_indices(d["t"], every=1)
    sc = animate.Scene(d, idx, p, 60)
    i = int(np.flatnonzero(d["contact"] == 0)[0])              # the wheel sticks
    sc.update(i)
    assert "stuck" in sc.state_text.get_text()
    stuck_face = sc.wheel.get_facecolor()
    assert stuck_face == to_rgba(animate.STUCK_COLOR)
    T = math.sqrt(p["wheel_radius"] / p["rho"] / p["g"])
    assert sc.t_text.get_text() == f"t = {d['t'][i]:.2f}  ({d['t'][i] * T:.2f} s)"
    assert f"u = {d['u'][i]:+.4g}" == sc.u_text.get_text()
    sc.update(i + 20)
    assert "rolling" in sc.state_text.get_text() and sc.wheel.get_facecolor() != stuck_face
    # the wheel touches the surface; the pendulum leans alpha from the vertical
    r, length = p["wheel_radius"], p["wheel_radius"] / p["rho"]
    cx, cy = sc.wheel.center
    assert math.isclose(cx, r * d["beta"][i + 20], abs_tol=1e-9) and math.isclose(cy, r)
    (x0, x1), (y0, y1) = (sc.rod.get_xdata(), sc.rod.get_ydata())
    assert math.isclose(math.atan2(x1 - x0, y1 - y0), d["alpha"][i + 20], abs_tol=1e-12)
    assert math.isclose(math.hypot(x1 - x0, y1 - y0), length)


def test_surface_follows_the_plants_inclination():
    beta = np.linspace(-3.0, 7.0, 101)
    for sets in (["surface.kind=constant", "surface.z0=0.1"],
                 ["surface.kind=sinusoid", "surface.z0=0.02", "surface.amplitude=0.1",
                  "surface.wavenumber=2.0", "surface.phase=0.3"],
                 ["surface.kind=piecewise", "surface.breaks=[0.0, 2.0]",
                  "surface.values=[0.0, 0.1, -0.05]"]):
        p = params.load(CONFIG, sets)
        kind, par = surface_arrays(p)
        want = [kernel.surface_z(b, kind, par) for b in beta]
        np.testing.assert_allclose(animate.surface_z(p, beta), want, atol=1e-15)
    p = params.load(CONFIG, ["surface.kind=constant", "surface.z0=0.1"])
    b, x, y = animate.surface_path(p, -2.0, 5.0)
    r = p["wheel_radius"]
    np.testing.assert_allclose(x, r * b * math.cos(0.1), atol=1e-12)      # an inclined line
    np.testing.assert_allclose(y, r * b * math.sin(0.1), atol=1e-12)


def test_from_a_bag_with_the_torque_from_the_command_topic(tmp_path, capsys):
    from rosbags.typesys.stores.ros2_jazzy import (builtin_interfaces__msg__Time as Time,
                                                   sensor_msgs__msg__JointState as JS,
                                                   std_msgs__msg__Float64MultiArray as F64,
                                                   std_msgs__msg__Header as Header,
                                                   std_msgs__msg__MultiArrayLayout as Layout)
    from wip_tools.bagio import typestore
    from wip_tools.bagwrite import CrashSafeWriter
    p = params.load(CONFIG)
    T = math.sqrt(p["wheel_radius"] / p["rho"] / p["g"])
    ts = typestore()
    w = CrashSafeWriter(tmp_path / "bag", "sqlite3")
    w.add_topic("/wip/true_state", "sensor_msgs/msg/JointState")
    w.add_topic("/wip/effort_controller/commands", "std_msgs/msg/Float64MultiArray")
    for i in range(11):
        ns = int(round(i * p["dt"] * T * 1e9))
        h = Header(Time(ns // 10**9, ns % 10**9), "")
        m = JS(h, ["alpha", "beta", "beta_dot", "contact"],
               np.array([0.01, 0.1 * i, 0.5, 1.0 if i < 6 else 0.0]), np.zeros(0), np.zeros(0))
        w.write("/wip/true_state", ns, ts.serialize_cdr(m, "sensor_msgs/msg/JointState"))
        cmd = F64(Layout([], 0), np.array([0.01 * i]))
        w.write("/wip/effort_controller/commands", ns + 1,
                ts.serialize_cdr(cmd, "std_msgs/msg/Float64MultiArray"))
    w.close()
    d = animate.load(str(tmp_path / "bag"), p)
    # the command logged before each true state: none before the first
    np.testing.assert_allclose(d["u"], [0.0] + [0.01 * i for i in range(10)])
    assert animate.main([str(tmp_path / "bag"), "--config", CONFIG, "--every", "1"]) == 0
    assert frames(tmp_path / "bag.gif") == 11
    assert "11 frames" in capsys.readouterr().out


def test_a_bad_input_is_one_line_and_exit_2(tmp_path, csv, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    for args in ([str(csv), "--every", "0"], [str(csv), "--start", "60"]):
        assert animate.main([*args, "--out", str(tmp_path / "x.gif")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("wip-animate: ") and len(err.strip().splitlines()) == 1
    for args in ([str(bad)], [str(tmp_path / "missing.csv")]):
        r = subprocess.run([os.path.join(BIN, "wip-animate"), *args, "--config", CONFIG],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith("wip-animate: ") and len(r.stderr.strip().splitlines()) == 1
        assert r.stdout == ""
    assert not list(tmp_path.glob("*.gif"))
