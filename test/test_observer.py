"""The observer of section 3: the corrected inversion, derived here with sympy, checked along
closed-loop runs; the paper's printed corollary and small-angle formulas shown to fail."""
import math
import random

import numpy as np
import pytest
import sympy as sp
from hypothesis import example, given, settings, strategies as st

from wip_core import estimation
from wip_core import params
from wip_core.harness import loop
from wip_core.estimation import inversion_algebra
from wip_core.estimation.inversion import InversionObserver
from wip_core.estimation import small_angle
from wip_core.sensing.sensors import Reading, accel_reading
from conftest import CONFIG

C = {name: i for i, name in enumerate(loop.COLUMNS)}
ZETA, RHO, NU, GAMMA = 10.0, 0.2, 0.05, 1.0
D_STAR = (1 + RHO ** 2) / (1 + (ZETA + 2) * RHO ** 2 / ZETA)   # docs/observer.md


def load_params(*overrides):
    return params.load(CONFIG, list(overrides))


def run(p, duration):
    obs = estimation.make_observer(p)
    res = loop.closed_loop(p, duration, observer=obs)
    return np.array(res.rows), obs, res


# -- sympy: the kinematics and the trigonometric equation from the model --------------------

def test_inverted_kinematics_has_cos_z_not_sin_z():
    al, z, bdd, add, r, l, g = sp.symbols("alpha z beta_dd alpha_dd r l g")
    xdd = bdd * r * sp.cos(z) + add * l * sp.sin(al)          # the paper's (x'', y'')
    ydd = bdd * r * sp.sin(z) + add * l * sp.cos(al) + g
    corrected = -xdd * sp.sin(z) + ydd * sp.cos(z) - g * sp.cos(z)
    printed = -xdd * sp.sin(z) + ydd * sp.cos(z) - g * sp.sin(z)
    target = add * l * sp.cos(al + z)
    assert sp.simplify(sp.expand_trig(corrected - target)) == 0
    assert sp.simplify(sp.expand_trig(printed - target)) != 0
    # and the beta'' line of the paper is right
    assert sp.simplify(sp.expand_trig(xdd * sp.cos(al) - (ydd - g) * sp.sin(al)
                                      - bdd * r * sp.cos(al + z))) == 0


def derived_equation(with_beta_dot_sq):
    """Eliminate u from the section-2 equations with the paper's accelerometer, z = 0, nu = 0."""
    al, a1, a2, b1, b2, u, ze, rh, ga = sp.symbols("alpha a1 a2 b1 b2 u zeta rho gamma")
    add = (a2 - ga) / sp.cos(al)                   # from a2 = alpha'' cos(alpha) + gamma
    bdd = b2 - add * sp.sin(al) / rh               # from b2 = beta'' + alpha'' sin(alpha)/rho
    e1 = add - (ga * sp.sin(al) - (sp.cos(al) * bdd + sp.sin(al) * b1 ** 2 * with_beta_dot_sq) * rh
                - 2 * rh * u / ze)
    f = -(add * sp.cos(al) - a1 ** 2 * sp.sin(al)) * ze + 2 * u / rh
    e2 = (ze + 2) * rh * bdd - f
    u_sol = sp.solve(e1, u)[0]
    eq = sp.simplify(e2.subs(u, u_sol))
    syms = (al, a1, a2, b1, b2, ze, rh, ga)
    return sp.lambdify(syms, eq, "math"), syms


def notes_equation(al, a1, a2, b1, b2, ze, rh, ga, with_beta_dot_sq):
    """The notes' corrected equation; the notes set gamma = 1, here the leading 1 is gamma."""
    d = a2 - ga
    c, s = math.cos(al), math.sin(al)
    lhs = s * c * (ga + rh ** 2 * a1 ** 2 - with_beta_dot_sq * rh * b1 ** 2)
    return lhs - (d * (1 + rh ** 2 * c) + (b2 * rh * c - d * s) * (c + (ze + 2) * rh ** 2 / ze))


@pytest.mark.parametrize("with_b1", [0, 1])
def test_sympy_elimination_gives_the_notes_corrected_equation(with_b1):
    eq, _ = derived_equation(with_b1)
    rnd = random.Random(1)
    ratios = []
    for k in range(40):
        ga = 1.0 if k < 20 else rnd.uniform(0.5, 2)      # the notes' units first, then any gamma
        v = (rnd.uniform(-0.6, 0.6), rnd.uniform(-1, 1), rnd.uniform(0.5, 1.5), rnd.uniform(-1, 1),
             rnd.uniform(-1, 1), rnd.uniform(1, 20), rnd.uniform(0.05, 1), ga)
        ratios.append(eq(*v) * math.cos(v[0]) / notes_equation(*v, with_b1) * v[6] ** 2 / v[5])
    # derived * cos(alpha) * rho^2 / zeta == -(notes) for every reading: the same equation
    assert np.allclose(ratios, -1.0, rtol=1e-9, atol=0)


def test_implemented_residual_is_the_same_equation():
    """The observer's cross-product residual vanishes where the notes' equation does."""
    eq, _ = derived_equation(0)
    p = load_params("model=hard_horizontal", "sensors.accel_definition=paper")
    obs = InversionObserver(p)
    rnd = random.Random(2)
    for _ in range(20):
        a1, a2, b1, b2 = (rnd.uniform(-1, 1), rnd.uniform(0.5, 1.5), rnd.uniform(-1, 1),
                          rnd.uniform(-1, 1))
        obs.load(Reading(0.0, a1, (a2, b2), 0.0, b1))
        st_, root = inversion_algebra.nearest_root(0, 1, 0.0, obs.par)
        if st_ != inversion_algebra.OK:
            continue
        assert abs(notes_equation(root, a1, a2, b1, b2, ZETA, RHO, GAMMA, 0)) < 1e-12
        assert abs(eq(root, a1, a2, b1, b2, ZETA, RHO, GAMMA)) < 1e-12


def test_sympy_body_accelerometer_is_specific_force_at_the_mount_point():
    """sensors.accel_reading('body') = (P'' - gravity) in the pendulum frame, P = C + d e_b."""
    t = sp.symbols("t")
    rh, ga, d, z0, amp, k = sp.symbols("rho gamma d z0 amp k")
    al = sp.Function("alpha")(t)
    be = sp.Function("beta")(t)

    def zf(b):
        return z0 + amp * sp.sin(k * b)

    # wheel centre: dC/dbeta = rho (cos z, sin z); its acceleration by the chain rule
    bd, bdd = be.diff(t), be.diff(t, 2)
    zz = zf(be)
    zb = sp.diff(zf(sp.Symbol("b")), sp.Symbol("b")).subs(sp.Symbol("b"), be)
    cdd = sp.Matrix([rh * bdd * sp.cos(zz) - rh * bd ** 2 * zb * sp.sin(zz),
                     rh * bdd * sp.sin(zz) + rh * bd ** 2 * zb * sp.cos(zz)])
    pdd = cdd + (d * sp.Matrix([sp.sin(al), sp.cos(al)])).diff(t, 2)
    force = pdd + sp.Matrix([0, ga])
    eb = sp.Matrix([sp.sin(al), sp.cos(al)])
    en = sp.Matrix([sp.cos(al), -sp.sin(al)])
    comp = [force.dot(eb) / ga, force.dot(en) / ga]
    A, Ad, Add, B, Bd, Bdd = sp.symbols("A Ad Add B Bd Bdd")
    subs = {al.diff(t, 2): Add, be.diff(t, 2): Bdd, al.diff(t): Ad, be.diff(t): Bd}
    comp = [c.subs(subs).subs({al: A, be: B}) for c in comp]
    fn = sp.lambdify((A, Ad, Add, B, Bd, Bdd, rh, ga, d, z0, amp, k), comp, "math")
    rnd = random.Random(3)
    for _ in range(30):
        v = [rnd.uniform(-1, 1) for _ in range(6)]
        r_, g_, d_ = rnd.uniform(0.1, 1), rnd.uniform(0.5, 2), rnd.uniform(0, 1.5)
        z0_, a_, k_ = rnd.uniform(-0.2, 0.2), rnd.uniform(-0.1, 0.1), rnd.uniform(0, 2)
        z = z0_ + a_ * math.sin(k_ * v[3])
        zb = a_ * k_ * math.cos(k_ * v[3])
        got = accel_reading(1, v[0], v[1], v[4], v[2], v[5], z, zb, r_, g_, d_)
        want = fn(*v, r_, g_, d_, z0_, a_, k_)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


# -- the paper's printed corollary ------------------------------------------------------------

def test_printed_corollary_does_not_recover_alpha():
    p = load_params("model=hard_horizontal", "observer.method=inversion", "sensors.model=ideal")
    rows, _, _ = run(p, 50.0)
    xs = np.linspace(-1.5, 1.5, 6001)
    for i in (0, 10, 100, 400):
        r = rows[i]
        args = (r[C["gyro"]], r[C["accel_0"]], r[C["encoder_velocity"]], r[C["accel_1"]],
                ZETA, RHO, GAMMA)
        g = np.array([inversion_algebra.printed_corollary_residual(x, *args) for x in xs])
        # Fed the paper's own readings the printed equation has no root near upright at all
        # (its value at the true alpha is about -2 zeta (1 + rho^2) a2 ~ 21), ...
        assert np.all(g > 1.0)
        assert inversion_algebra.printed_corollary_residual(r[C["alpha"]], *args) > 20.0
        # ... while the corrected inversion recovered this sample exactly.
        assert abs(r[C["alpha_obs"]] - r[C["alpha"]]) < 1e-12


def test_printed_corollary_fails_even_with_gravity_removed_from_a2():
    p = load_params("model=hard_horizontal", "observer.method=inversion", "sensors.model=ideal")
    rows, _, _ = run(p, 50.0)
    errs = []
    for i in (5, 50, 200):
        r = rows[i]
        args = (r[C["gyro"]], r[C["accel_0"]] - GAMMA, r[C["encoder_velocity"]], r[C["accel_1"]],
                ZETA, RHO, GAMMA)
        xs = np.linspace(-1.5, 1.5, 30001)
        g = np.array([inversion_algebra.printed_corollary_residual(x, *args) for x in xs])
        k = np.where(np.sign(g[:-1]) != np.sign(g[1:]))[0]
        roots = xs[k]
        errs.append(np.min(np.abs(roots - r[C["alpha"]])) if len(roots) else np.inf)
    assert min(errs) > 1e-3


# -- noise-free round trip along closed-loop runs -------------------------------------------------

GROUNDS = {
    "hard": ("model=hard_horizontal",),
    "soft": (),                                          # the paper's run, wheel always rolling
    "soft_stick": ("initial.beta_dot=0.0",),             # breakaway at t = 0, a stop, a reversal
}


@pytest.mark.parametrize("ground", sorted(GROUNDS))
@pytest.mark.parametrize("definition", ["paper", "body"])
def test_noise_free_round_trip(definition, ground):
    extra = [f"sensors.mount_distance={D_STAR!r}"] if definition == "body" else []
    p = load_params(*GROUNDS[ground], "observer.method=inversion", "sensors.model=ideal",
                    f"sensors.accel_definition={definition}", *extra)
    rows, obs, res = run(p, 300.0)
    assert not res.fallen and obs.rejected == 0
    err = np.abs(rows[:, C["alpha_obs"]] - rows[:, C["alpha"]])
    assert err.max() <= 1e-9
    # the recovered torque is the one held since the previous sample
    assert np.abs(rows[:, C["u_obs"]] - rows[:, C["u_held"]]).max() <= 1e-5
    if ground == "soft_stick":
        assert (rows[:, C["contact"]] == 0).sum() >= 5                  # stuck samples seen
        assert rows[0, C["contact"]] != 0 and rows[0, C["beta_dot"]] == 0.0   # breakaway
    # the trajectory equals the exact-observer one: the estimate fed the PID is the state
    q = params.validate({**p, "observer.method": "exact"})
    exact = np.array(loop.closed_loop(q, 300.0).rows)
    assert np.allclose(rows[:, :8], exact[:, :8], rtol=0, atol=1e-7)


def test_body_accelerometer_off_the_torque_free_point_is_ill_conditioned_at_upright():
    """Off d* the readings' Jacobian in (alpha, u) is singular at the upright equilibrium with a
    null direction that moves alpha: rounding alone then costs ~1e-8 rad (docs/observer.md)."""
    def null_alpha_component(d):
        ia = inversion_algebra
        par = np.zeros(ia.NPAR)
        par[ia.DEFN], par[ia.MODEL] = 1, 3                 # body, hard horizontal
        par[ia.ZETA], par[ia.RHO], par[ia.GAMMA], par[ia.DMOUNT] = ZETA, RHO, GAMMA, d
        par[ia.B1] = 0.3

        def reading(al, u):
            add, bdd = inversion_algebra.accelerations(1, al, u, par)
            return np.array(accel_reading(1, al, 0.0, 0.3, add, bdd, 0.0, 0.0, RHO, GAMMA, d))
        h = 1e-6
        J = np.column_stack([(reading(h, 0) - reading(-h, 0)) / (2 * h),
                             (reading(0, h) - reading(0, -h)) / (2 * h)])
        _u, s, vt = np.linalg.svd(J)
        return s[1] / s[0], abs(vt[1, 0])
    cond_half, na_half = null_alpha_component(0.5)
    cond_star, na_star = null_alpha_component(D_STAR)
    assert cond_half < 1e-6 and cond_star < 1e-6         # singular at upright for both ...
    assert na_half > 0.05                                # ... but off d* it hides alpha
    assert na_star < 1e-3                                # at d* only u is unobservable there
    p = load_params("model=hard_horizontal", "observer.method=inversion", "sensors.model=ideal",
                    "sensors.accel_definition=body", "sensors.mount_distance=0.5")
    rows, _, _ = run(p, 400.0)
    err = np.abs(rows[:, C["alpha_obs"]] - rows[:, C["alpha"]])
    assert 1e-9 < err.max() < 1e-6


def test_stick_layer_inequality_bounds_a_noisy_estimate():
    p = load_params("initial.beta_dot=0.0", "observer.method=inversion", "sensors.model=ideal")
    rows, _, _ = run(p, 300.0)
    stuck = np.where(rows[:, C["contact"]] == 0)[0]
    assert len(stuck) >= 5
    obs = InversionObserver(p)
    lo_hi = []
    for i in stuck:
        r = rows[i]
        t, gyro, a0, a1 = r[C["t"]], r[C["gyro"]], r[C["accel_0"]], r[C["accel_1"]]
        exact = Reading(t, gyro, (a0, a1), r[C["encoder_angle"]], 0.0)
        obs.reset()
        obs.alpha = r[C["alpha"]]
        e = obs.update(exact)
        assert e.contact == 0 and abs(e.alpha - r[C["alpha"]]) < 1e-12
        assert abs(inversion_algebra.stick_force(e.alpha, obs.par)) <= NU
        # an accelerometer error that the stuck wheel cannot explain: the estimate is moved
        # to the edge |f| = nu of the stick layer, and the error stays within the layer
        bad = Reading(t, gyro, (a0, a1 + 0.05), r[C["encoder_angle"]], 0.0)
        obs.reset()
        obs.alpha = r[C["alpha"]]
        e = obs.update(bad)
        assert e.valid and e.status is estimation.Why.CLIPPED
        assert e.reason.startswith("stuck: clipped")
        assert abs(abs(inversion_algebra.stick_force(e.alpha, obs.par)) - NU) < 1e-9
        st_, unclipped = inversion_algebra.nearest_root(0, 0, r[C["alpha"]], obs.par)
        assert st_ == inversion_algebra.OK
        assert abs(inversion_algebra.stick_force(unclipped, obs.par)) > NU
        lo_hi.append((abs(e.alpha - r[C["alpha"]]), abs(unclipped - r[C["alpha"]])))
    clipped, unclipped = np.array(lo_hi).T
    # beta'' = 0 alone turns the error into ~ rho * 0.05 / alpha'': the bound keeps it small
    assert clipped.max() < 0.01 and np.all(clipped < 0.2 * unclipped)


# -- small-angle formulas -----------------------------------------------------------------------

def test_small_angle_formulas_are_the_first_order_series_of_the_model():
    eps = sp.symbols("epsilon")
    Al, U, D, B2, N, a, b1 = sp.symbols("A U D B2 N a b1")
    ze, rh, ga, sg = sp.symbols("zeta rho gamma sigma")
    al = eps * Al                                     # alpha, a2 - gamma, b2, nu, alpha' small
    a2 = ga + eps * D
    b2 = eps * B2
    a1 = eps * a
    nu = eps * N
    u = eps * U
    add = (a2 - ga) / sp.cos(al)
    bdd = b2 - add * sp.sin(al) / rh
    e1 = add - (ga * sp.sin(al) - (sp.cos(al) * bdd + sp.sin(al) * b1 ** 2 * eps ** 2) * rh
                - 2 * rh * u / ze)
    e2 = ((ze + 2) * rh * bdd
          - (-(add * sp.cos(al) - a1 ** 2 * sp.sin(al)) * ze + 2 * u / rh - nu * sg))
    lin = [sp.series(e, eps, 0, 2).removeO().coeff(eps, 1) for e in (e1, e2)]
    sol = sp.solve(lin, [Al, U], dict=True)[0]
    ours_alpha, ours_u = small_angle.small_angle(D + ga, B2, sg, ze, rh, N, ga)
    assert sp.simplify(sol[Al] - ours_alpha) == 0
    assert sp.simplify(sol[U] - ours_u) == 0
    printed_alpha, printed_u = small_angle.printed_small_angle(D + ga, B2, ze, rh, ga)
    assert sp.simplify((sol[Al] - printed_alpha).subs(N, 0)) != 0
    assert sp.simplify((sol[U] - printed_u).subs(N, 0)) != 0


@pytest.mark.parametrize("model", ["hard_horizontal", "no_beta_dot_sq"])
def test_small_angle_error_is_second_order(model):
    # (the paper model's rho sin(alpha) beta'^2 term is first order in alpha with a beta'
    # that is not small: the formulas assume small beta', so check them without it)
    p = load_params(f"model={model}", "observer.method=small_angle", "sensors.model=ideal")
    rows, obs, res = run(p, 200.0)
    assert not res.fallen
    err = np.abs(rows[:, C["alpha_obs"]] - rows[:, C["alpha"]])
    small = np.abs(rows[:, [C["alpha"], C["gyro"], C["accel_1"]]]).max(axis=1)
    small = np.maximum(small, np.abs(rows[:, C["accel_0"]] - GAMMA))
    assert 0 < err.max() and np.all(err <= 2.0 * small ** 2)
    assert small[-1] < 0.01 and err[-1] < 1e-8                # and it vanishes with them
    # printed formula: first-order wrong (denominator ((rho^2+1) gamma - 1) zeta + 2 rho^2 gamma)
    pa = np.array([small_angle.printed_small_angle(r[C["accel_0"]], r[C["accel_1"]], ZETA, RHO,
                                                   GAMMA)[0] for r in rows])
    assert np.abs(pa - rows[:, C["alpha"]]).max() > 0.1


def stick_bounds(a2, zeta, rho, nu, gamma):
    """The stick layer to first order (SmallAngleObserver): |f| <= nu bounds alpha."""
    mid = (1 + rho ** 2) * (a2 - gamma) / gamma
    half = nu * rho ** 2 / (zeta * gamma)
    return mid - half, mid + half


def test_small_angle_stick_bounds_contain_the_true_angle():
    p = load_params("initial.beta_dot=0.0", "observer.method=inversion", "sensors.model=ideal")
    rows, _, _ = run(p, 300.0)
    stuck = rows[rows[:, C["contact"]] == 0]
    assert len(stuck) >= 5
    sa = small_angle.SmallAngleObserver(params.validate({**p, "observer.method": "small_angle"}))
    for r in stuck:
        lo, hi = stick_bounds(r[C["accel_0"]], ZETA, RHO, NU, GAMMA)
        slack = 2 * r[C["alpha"]] ** 2 + 1e-12             # first-order bounds
        assert lo - slack <= r[C["alpha"]] <= hi + slack
        sa.reset()
        e = sa.update(Reading(r[C["t"]], r[C["gyro"]], (r[C["accel_0"]], r[C["accel_1"]]),
                              r[C["encoder_angle"]], 0.0))
        assert e.contact == 0 and lo <= e.alpha <= hi
        assert abs(e.alpha - r[C["alpha"]]) <= hi - lo + slack


def test_small_angle_refuses_the_body_accelerometer():
    with pytest.raises(params.ParameterError) as e:
        estimation.make_observer(load_params("observer.method=small_angle",
                                             "sensors.accel_definition=body"))
    assert e.value.name == "observer.method"


# -- the integral, the seam, rejections -----------------------------------------------------------

@pytest.mark.parametrize("integral", ["trapezoid", "formula"])
def test_observer_integral_matches_the_controllers(integral):
    p = load_params("observer.method=inversion", "sensors.model=ideal",
                    f"observer.integral={integral}")
    rows, _, _ = run(p, 100.0)
    diff = np.abs(rows[:, C["A_est"]] - rows[:, C["A_obs"]])
    assert diff.max() < (1e-12 if integral == "trapezoid" else 1e-9)


def test_make_observer_dispatches_on_the_parameter():
    make = estimation.make_observer
    assert isinstance(make(load_params()), estimation.ExactObserver)          # the default
    assert isinstance(make(load_params("observer.method=inversion")), InversionObserver)
    assert isinstance(estimation.make_observer(load_params("observer.method=small_angle")),
                      small_angle.SmallAngleObserver)
    assert isinstance(make(load_params("observer.method=ukf")), estimation.UKFObserver)
    assert isinstance(make(load_params("observer.method=ekf")), estimation.EKFObserver)
    with pytest.raises(params.ParameterError):
        load_params("observer.method=kalman")


def test_bad_readings_are_rejected_with_a_reason_and_counted():
    obs = InversionObserver(load_params("observer.method=inversion"))
    good = Reading(0.0, 0.0, (1.0, 0.0), 0.0, 0.5)
    assert obs.update(good).valid
    W = estimation.Why
    cases = [(Reading(0.1, math.nan, (1.0, 0.0), 0.0, 0.5), W.NON_FINITE, "non-finite reading"),
             (Reading(0.2, 0.0, (1.0, math.inf), 0.0, 0.5), W.NON_FINITE, "non-finite reading"),
             (Reading(0.3, 0.0, (1.0, 0.0), 0.0, math.nan), W.NO_RATE, "no encoder rate"),
             (Reading(0.4, 0.0, (1.0, 0.0), 0.0, 0.5, ("gyro",)), W.SATURATED, "saturated: gyro"),
             (Reading(0.0, 0.0, (1.0, 0.0), 0.0, 0.5), W.OUT_OF_ORDER, "out of order")]
    for r, status, why in cases:
        e = obs.update(r)
        assert not e.valid and e.status is status and e.reason == why
        assert all(math.isfinite(v) for v in (e.alpha, e.alpha_dot, e.u, e.A))
    assert obs.rejected == len(cases)


@settings(max_examples=150, deadline=None)
@given(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=64)] * 5),
       st.sampled_from(["paper", "body"]), st.sampled_from(["inversion", "small_angle"]))
@example((0.0, 1.7285510912137651e+308, 0.0, 0.0, 0.0), "paper", "small_angle")  # overflowed
def test_arbitrary_readings_never_raise_and_never_give_nan(vals, definition, method):
    if method == "small_angle" and definition == "body":
        return
    obs = estimation.make_observer(load_params(f"observer.method={method}",
                                               f"sensors.accel_definition={definition}"))
    g, a0, a1, b, bd = vals
    e = obs.update(Reading(1.0, g, (a0, a1), b, bd))
    if e.valid:
        assert all(math.isfinite(v) for v in (e.alpha, e.alpha_dot, e.u, e.A))
    else:
        assert e.reason


def test_wip_simulate_runs_the_ukf_on_datasheet_sensors(tmp_path):
    import csv
    import os
    import subprocess
    import sys
    exe = os.path.join(os.path.dirname(sys.executable), "wip-simulate")
    out = tmp_path / "u.csv"
    r = subprocess.run([exe, "--config", CONFIG, "--duration", "20",
                        "--set", "observer.method=ukf",
                        "--set", "sensors.model=datasheet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "observer: ukf sensors=datasheet/paper rejected=0" in r.stdout
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 201
    for row in rows:
        assert abs(float(row["alpha_obs"]) - float(row["alpha"])) < 5e-3
        assert float(row["alpha_std"]) > 0 and row["obs_valid"] == "1"
    r = subprocess.run([exe, "--config", CONFIG, "--set", "observer.method=small_angle", "--set",
                        "sensors.accel_definition=body", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "'observer.method'" in r.stderr


def test_section_4_error_formulas_corrected_vs_printed():
    """Sensitivity of the exact inversion to accelerometer errors near upright (hard ground):
    d alpha / d a2 = (1 + rho^2)/gamma, d alpha / d b2 = rho (1 + (zeta+2) rho^2/zeta)/gamma,
    and the sign flip of the encoder rate on soft ground moves alpha by 2 nu rho^2/(zeta gamma).
    The printed coefficients of section 4 are not these."""
    p = load_params("model=hard_horizontal", "observer.method=inversion")
    obs = InversionObserver(p)
    al, u = 1e-4, 1e-4
    par = obs.par
    par[inversion_algebra.B1] = 0.2
    add, bdd = inversion_algebra.accelerations(1, al, u, par)
    a2, b2 = accel_reading(0, al, 0.0, 0.2, add, bdd, 0.0, 0.0, RHO, GAMMA, 0.0)

    def invert(a2_, b2_, b1=0.2, o=obs):
        o.reset()
        o.alpha = al
        e = o.update(Reading(0.0, 0.0, (a2_, b2_), 0.0, b1))
        assert e.valid
        return e.alpha, e.u
    h = 1e-7
    da2 = (invert(a2 + h, b2)[0] - invert(a2 - h, b2)[0]) / (2 * h)
    db2 = (invert(a2, b2 + h)[0] - invert(a2, b2 - h)[0]) / (2 * h)
    du_a2 = (invert(a2 + h, b2)[1] - invert(a2 - h, b2)[1]) / (2 * h)
    du_b2 = (invert(a2, b2 + h)[1] - invert(a2, b2 - h)[1]) / (2 * h)
    # the small-angle formulas are linear: their coefficients are the exact sensitivities
    base = np.array(small_angle.small_angle(GAMMA, 0.0, 0, ZETA, RHO, 0.0, GAMMA))
    ca2 = np.array(small_angle.small_angle(GAMMA + 1, 0.0, 0, ZETA, RHO, 0.0, GAMMA)) - base
    cb2 = np.array(small_angle.small_angle(GAMMA, 1.0, 0, ZETA, RHO, 0.0, GAMMA)) - base
    assert np.allclose([da2, du_a2], ca2, rtol=1e-3) and np.allclose([db2, du_b2], cb2, rtol=1e-3)
    assert da2 == pytest.approx((1 + RHO ** 2) / GAMMA, rel=1e-3)
    assert db2 == pytest.approx(RHO * (1 + (ZETA + 2) * RHO ** 2 / ZETA) / GAMMA, rel=1e-3)
    assert du_a2 == pytest.approx(RHO * ZETA / 2, rel=1e-3)
    assert du_b2 == pytest.approx(RHO ** 2 * (ZETA + 2) / 2, rel=1e-3)
    # printed (gamma = 1):
    #   alpha + (rho^2+1) zeta / D delta2 - ((zeta+2) rho^2 + zeta) rho / D delta5,
    #   u - (zeta^2 + 2 zeta) rho / (2D) delta2 - (zeta^2 + 2 zeta) rho^2 / (2D) delta5,
    #   D = (zeta+2) rho^2
    D = (ZETA + 2) * RHO ** 2
    printed = {"da2": (RHO ** 2 + 1) * ZETA / D, "db2": -((ZETA + 2) * RHO ** 2 + ZETA) * RHO / D,
               "du_a2": -(ZETA ** 2 + 2 * ZETA) * RHO / (2 * D),
               "du_b2": -(ZETA ** 2 + 2 * ZETA) * RHO ** 2 / (2 * D)}
    for name, got in (("da2", da2), ("db2", db2), ("du_a2", du_a2), ("du_b2", du_b2)):
        assert abs(got - printed[name]) > 0.1 * abs(got), name
    # soft ground: a wrong encoder sign moves the exact estimate by 2 nu rho^2/(zeta gamma) (to
    # first order); the printed error formula for alpha has no such term
    ps = load_params("observer.method=inversion", "model=no_beta_dot_sq")
    soft = InversionObserver(ps)
    a_pos = invert(a2, b2, 0.2, soft)[0]
    a_neg = invert(a2, b2, -0.2, soft)[0]
    assert a_pos - a_neg == pytest.approx(2 * NU * RHO ** 2 / (ZETA * GAMMA), rel=1e-2)
