"""The figures of wip-plot and wip-analyze (wip_tools.plot) read at a glance.

Each expected line is present (by its label), has finite data, and its colour stands out
from the axes' background; observed is drawn over true, thinner, so neither hides the
other; stops and reversals are marked; the dwell histogram's log axis spans the data's bars;
every figure is written as PNG and SVG and named in the log with a caption; the panels are
the same from a CSV and from a bag of the same run.
"""
import math

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from conftest import CONFIG
from wip_core.harness import loop
from wip_core import params
from wip_tools import plot

L = plot.LABELS
MIN_CONTRAST = 0.3      # relative-luminance difference against the axes background


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 300-unit run that stops, sticks and reverses (inversion observer, paper sensors)."""
    p = params.load(CONFIG, ["observer.method=inversion", "sensors.model=paper_relative",
                             "initial.beta_dot=0.05"])
    res = loop.closed_loop(p, 300.0)
    path = tmp_path_factory.mktemp("fig") / "run.csv"
    loop.write_csv(str(path), res.rows)
    return p, res.rows, path, plot.load_series(str(path))


def luminance(color) -> float:
    """WCAG relative luminance of a matplotlib colour (composited on white if translucent)."""
    r, g, b, a = to_rgba(color)
    rgb = [a * c + (1 - a) for c in (r, g, b)]
    lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def all_axes(fig):
    """The figure's axes and their insets."""
    return [a for ax in fig.axes for a in (ax, *ax.child_axes)]


def lines(fig, label):
    """The Line2D artists of fig whose label is label (or starts with it, for markers)."""
    return [ln for ax in all_axes(fig) for ln in ax.get_lines()
            if ln.get_label() == label or ln.get_label().startswith(label + " (")]


def visible_line(fig, label):
    found = lines(fig, label)
    assert len(found) == 1, f"{label!r}: {len(found)} lines"
    ln = found[0]
    ax = ln.axes
    x, y = (np.asarray(v, dtype=float) for v in ln.get_data())
    assert x.size > 0 and x.size == y.size, label
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(y)), label
    assert ln.get_visible() and (ln.get_alpha() is None or ln.get_alpha() >= 0.9), label
    bg = luminance(ax.get_facecolor())
    if ln.get_linestyle() in ("None", "none", " ", ""):
        assert ln.get_markersize() >= 4, label
        color = ln.get_markerfacecolor()
    else:
        assert ln.get_linewidth() >= 0.5, label
        color = ln.get_color()
    assert abs(luminance(color) - bg) > MIN_CONTRAST, (label, color, ax.get_facecolor())
    # the legend names it
    legend = ax.get_legend()
    assert legend is not None and any(t.get_text() == ln.get_label() for t in legend.get_texts())
    return ln


def test_paper_figure_two_panels_every_line_visible_and_labelled(run):
    _, _, _, d = run
    fig, caption = plot.paper_figure(d)
    ax_alpha, ax_loop = fig.axes[:2]
    assert ax_alpha.get_position().x1 <= ax_loop.get_position().x0     # side by side
    t_true = visible_line(fig, L["alpha_true"])
    t_obs = visible_line(fig, L["alpha_obs"])
    assert t_true.axes is ax_alpha and t_obs.axes is ax_alpha
    np.testing.assert_array_equal(t_true.get_xdata(), d["t"])
    np.testing.assert_array_equal(t_true.get_ydata(), d["alpha"])
    l_true = visible_line(fig, L["loop_true"])
    l_obs = visible_line(fig, L["loop_obs"])
    assert l_true.axes is ax_loop and l_obs.axes is ax_loop
    for true, obs in ((t_true, t_obs), (l_true, l_obs)):
        # observed on top, thinner and dashed: the true line shows around and between it
        assert obs.get_zorder() > true.get_zorder()
        assert obs.get_linewidth() < true.get_linewidth()
        assert obs.get_linestyle() != true.get_linestyle()
        assert to_rgba(obs.get_color()) != to_rgba(true.get_color())
    assert "2 stops and 1 reversal" in caption and "\n" not in caption


def test_stops_and_reversals_are_marked_with_their_t(run):
    _, _, _, d = run
    ev = plot.events(d)
    # this run stops at t = 2.2 (rolls on), stops at 51.5, sticks and reverses at 56.4
    assert ev["stop"].size == 2 and ev["reversal"].size == 1
    assert np.all(d["contact"][ev["stop"]] == 0) and np.all(d["contact"][ev["stop"] - 1] != 0)
    i = ev["reversal"][0]
    assert np.sign(d["beta_dot"][i]) == -np.sign(d["beta_dot"][ev["stop"][1] - 1])
    fig, _ = plot.phase_figure(d)
    stop = visible_line(fig, L["stop"])
    rev = visible_line(fig, L["reversal"])
    np.testing.assert_array_equal(stop.get_xdata(), d["beta"][ev["stop"]])
    np.testing.assert_array_equal(rev.get_ydata(), d["beta_dot"][ev["reversal"]])
    texts = [t.get_text() for ax in all_axes(fig) for t in ax.texts]
    for k in (*ev["stop"], *ev["reversal"]):
        assert f"t={d['t'][k]:.4g}" in texts
        assert f"{d['t'][k]:.4g}" in stop.get_label() + rev.get_label()
    # the alpha panel marks them too
    fig, _ = plot.alpha_figure(d)
    assert visible_line(fig, L["stop"]).get_xdata().tolist() == d["t"][ev["stop"]].tolist()


def test_events_with_and_without_a_contact_column():
    bd = np.array([0.3, 0.1, 0.0, 0.0, 0.2, 0.1, 0.0, 0.0, -0.1, -0.3, 0.2])
    contact = np.array([1, 1, 0, 0, 1, 1, 0, 0, -1, -1, 1])
    ev = plot.events({"beta_dot": bd, "contact": contact})
    # stops at 2 and 6; the breakaway at 4 goes on forward, the one at 8 reverses; 10
    # reverses without sticking
    assert ev["stop"].tolist() == [2, 6] and ev["reversal"].tolist() == [8, 10]
    ev = plot.events({"beta_dot": bd})
    assert ev["stop"].tolist() == [2, 6, 10] and ev["reversal"].tolist() == [8, 10]
    none = plot.events({"beta_dot": np.linspace(0.5, 0.1, 20), "contact": np.ones(20)})
    assert none["stop"].size == 0 and none["reversal"].size == 0


def test_error_panel_is_observed_minus_true(run):
    _, _, _, d = run
    fig, caption = plot.error_figure(d)
    a = visible_line(fig, L["alpha_err"])
    b = visible_line(fig, L["beta_dot_err"])
    np.testing.assert_allclose(a.get_ydata(), d["alpha_obs"] - d["alpha"])
    np.testing.assert_allclose(b.get_ydata(), d["beta_dot_obs"] - d["beta_dot"])
    assert "rms" in caption
    # samples the observer did not use (obs_valid 0) are left out; no estimate: no figure
    d2 = dict(d, obs_valid=np.where(np.arange(d["t"].size) < 10, 0.0, 1.0))
    fig, _ = plot.error_figure(d2)
    assert lines(fig, L["alpha_err"])[0].get_xdata()[0] == d["t"][10]
    bare = {k: d[k] for k in ("t", "alpha", "beta", "beta_dot")}
    assert plot.error_figure(bare) is None
    names = [name for name, _, _ in plot.figures(bare)]
    assert names == ["paper", "alpha", "phase"]
    fig, _ = plot.paper_figure(bare)
    assert not lines(fig, L["alpha_obs"]) and visible_line(fig, L["alpha_true"])


def test_dwell_histogram_axis_shows_the_data():
    # one long visit: the geometric(1/2) reference at n = 80 is 4e-25
    rows = [{"width": 0.01, "source": "true", "visits": 9, "lengths": [1] * 5 + [2, 2, 3, 80]},
            {"width": 0.01, "source": "observed", "visits": 4, "lengths": [1, 1, 2, 4]},
            {"width": 0.05, "source": "true", "visits": 1, "lengths": [500]}]
    fig, caption = plot.dwell_figure(rows, 0.01)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    heights = [b.get_height() for c in ax.containers for b in c]
    lo, hi = ax.get_ylim()
    assert lo <= min(heights) and hi >= max(heights)
    assert lo > 1e-6 * max(heights)
    geo = visible_line(fig, L["geometric"])
    assert np.all(geo.get_ydata() >= lo)             # the reference clipped to the axis
    labels = [c.get_label() for c in ax.containers]
    assert labels == [f"{L['dwell_true']} (9 visits)", f"{L['dwell_obs']} (4 visits)"]
    bg = luminance(ax.get_facecolor())
    for c in ax.containers:
        assert all(abs(luminance(b.get_facecolor()) - bg) > MIN_CONTRAST for b in c)
    assert ax.get_xlim()[1] >= 80
    assert "true 9, observed 4" in caption
    fig, caption = plot.dwell_figure([], 0.01)          # no visits: an axis still, and says so
    assert "no visits" in caption


def test_dwell_histogram_bars_end_clear_of_the_axis_edges():
    # A run's two long visits (wip-analyze of the paper run: 103 samples each, both sources):
    # the right-hand bar of the longest visit must end visibly inside the axis.
    rows = [{"width": 0.005, "source": s, "visits": 2, "lengths": [102, 103]}
            for s in ("true", "observed")]
    fig, _caption = plot.dwell_figure(rows, 0.005)
    ax = fig.axes[0]
    x0, x1 = ax.get_xlim()
    edges = [(b.get_x(), b.get_x() + b.get_width()) for c in ax.containers for b in c]
    assert min(a for a, _ in edges) >= x0
    assert max(b for _, b in edges) <= x1 - 0.01 * (x1 - x0)


def test_wip_plot_writes_png_and_svg_each_named_with_a_caption(run, tmp_path, capsys):
    _, _, path, _ = run
    assert plot.main([str(path), "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    names = [f"run_{n}.{x}" for n in ("paper", "alpha", "phase", "error") for x in ("png", "svg")]
    assert len(out) == len(names)
    for line, name in zip(out, names):
        f = tmp_path / name
        assert line.startswith(f"wip-plot: wrote {f}: ") and len(line) > len(str(f)) + 30
        head = f.read_bytes()[:200]
        assert head.startswith(b"\x89PNG") if name.endswith("png") else b"<svg" in head
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def test_analyze_draws_the_same_panels_from_a_csv_and_from_a_bag(run, tmp_path, capsys):
    """The same run as CSV and as a bag of /wip/true_state and /wip/estimate: same lines."""
    from rosbags.typesys.stores.ros2_jazzy import (builtin_interfaces__msg__Time as Time,
                                                   sensor_msgs__msg__JointState as JS,
                                                   std_msgs__msg__Header as Header)
    from wip_core.dynamics.model import TRUE_STATE_NAMES
    from wip_tools import analyze
    from wip_tools.bagio import typestore
    from wip_tools.bagwrite import CrashSafeWriter

    p, rows, _, _ = run
    rows = rows[:700]                    # both stops and the reversal
    csv = tmp_path / "short.csv"
    loop.write_csv(str(csv), rows)
    c = {n: i for i, n in enumerate(loop.COLUMNS)}
    T = params.config(p).T
    ts = typestore()
    w = CrashSafeWriter(tmp_path / "bag", "sqlite3")
    w.add_topic("/wip/true_state", "sensor_msgs/msg/JointState")
    w.add_topic("/wip/estimate", "sensor_msgs/msg/JointState")
    est_names = {"alpha": "alpha_obs", "alpha_dot": "alpha_dot_obs", "A": "A_est", "u": "u_obs",
                 "beta": "beta_obs", "beta_dot": "beta_dot_obs", "valid": "obs_valid"}
    for row in rows:
        ns = int(round(row[c["t"]] * T * 1e9))
        h = Header(Time(ns // 10**9, ns % 10**9), "")
        tru = JS(h, list(TRUE_STATE_NAMES),
                 np.array([row[c[n]] if n in c else 0.0 for n in TRUE_STATE_NAMES], float),
                 np.zeros(0), np.zeros(0))
        est = JS(h, list(est_names), np.array([row[c[v]] for v in est_names.values()], float),
                 np.zeros(0), np.zeros(0))
        w.write("/wip/true_state", ns, ts.serialize_cdr(tru, "sensor_msgs/msg/JointState"))
        w.write("/wip/estimate", ns, ts.serialize_cdr(est, "sensor_msgs/msg/JointState"))
    w.close()
    from_csv, from_bag = analyze.load_csv(str(csv)), analyze.load_bag(str(tmp_path / "bag"), p)
    for (_, f1, c1), (_, f2, c2) in zip(plot.figures(from_csv), plot.figures(from_bag)):
        assert c1 == c2
        for label in (L["alpha_true"], L["alpha_obs"], L["loop_true"], L["loop_obs"],
                      L["stop"], L["reversal"]):
            for a, b in zip(lines(f1, label), lines(f2, label)):
                np.testing.assert_allclose(a.get_xydata(), b.get_xydata(), rtol=1e-9,
                                           atol=1e-8)
    # wip-analyze on the bag: every file named with its caption, the dwell figure included
    assert analyze.main([str(tmp_path / "bag"), "--config", CONFIG, "--no-law", "--widths", "0.05",
                         "--out-dir", str(tmp_path / "figs")]) == 0
    wrote = [ln for ln in capsys.readouterr().out.splitlines() if "wrote" in ln]
    names = [f"bag_{n}.{x}" for n in ("paper", "alpha", "phase", "error", "dwell")
             for x in ("png", "svg")]
    assert [ln.split("wrote ")[1].split(": ")[0] for ln in wrote] == \
        [str(tmp_path / "figs" / n) for n in names]
    assert all(len(ln.split(": ", 1)[1]) > 20 for ln in wrote)
    assert math.isclose(from_bag["t"][-1], from_csv["t"][-1], rel_tol=1e-9)
