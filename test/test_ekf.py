"""The extended Kalman filter baseline: as good as the UKF on hard ground; on soft ground its
linearization breaks at beta' = 0, yet (measured) its alpha is not worse there."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wip_core import params
from wip_core.harness import loop, simulate
from wip_core.estimation import EKFObserver, make_observer
from wip_core.sensing.sensors import Reading
from conftest import CONFIG


def load_params(*overrides):
    return params.load(CONFIG, ["sensors.model=datasheet", "initial.beta_dot=0.0", *overrides])


def score(p, traj):
    obs = make_observer(p)
    err, z = [], []
    for s, r, u, _ in traj:
        e = obs.update(r)
        obs.command(u)
        assert e.valid
        err.append(e.alpha - s.alpha)
        z.append((e.alpha - s.alpha) / math.sqrt(e.covariance[0][0]))
    return np.array(err), np.array(z), obs


def test_ekf_on_hard_ground_matches_the_ukf(capsys):
    p = load_params("model=hard_horizontal")
    traj = loop.truth_driven(p, 150.0)
    res = {m: score(params.validate({**p, "observer.method": m}), traj) for m in ("ekf", "ukf")}
    rms = {m: math.sqrt(np.mean(r[0][10:] ** 2)) for m, r in res.items()}
    with capsys.disabled():
        print(f"\n  hard ground, datasheet: rms alpha error EKF {rms['ekf']:.3e}, "
              f"UKF {rms['ukf']:.3e} rad")
    assert isinstance(res["ekf"][2], EKFObserver) and res["ekf"][2].failures == 0
    assert rms["ekf"] < 1e-4 and abs(rms["ekf"] / rms["ukf"] - 1.0) < 0.2
    z = res["ekf"][1][10:]
    assert 0.3 < np.mean(z ** 2) < 3.0


def test_ekf_near_beta_dot_zero_on_soft_ground_measured(capsys):
    """The paper says an EKF is unsuitable near beta' = 0 on soft ground. Measured here it is
    not worse than the UKF: a coarse encoder (64 counts per turn), the run that breaks away
    at t = 0, stops, sticks and reverses, samples with |beta'| < 0.05 after the start-up.
    The gyro and the accelerometer pin alpha at every sample, and what the linearization gets
    wrong (below) lives in the wheel states. This pins the finding (docs/slip.md): if the EKF
    became much worse here, or much better, the documented table would be stale."""
    p = load_params("sensors.encoder.cpr=64")
    traj = loop.truth_driven(p, 200.0)
    bd = np.array([s.beta_dot for s, *_ in traj])
    contact = np.array([s.contact for s, *_ in traj])
    assert (contact == 0).sum() >= 5 and (contact == -1).any() and (contact == 1).any()
    near = np.abs(bd) < 0.05
    near[:11] = False
    assert near.sum() >= 10
    res = {m: score(params.validate({**p, "observer.method": m}), traj) for m in ("ekf", "ukf")}
    r_near = {m: math.sqrt(np.mean(r[0][near] ** 2)) for m, r in res.items()}
    r_all = {m: math.sqrt(np.mean(r[0][11:] ** 2)) for m, r in res.items()}
    with capsys.disabled():
        print(f"\n  soft ground, 64-count encoder, |beta'| < 0.05 ({near.sum()} samples): "
              f"rms alpha error EKF {r_near['ekf']:.3e}, UKF {r_near['ukf']:.3e} rad; "
              f"whole run EKF {r_all['ekf']:.3e}, UKF {r_all['ukf']:.3e}")
    assert r_near["ekf"] < 2.0 * r_near["ukf"]
    assert abs(r_all["ekf"] / r_all["ukf"] - 1.0) < 0.2


def test_ekf_linearization_breaks_at_beta_dot_zero_on_soft_ground():
    """What the paper's remark is about: at beta' = 0 the measurement Jacobian's beta' column
    differences across the friction jump (size ~ nu / step), and a stuck mean's forecast
    Jacobian has d beta'_next / d beta' = 0; on hard ground both are ordinary."""
    out = {}
    for model in ("paper", "hard_horizontal"):
        p = load_params(f"model={model}", "observer.method=ekf")
        obs = EKFObserver(p)
        obs.x = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
        z, R = np.zeros(4), np.eye(4)
        zp, S_, (zp, J) = obs.predicted_measurement(z, R)
        obs.Q = obs.process_noise(p["dt"], known=True)
        obs.forecast(p["dt"])
        rate_row = obs._inc[2]                       # F[beta', :] of that forecast
        out[model] = (abs(J[2, 4]), rate_row[4])
    jump, stuck = out["paper"]
    smooth, rolling = out["hard_horizontal"]
    assert jump > 1e3 * max(smooth, 1.0)
    assert stuck == 0.0 and rolling == pytest.approx(1.0, abs=0.05)


def test_ekf_in_the_loop_and_from_wip_simulate(tmp_path):
    p = params.load(CONFIG, ["sensors.model=datasheet", "observer.method=ekf"])
    res = loop.closed_loop(p, 60.0)
    rows = np.array(res.rows)
    c = {n: i for i, n in enumerate(loop.COLUMNS)}
    assert not res.fallen and np.all(rows[:, c["obs_valid"]] == 1)
    assert np.sqrt(np.mean((rows[10:, c["alpha_obs"]] - rows[10:, c["alpha"]]) ** 2)) < 1e-3
    assert simulate.main(["--config", CONFIG, "--duration", "5", "--set", "observer.method=ekf",
                          "--out", str(tmp_path / "e.csv")]) == 0


EKF_PARAMS = params.load(CONFIG, ["observer.method=ekf"])


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=64)] * 5),
                min_size=1, max_size=4))
def test_arbitrary_readings_never_escape_the_ekf(readings):
    obs = EKFObserver(EKF_PARAMS)
    for k, (g, a0, a1, b, bd) in enumerate(readings):
        e = obs.update(Reading(0.1 * k, g, (a0, a1), b, bd))
        if e.valid:
            assert all(math.isfinite(v) for v in (e.alpha, e.alpha_dot, e.u, e.A))
        else:
            assert e.reason
