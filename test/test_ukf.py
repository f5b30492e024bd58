"""The unscented Kalman filter: better than the raw inversion under datasheet noise, and
statistically consistent across beta' = 0 (stops, sticking, breakaways)."""
import math

import numpy as np
import pytest

from wip_core import params
from wip_core.harness import loop
from wip_core.estimation import UKFObserver, Why, make_observer
from wip_core.sensing.sensors import Reading
from conftest import CONFIG


def load_params(*overrides):
    return params.load(CONFIG, list(overrides))


def score(p, traj):
    """(rms alpha error over accepted estimates, rejected count, normalized errors)."""
    obs = make_observer(p)
    err, z, rejected = [], [], 0
    for s, r, u, _ in traj:
        e = obs.update(r)
        obs.command(u)            # a no-op for the inversion
        if not e.valid:
            rejected += 1
            continue
        err.append(e.alpha - s.alpha)
        if e.covariance is not None:
            z.append((e.alpha - s.alpha) / math.sqrt(e.covariance[0][0]))
    return math.sqrt(np.mean(np.square(err))), rejected, np.array(z)


@pytest.fixture(scope="module")
def datasheet_runs():
    out = {}
    for definition in ("paper", "body"):
        p = load_params("sensors.model=datasheet", f"sensors.accel_definition={definition}")
        out[definition] = (p, loop.truth_driven(p, 200.0))
    return out


@pytest.mark.parametrize("definition", ["paper", "body"])
@pytest.mark.parametrize("use_command", [True, False])
def test_ukf_beats_the_raw_inversion_under_datasheet_noise(datasheet_runs, definition, use_command,
                                                           capsys):
    p, traj = datasheet_runs[definition]
    inv, inv_rej, _ = score(params.validate({**p, "observer.method": "inversion"}), traj)
    ukf, ukf_rej, z = score(params.validate({**p, "observer.method": "ukf",
                                             "observer.ukf.use_command": use_command}), traj)
    with capsys.disabled():
        print(f"\n  datasheet noise, {definition} accelerometer, 200 time units: rms alpha error "
              f"inversion {inv:.3e} rad ({inv_rej} rejected), ukf (command "
              f"{'known' if use_command else 'unknown'}) {ukf:.3e} rad ({ukf_rej} rejected)")
    assert ukf_rej == 0
    assert ukf < 0.2 * inv
    # consistent: the normalized alpha error has about unit variance
    z = z[10:]
    assert 0.3 < np.mean(z ** 2) < 3.0 and np.mean(np.abs(z) < 3.0) > 0.97


@pytest.mark.parametrize("use_command", [True, False])
def test_ukf_stays_consistent_across_beta_dot_zero(use_command):
    """Breakaway at t = 0, a stop, sticking and reversals."""
    p = load_params("sensors.model=datasheet", "initial.beta_dot=0.0", "observer.method=ukf",
                    f"observer.ukf.use_command={str(use_command).lower()}")
    traj = loop.truth_driven(p, 200.0)
    contact = np.array([s.contact for s, *_ in traj])
    assert (contact == 0).sum() >= 5 and (contact == -1).any() and (contact == 1).any()
    obs = make_observer(p)
    z, err = [], []
    for s, r, u, _ in traj:
        e = obs.update(r)
        obs.command(u)            # ignored unless observer.ukf.use_command
        assert e.valid
        z.append((e.alpha - s.alpha) / math.sqrt(e.covariance[0][0]))
        err.append(e.alpha - s.alpha)
    z = np.array(z)
    assert obs.failures == 0
    near = np.zeros(len(traj), dtype=bool)                 # within 3 periods of a mode change
    for k in np.where(np.diff(contact) != 0)[0]:
        near[max(0, k - 2):k + 4] = True
    assert near.sum() >= 10
    zz = z[10:]
    assert np.mean(zz ** 2) < 2.5 and np.mean(np.abs(zz) < 3.5) > 0.95
    if use_command:
        zz = z[near]
        assert 0.2 < np.mean(zz ** 2) < 2.0 and np.mean(np.abs(zz) < 3.0) > 0.9
    else:
        # The torque as a random walk lags the PID's ramp in the start-up transient, where
        # these stops happen: the filter is over-confident there (mean z^2 ~ 6, docs/observer.md).
        assert np.mean(z[near] ** 2) < 10.0
    assert math.sqrt(np.mean(np.square(err[10:]))) < (1e-4 if use_command else 1e-3)


def test_ukf_with_the_inversion_as_measurement(datasheet_runs):
    p, traj = datasheet_runs["paper"]
    inv, _, _ = score(params.validate({**p, "observer.method": "inversion"}), traj)
    ukf, rej, _ = score(params.validate({**p, "observer.method": "ukf",
                                         "observer.ukf.measure": "inversion",
                                         "observer.ukf.use_command": False}), traj)
    assert rej == 0 and ukf < 0.2 * inv


def test_ukf_in_the_loop_keeps_the_pendulum_up_and_fills_the_columns():
    p = load_params("sensors.model=datasheet", "observer.method=ukf")
    res = loop.closed_loop(p, 100.0)
    rows = np.array(res.rows)
    c = {n: i for i, n in enumerate(loop.COLUMNS)}
    assert not res.fallen
    assert np.all(rows[:, c["obs_valid"]] == 1)
    for name in ("alpha_obs", "alpha_dot_obs", "u_obs", "A_est", "beta_obs", "beta_dot_obs",
                 "alpha_std"):
        assert np.all(np.isfinite(rows[:, c[name]])), name
    assert np.sqrt(np.mean((rows[:, c["alpha_obs"]] - rows[:, c["alpha"]]) ** 2)) < 1e-3


def fed(p, traj, n: int) -> UKFObserver:
    """A UKF fed the first n readings of traj and their commands."""
    obs = UKFObserver(p)
    for s, r, u, _ in traj[:n]:
        obs.update(r)
        obs.command(u)
    return obs


def test_a_bad_reading_is_bridged_by_the_forecast():
    p = load_params("sensors.model=paper_relative", "observer.method=ukf")
    traj = loop.truth_driven(p, 3.0)
    obs = fed(p, traj, 10)
    s, r, u, _ = traj[10]
    e = obs.update(Reading(r.t, math.nan, r.accel, r.encoder_angle, r.encoder_velocity))
    assert e.valid and e.status is Why.FORECAST and e.reason == "forecast: non-finite reading"
    assert abs(e.alpha - s.alpha) < 1e-3
    cov = e.covariance
    assert (cov.shape == (5, 5) and np.allclose(cov, cov.T)
            and np.all(np.linalg.eigvalsh(cov) > -1e-15))
    # an old reading is refused outright
    e = obs.update(traj[5][1])
    assert not e.valid and e.status is Why.OUT_OF_ORDER and e.reason == "out of order"


def test_a_failed_correction_restarts_the_filter_at_its_stamp_and_it_recovers():
    """A correction beyond repair restarts the filter from the last estimate, at the failed
    sample's stamp: not at the last estimate's time, which does not advance while estimates
    fail, so that every later forecast started there over a longer gap (a restart at every
    sample for 9 s over DDS)."""
    p = load_params("sensors.model=paper_relative", "observer.method=ukf")
    traj = loop.truth_driven(p, 6.0)
    obs = fed(p, traj, 10)
    correct = obs.correct

    def broken(*args):
        raise np.linalg.LinAlgError("covariance beyond repair")

    obs.correct = broken
    for s, r, u, _ in traj[10:13]:
        e = obs.update(r)
        obs.command(u)
        assert not e.valid and e.status is Why.RESTARTED
        assert obs.t_filter == r.t                     # restarted at the failed sample
    assert obs.health()["filter_restarts"] == 3
    obs.correct = correct
    errors = []
    for s, r, u, _ in traj[13:]:
        e = obs.update(r)
        obs.command(u)
        errors.append(abs(e.alpha - s.alpha) if e.valid else math.inf)
    assert max(errors[-10:]) < 1e-3 and obs.health()["filter_restarts"] == 3


from hypothesis import given, settings, strategies as st  # noqa: E402


UKF_PARAMS = {m: load_params("observer.method=ukf", f"observer.ukf.measure={m}")
              for m in ("raw", "inversion")}


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=64)] * 5),
                min_size=1, max_size=4),
       st.sampled_from(["raw", "inversion"]))
def test_arbitrary_readings_never_escape_the_ukf(readings, measure):
    obs = UKFObserver(UKF_PARAMS[measure])
    for k, (g, a0, a1, b, bd) in enumerate(readings):
        e = obs.update(Reading(0.1 * k, g, (a0, a1), b, bd))
        if e.valid:
            assert all(math.isfinite(v) for v in (e.alpha, e.alpha_dot, e.u, e.A))
        else:
            assert e.reason


def test_a_covariance_a_hair_short_of_definite_is_repaired_not_restarted():
    """Rounding can leave P with an eigenvalue of -1e-16 (the commanded torque's variance is
    VAR_FLOOR): the sigma points are taken from P with its eigenvalues clipped at VAR_FLOOR,
    counted, instead of an exception that restarts the filter."""
    from wip_core.estimation.kalman import VAR_FLOOR
    from wip_core.estimation.ukf import REPAIRED, merwe_points
    params = np.diag([1e-4, 1e-4, VAR_FLOOR, 1e-4, 1e-4])
    params[2, 2] = -1e-16
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(5 * params)
    sig = np.empty((11, 5))
    assert merwe_points(np.zeros(5), params, 5.0, sig) == REPAIRED
    assert np.all(np.isfinite(sig))
    spread = sig[1:6] - sig[0]
    # the points span (n + lambda) P = 5 P with its negative eigenvalue clipped at VAR_FLOOR
    assert np.allclose(spread.T @ spread, np.diag([5e-4, 5e-4, VAR_FLOOR, 5e-4, 5e-4]),
                       rtol=1e-12, atol=1e-20)


def _random_state(rng):
    x = np.array([0.05, -0.2, 0.03, 1.5, 0.4]) + rng.normal(0.0, 0.02, 5)
    A = rng.normal(0.0, 1e-2, (5, 5))
    return x, A @ A.T + 1e-6 * np.eye(5)


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_filter_is_filterpy_s_to_rounding(seed):
    """The compiled sigma points, forecast and correction against filterpy's
    MerweScaledSigmaPoints.sigma_points and unscented_transform, and the textbook correction
    written with them (filterpy's UnscentedKalmanFilter.update), on random states."""
    from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform
    rng = np.random.default_rng(seed)
    p = params.load(CONFIG, ["observer.method=ukf"])
    obs = make_observer(p)
    ref = MerweScaledSigmaPoints(5, alpha=p["observer.ukf.merwe_alpha"], beta=2.0, kappa=0.0)
    x, Pm = _random_state(rng)
    obs.x, obs.P = x.copy(), Pm.copy()
    obs.Q = obs.process_noise(0.01, known=True)
    obs.forecast(0.01)
    sig0 = ref.sigma_points(x, Pm)
    assert np.allclose(obs.sigmas_prev, sig0, rtol=1e-12, atol=1e-15)
    xf, Pf = unscented_transform(obs.propagate(sig0, 0.01), ref.Wm, ref.Wc, obs.Q)
    assert np.allclose(obs.x, xf, rtol=1e-10, atol=1e-14)
    assert np.allclose(obs.P, Pf, rtol=1e-8, atol=1e-16)
    sig = ref.sigma_points(xf, Pf)
    assert np.allclose(obs.sigmas, sig, rtol=1e-8, atol=1e-14)
    z = np.array([-0.2, 9.8, 0.1, 1.5]) + rng.normal(0.0, 1e-3, 4)
    R = np.diag(rng.uniform(1e-6, 1e-4, 4))
    obs.nz = 4
    obs.rate_channel = False
    zp, loop, H = obs.predicted_measurement(z, R)
    Href = np.empty_like(H)
    obs.measure_raw(sig, Href)
    zp_ref, S_ref = unscented_transform(Href, ref.Wm, ref.Wc, R)
    assert np.allclose(zp, zp_ref, rtol=1e-10, atol=1e-14)
    assert np.allclose(loop, S_ref, rtol=1e-8, atol=1e-16)
    keep = [0, 1, 3]
    Z = Href[:, keep]
    zk, Sk = unscented_transform(Z, ref.Wm, ref.Wc, R[np.ix_(keep, keep)])
    Pxz = ((sig - xf) * ref.Wc[:, None]).T @ (Z - zk)
    K = Pxz @ np.linalg.inv(Sk)
    x_ref = xf + K @ (z[keep] - zk)
    P_ref = Pf - K @ Sk @ K.T
    obs.correct(z, R, keep, H)
    assert np.allclose(obs.x, x_ref, rtol=1e-8, atol=1e-12)
    assert np.allclose(obs.P, P_ref, rtol=1e-6, atol=1e-14)
