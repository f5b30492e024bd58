"""Encoder slip: the UKF's encoder-innovation test finds injected slip, keeps its
stated false-alarm rate without slip, and leaving the encoder out while flagged lowers the
estimate error; wip-simulate writes the flag and wip-plot shades it."""
import csv
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binom, chi2

from wip_core import params
from wip_core.harness import loop
from wip_core.estimation import Why, make_observer
from wip_core.sensing.slip import SlipDetector
from conftest import CONFIG

# ten slips of 2 time units, each starting between two samples (dt = 0.1)
INTERVALS = [v for k in range(10) for v in (10.0 + 20.0 * k + 0.05, 12.05 + 20.0 * k)]


def load_params(*overrides):
    return params.load(CONFIG, ["sensors.model=datasheet", "observer.method=ukf", *overrides])


def run(p, traj):
    obs = make_observer(p)
    est = []
    for s, r, u, _ in traj:
        est.append(obs.update(r))
        obs.command(u)
    return obs, est


def detection(traj, est, intervals):
    """(detected count, delays from slip start to the first flag within the interval)."""
    t = np.array([x[0].t for x in traj])
    flag = np.array([e.slip for e in est])
    delays = []
    for a, b in zip(intervals[::2], intervals[1::2]):
        hit = np.where(flag & (t >= a) & (t < b))[0]
        if len(hit):
            delays.append(t[hit[0]] - a)
    return len(delays), np.array(delays)


@pytest.fixture(scope="module")
def slip_runs():
    out = {}
    for ratio in (0.5, 0.1):
        p = load_params(f"sensors.encoder.slip_ratio={ratio}",
                        f"sensors.encoder.slip_intervals={INTERVALS}")
        traj = loop.truth_driven(p, 205.0)
        out[ratio] = (p, traj, {det: run(params.validate({**p, "slip.detect": det}), traj)
                                for det in (True, False)})
    return out


@pytest.mark.parametrize("ratio", [0.5, 0.1])
def test_injected_slip_is_found_at_once(slip_runs, ratio, capsys):
    p, traj, res = slip_runs[ratio]
    obs, est = res[True]
    n, delays = detection(traj, est, INTERVALS)
    inj = np.array([x[3] for x in traj])
    flag = np.array([e.slip for e in est])
    covered = flag[inj].mean()
    with capsys.disabled():
        print(f"\n  slip ratio {ratio}: detected {n}/10 intervals, delay mean {delays.mean():.3f} "
              f"max {delays.max():.3f} time units (first sample after the start is 0.05 later), "
              f"{covered:.0%} of slipping samples flagged; alarms {obs.slip.alarms}, "
              f"flagged {obs.slip.flagged} in {obs.slip.episodes} episodes")
    assert n == 10
    assert delays.max() <= 0.05 + 1e-9          # the first sample after the slip starts
    assert covered > 0.8
    # every flagged estimate says why
    assert all(e.status is Why.SLIP and e.reason.startswith("encoder slip") for e in est if e.slip)
    # no alarm far from a slip (more than 1 time unit after its end)
    t = np.array([x[0].t for x in traj])
    far = np.ones(len(t), dtype=bool)
    for a, b in zip(INTERVALS[::2], INTERVALS[1::2]):
        far &= ~((t >= a) & (t < b + 1.0))
    assert flag[far].sum() <= 3


@pytest.mark.parametrize("ratio", [0.5, 0.1])
def test_distrusting_the_encoder_lowers_the_error_during_slip(slip_runs, ratio, capsys):
    p, traj, res = slip_runs[ratio]
    inj = np.array([x[3] for x in traj])
    a_true = np.array([x[0].alpha for x in traj])
    bd_true = np.array([x[0].beta_dot for x in traj])
    out = {}
    for det, (obs, est) in res.items():
        a = np.array([e.alpha for e in est])
        bd = np.array([e.beta_dot for e in est])
        out[det] = (math.sqrt(np.mean((a - a_true)[inj] ** 2)),
                    math.sqrt(np.mean((bd - bd_true)[inj] ** 2)))
    with capsys.disabled():
        print(f"\n  slip ratio {ratio}, rms during slip: alpha {out[True][0]:.2e} (test on) vs "
              f"{out[False][0]:.2e} (off) rad; beta' {out[True][1]:.2e} vs {out[False][1]:.2e}")
    assert out[True][0] < 0.3 * out[False][0]
    assert out[True][1] < 0.3 * out[False][1]
    assert not any(e.slip for e in res[False][1])


def test_false_alarms_without_slip_within_the_stated_rate(capsys):
    """1000 time units (10 000 tests) without slip at the default rate 1e-3 and at 1e-2.

    Under H0 the alarm count is Binomial(n, rate) (at most, if the filter is conservative);
    the test fails when it exceeds the binomial 99.9 % quantile, i.e. a correct detector
    fails this test with probability < 1e-3 per rate."""
    p = load_params()
    traj = loop.truth_driven(p, 1000.0)
    for rate in (1e-3, 1e-2):
        obs, est = run(params.validate({**p, "slip.false_alarm_rate": rate}), traj)
        n, k = obs.slip.tested, obs.slip.alarms
        bound = binom.ppf(0.999, n, rate)
        # 95 % upper (Poisson)
        hi = 1.0 if k == n else float(chi2.ppf(0.975, 2 * (k + 1)) / (2 * n))
        with capsys.disabled():
            print(f"\n  no slip, stated rate {rate:g}: {k} alarms in {n} tests = {k / n:.2e} "
                  f"(95 % upper confidence bound {hi:.2e}; test bound {bound:.0f} alarms); "
                  f"flagged samples {obs.slip.flagged}")
        assert n >= 9990
        assert k <= bound
        assert obs.slip.flagged <= k * (1 + p["slip.hold"])


def test_detector_is_calibrated_on_chi_square_innovations():
    """The test itself on ideal innovations: rate and window quantiles, hold, counters."""
    rng = np.random.default_rng(1)
    S2 = np.array([[2.0, 0.3], [0.3, 0.5]])
    L = np.linalg.cholesky(S2)
    for window in (1, 4):
        p = {"slip.detect": True, "slip.false_alarm_rate": 0.01, "slip.window": window,
             "slip.hold": 0, "slip.max_flagged": 0}
        d = SlipDetector(p, 2)
        assert d.threshold == pytest.approx(chi2.isf(0.01, 2 * window))
        n = 40000
        for y in rng.standard_normal((n, 2)) @ L.T:
            d.test(y, S2)
        assert d.tested == n
        se = 5 * math.sqrt(0.01 * 0.99 / n)
        if window == 1:
            assert abs(d.alarms / n - 0.01) < se
        else:
            # each windowed sum exceeds with probability 0.01, but an alarm needs the sums
            # before it not to have fired: the rate is at most 0.01 (measured ~0.005)
            assert 0.002 < d.alarms / n < 0.01 + se
    d = SlipDetector({"slip.detect": True, "slip.false_alarm_rate": 1e-3, "slip.window": 1,
                      "slip.hold": 2, "slip.max_flagged": 0}, 1)
    flags = [d.test([y], [[1.0]]).flag for y in (0.1, 10.0, 0.1, 0.1, 0.1, 0.1)]
    assert flags == [False, True, True, True, False, False]
    assert (d.alarms, d.flagged, d.episodes) == (1, 3, 1)
    assert not d.test([math.nan], [[1.0]]).flag and d.skipped == 1
    diag = d.diagnostics()
    assert diag["slip_alarms"] == "1" and diag["slip_samples_flagged"] == "3"
    # a run of alarms is cut after max_flagged samples: one resync, then flagged again
    d = SlipDetector({"slip.detect": True, "slip.false_alarm_rate": 1e-3, "slip.window": 1,
                      "slip.hold": 0, "slip.max_flagged": 3}, 1)
    out = [d.test([10.0], [[1.0]]) for _ in range(5)]
    assert [o.flag for o in out] == [True, True, True, False, True]
    assert out[3].resync and "resync" in out[3].reason and d.resyncs == 1


def test_slip_parameters_are_checked():
    for bad, name in (("slip.false_alarm_rate=0", "slip.false_alarm_rate"),
                      ("slip.false_alarm_rate=0.9", "slip.false_alarm_rate"),
                      ("slip.window=0", "slip.window"), ("slip.hold=-1", "slip.hold"),
                      ("slip.detect=1", "slip.detect")):
        with pytest.raises(params.ParameterError) as e:
            params.load(CONFIG, [bad])
        assert e.value.name == name


def test_paper_sensors_rate_channel_slip_is_found():
    """The paper's sensor model measures the rate too: a 2-dof test (angle and rate)."""
    p = params.load(CONFIG, ["observer.method=ukf", "sensors.encoder.slip_ratio=0.5",
                             "sensors.encoder.slip_intervals=[10.05, 12.05, 30.05, 32.05]"])
    traj = loop.truth_driven(p, 40.0)
    obs, est = run(p, traj)
    assert obs.slip.dof == 2
    n, delays = detection(traj, est, [10.05, 12.05, 30.05, 32.05])
    assert n == 2 and delays.max() <= 0.05 + 1e-9


BIN = os.path.dirname(sys.executable)


def test_wip_simulate_writes_the_flag_and_wip_plot_shades_it(tmp_path):
    out = tmp_path / "s.csv"
    r = subprocess.run([os.path.join(BIN, "wip-simulate"), "--config", CONFIG, "--duration", "40",
                        "--set", "observer.method=ukf", "--set", "sensors.model=datasheet",
                        "--set", "sensors.encoder.slip_ratio=0.5",
                        "--set", "sensors.encoder.slip_intervals=[10.05, 14.05]",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "slip: flagged" in r.stdout
    with open(out) as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert tuple(head) == loop.COLUMNS
    assert head[-3:] == ["slip", "slip_statistic", "slip_injected"]
    assert head.index("slip") > head.index("encoder_velocity")
    data = np.array(rows[1:], dtype=float)
    c = {n: i for i, n in enumerate(head)}
    t, flag, inj = data[:, c["t"]], data[:, c["slip"]], data[:, c["slip_injected"]]
    assert inj[(t > 10.05) & (t < 14.05)].all() and not inj[t > 14.1].any()
    assert flag[(t > 10.05) & (t < 14.05)].mean() > 0.8
    assert not flag[t < 10.0].any()
    png_dir = tmp_path / "fig"
    r = subprocess.run([os.path.join(BIN, "wip-plot"), str(out), "--out-dir", str(png_dir)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # the shaded interval: orange-tinted pixels exist only when slip is shaded
    import matplotlib.image as mpimg
    img = mpimg.imread(png_dir / "s_alpha.png")[..., :3]
    tint = ((img[..., 0] > 0.95) & (img[..., 1] > 0.80) & (img[..., 1] < 0.95)
            & (img[..., 2] < 0.85))
    assert tint.sum() > 5000      # the 4 of 40 time units shaded: ~2e4 pixels
