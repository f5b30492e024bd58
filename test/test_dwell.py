"""Dwell statistics (wip_core.analysis.dwell): recover known visit-length distributions."""
import math

import numpy as np
import pytest

from wip_core.analysis import dwell


def test_visit_lengths_exact_and_censoring():
    m = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 0, 1, 1, 0, 1, 1], dtype=bool)
    assert dwell.visit_lengths(m, drop_censored=False).tolist() == [2, 3, 1, 2, 2]
    # The first run touches the start and the last the end: their lengths are unknown.
    assert dwell.visit_lengths(m).tolist() == [3, 1, 2]
    assert dwell.visit_lengths(np.zeros(5, bool)).tolist() == []
    assert dwell.visit_lengths(np.ones(5, bool)).tolist() == []
    assert dwell.visit_lengths(np.ones(5, bool), drop_censored=False).tolist() == [5]


def _series_with_geometric_visits(rng, p, n_visits, w=0.01):
    """beta' series: gaps outside the layer, then geometric(p) runs inside it."""
    parts = [np.full(3, 1.0)]
    lengths = rng.geometric(p, n_visits)
    for n in lengths:
        parts.append(rng.uniform(-0.9 * w, 0.9 * w, n))
        parts.append(rng.choice([-1, 1]) * rng.uniform(1.5 * w, 1.0, rng.integers(1, 6)))
    return np.concatenate(parts), lengths


def test_geometric_half_gives_two_dt():
    rng = np.random.default_rng(5)
    dt = 0.1
    series, truth = _series_with_geometric_visits(rng, 0.5, 20000)
    lengths = dwell.visit_lengths(np.abs(series) < 0.01)
    st = dwell.summarize(lengths, dt)
    assert lengths.tolist() == truth.tolist()      # every visit found, nothing extra
    assert st.n_visits == 20000
    assert st.ci_samples[0] <= 2.0 <= st.ci_samples[1]
    assert abs(st.mean_samples - 2.0) < 0.05
    assert st.agrees is True
    assert math.isclose(st.paper_time, 0.2)
    assert abs(st.mean_time - 0.2) < 0.005
    n, pmf = dwell.length_pmf(lengths, 6)
    np.testing.assert_allclose(pmf, dwell.geometric_pmf(n, 0.5), atol=0.015)
    assert st.verdict().startswith("AGREES")


def test_iid_bernoulli_half_samples_give_geometric_half_runs():
    """The paper's mechanism itself: each sample in the layer with chance 1/2, independently."""
    rng = np.random.default_rng(11)
    beta_dot = np.where(rng.random(400000) < 0.5, 0.0, 1.0)
    lengths = dwell.visit_lengths(np.abs(beta_dot) < 0.5)
    st = dwell.summarize(lengths, 0.05)
    assert abs(st.mean_samples - 2.0) < 0.03
    assert st.agrees is True
    n, pmf = dwell.length_pmf(lengths, 5)
    np.testing.assert_allclose(pmf, [0.5, 0.25, 0.125, 0.0625, 0.03125], atol=0.01)


def test_other_exit_chance_is_detected_as_disagreeing():
    rng = np.random.default_rng(7)
    series, _ = _series_with_geometric_visits(rng, 1.0 / 3.0, 20000)
    st = dwell.summarize(dwell.visit_lengths(np.abs(series) < 0.01), 0.1)
    assert abs(st.mean_samples - 3.0) < 0.08
    assert st.agrees is False
    assert st.verdict().startswith("DISAGREES")


def test_cluster_ratio_estimator_and_coverage():
    rng = np.random.default_rng(3)
    covered = 0
    for rep in range(200):
        counts = rng.poisson(4, 60)
        sums = np.array([rng.geometric(0.5, c).sum() for c in counts])
        st = dwell.summarize_clusters(sums, counts, 0.1)
        assert st.method == "cluster" and st.n_clusters == 60
        covered += st.ci_samples[0] <= 2.0 <= st.ci_samples[1]
    # 95 % intervals: the binomial(200, 0.95) 0.1 % quantile is about 180.
    assert covered >= 180
    st = dwell.summarize_clusters([6, 0, 4], [3, 0, 2], 0.1)
    assert st.mean_samples == 2.0 and st.n_visits == 5


def test_no_visits_cannot_be_tested():
    st = dwell.summarize([], 0.1)
    assert st.agrees is None and "cannot test" in st.verdict()
    st = dwell.summarize_clusters([0, 0], [0, 0], 0.1)
    assert st.agrees is None
    with pytest.raises(ValueError, match="dt"):
        dwell.summarize([1, 2], 0.0)


# --- wip-analyze on a CSV and on a bag ------------------------------------------------------

def _write_csv(path, t, beta_dot, beta_dot_obs):
    from wip_core.harness.loop import COLUMNS
    with open(path, "w") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for i in range(t.size):
            row = {c: 0.0 for c in COLUMNS}
            row.update(t=t[i], beta_dot=beta_dot[i], beta=0.1 * i, alpha=0.01, alpha_obs=0.011,
                       beta_dot_obs=beta_dot_obs[i], encoder_velocity=beta_dot_obs[i])
            fh.write(",".join(repr(float(row[c])) for c in COLUMNS) + "\n")


def test_analyze_csv_recovers_geometric_half(tmp_path, capsys):
    from wip_tools import analyze
    rng = np.random.default_rng(1)
    series, truth = _series_with_geometric_visits(rng, 0.5, 3000)
    t = 0.05 * np.arange(series.size)
    obs = np.where(np.abs(series) < 0.01, 1.0, series)          # never in the layer
    csv = tmp_path / "run.csv"
    _write_csv(csv, t, series, obs)
    assert analyze.main([str(csv), "--widths", "0.01", "--out-dir", str(tmp_path),
                         "--json", str(tmp_path / "t.json")]) == 0
    out = capsys.readouterr().out
    assert "dt = 0.05" in out and "2 dt = 0.1" in out
    import json
    rows = {r["source"]: r for r in json.load(open(tmp_path / "t.json"))["rows"]}
    assert rows["true"]["visits"] == truth.size
    assert rows["true"]["lengths"] == truth.tolist()
    assert rows["true"]["agrees"] is True and abs(rows["true"]["mean_time"] - 0.1) < 0.01
    assert rows["observed"]["visits"] == 0 and rows["observed"]["agrees"] is None
    for f in ("run_alpha.png", "run_phase.png", "run_dwell.png"):
        assert (tmp_path / f).stat().st_size > 1000


def test_analyze_reads_a_bag_of_the_node_suite(tmp_path, capsys):
    """/wip/true_state and /wip/estimate as the nodes publish them (named arrays, SI stamps)."""
    from rosbags.typesys.stores.ros2_jazzy import (builtin_interfaces__msg__Time as Time,
                                                   sensor_msgs__msg__JointState as JS,
                                                   std_msgs__msg__Header as Header)
    from wip_core import params
    from wip_tools import analyze
    from wip_tools.bagio import typestore
    from wip_tools.bagwrite import CrashSafeWriter
    from conftest import CONFIG
    p = params.load(CONFIG)
    T = math.sqrt(p["wheel_radius"] / p["rho"] / p["g"])
    ts = typestore()
    bd = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.001, -0.002, 0.0, 1.0, 1.0])
    w = CrashSafeWriter(tmp_path / "bag", "sqlite3")
    w.add_topic("/wip/true_state", "sensor_msgs/msg/JointState")
    w.add_topic("/wip/estimate", "sensor_msgs/msg/JointState")
    for i, b in enumerate(bd):
        ns = int(round(i * p["dt"] * T * 1e9))
        h = Header(Time(ns // 10**9, ns % 10**9), "")
        tru = JS(h, ["A", "alpha", "alpha_dot", "beta", "beta_dot"],
                 np.array([0.2, 0.01, 0.0, 0.1 * i, b]), np.zeros(0), np.zeros(0))
        est = JS(h, ["alpha", "alpha_dot", "A", "u", "beta", "beta_dot", "valid"],
                 np.array([0.012, 0.0, 0.2, 0.0, 0.1 * i, b + 0.5, 1.0]), np.zeros(0), np.zeros(0))
        w.write("/wip/true_state", ns, ts.serialize_cdr(tru, "sensor_msgs/msg/JointState"))
        if i != 4:       # one sample without an estimate
            w.write("/wip/estimate", ns, ts.serialize_cdr(est, "sensor_msgs/msg/JointState"))
    w.close()
    assert analyze.main([str(tmp_path / "bag"), "--config", CONFIG, "--widths", "0.01",
                         "--no-plots", "--json", str(tmp_path / "t.json")]) == 0
    import json
    res = json.load(open(tmp_path / "t.json"))
    assert abs(res["dt"] - p["dt"]) < 1e-9
    rows = {r["source"]: r for r in res["rows"]}
    assert rows["true"]["lengths"] == [2, 1, 3]
    assert rows["observed"]["lengths"] == []      # observed beta' = beta' + 0.5
    assert analyze.main([str(tmp_path / "nothing.csv")]) == 2
