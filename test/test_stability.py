"""The stability check of the gains (control.stability) against sympy and the simulation."""
import time

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import brentq

from wip_core.dynamics import kernel
from wip_core import params
from wip_core.control import stability
from wip_core.dynamics.model import a_plus
from wip_core.harness.loop import closed_loop
from wip_core.harness.simulate import main

# Noise-free runs from slightly off upright, the wheel at rest and A = 0.
OFF_UPRIGHT = {"initial.alpha": 0.01, "initial.alpha_dot": 0.0, "initial.beta_dot": 0.0,
               "initial.A": 0.0, "sensors.model": "ideal", "observer.method": "exact"}


def test_paper_gains_are_stable_on_the_rolling_wheel(paper):
    c = stability.check_gains(paper)
    assert c.stable, c.reason
    assert c.governing == ("rolling",)
    # The slow mode is the integral's (k3 = 0.02): a small margin, but a margin.
    assert 0.99 < c.radius < 1.0, f"paper gains: spectral radius {c.radius:.6f}"
    assert c.margin == pytest.approx(1.0 - c.radius)
    # The stuck wheel is unstable with these gains (k1 < zeta gamma / (2 rho) = 25), and yet the
    # loop stays up: the stuck motion only carries the state out of the thin stick layer.
    assert c.radii["stuck"] > 1.05, c.reason
    res = closed_loop(params.validate({**paper, **OFF_UPRIGHT, "initial.alpha": 0.002}), 200.0)
    contact = np.array([r[7] for r in res.rows])
    assert contact[0] == 0 and np.any(contact[:30] != 0)       # breaks away within 3 time units
    assert not res.fallen and max(abs(r[2]) for r in res.rows) < 0.05


# --- the linearisation against sympy -------------------------------------------------------

al, a, b, u, bdd_s, add_s = sp.symbols("alpha a b u bdd add", real=True)


def symbolic_alpha_ddot(model, zeta, rho, nu, gamma, z, sigma):
    """alpha'' from the equations of docs/model.md, written here independently of the kernel."""
    s, c = sp.sin(al - z), sp.cos(al - z)
    if model in ("hard_inclined", "hard_horizontal"):
        rhs = ((2 + zeta) * gamma * sp.sin(al) + gamma * sp.sin(z) * sp.cos(z - al)
               + sp.Rational(1, 2) * zeta * a**2 * sp.sin(2 * (z - al))
               - 2 * (sp.cos(z - al) / rho + (1 + 2 / zeta) * rho) * u)
        return rhs / (sp.sin(z - al)**2 * zeta + 2)
    e1 = add_s - (gamma * sp.sin(al) - (c * bdd_s + (s * b**2 if model == "paper" else 0)) * rho
                  - 2 * rho / zeta * u)
    f = -gamma * sp.sin(z) - (add_s * c - a**2 * s) * zeta + 2 / rho * u
    e2 = (zeta + 2) * rho * bdd_s - (f - nu * sigma)
    return sp.solve([e1, e2], [add_s, bdd_s], dict=True)[0][add_s]


def symbolic_linearisation(expr):
    """u* (alpha'' = 0 at alpha = alpha' = beta' = 0) and d alpha''/d(alpha, alpha', u, beta')."""
    at_rest = expr.subs({al: 0, a: 0, b: 0})
    ustar = sp.solve(sp.Eq(at_rest, 0), u)[0]
    point = {al: 0, a: 0, b: 0, u: ustar}
    return float(ustar), [float(sp.diff(expr, v).subs(point)) for v in (al, a, u, b)]


CASES = [("paper", 0.0), ("paper", 0.04), ("no_beta_dot_sq", 0.04),
         ("hard_inclined", 0.04), ("hard_horizontal", 0.0)]


@pytest.mark.parametrize("model, z", CASES)
def test_linearisation_equals_sympy(model, z):
    zeta, rho, nu, gamma = 7.0, 0.3, 0.08, 1.3
    p = params.validate({"model": model, "zeta": zeta, "rho": rho, "nu": nu, "gamma": gamma,
                         "surface.z0": z})
    plants = {lp.name: lp for lp in stability.linear_plants(p)}
    hard = model.startswith("hard")
    # Level ground: forward and backward differ only in u* (+-k3 A+), reported as one.
    rolling = ([("rolling", 0.0)] if hard else [("rolling", 1.0)] if z == 0.0
               else [("rolling forward", 1.0), ("rolling backward", -1.0)])
    assert set(plants) == {n for n, _ in rolling} | (set() if hard else {"stuck"})
    for name, sigma in rolling:
        expr = symbolic_alpha_ddot(model, zeta, rho, 0.0 if hard else nu, gamma, z, sigma)
        ustar, (d_al, d_a, d_u, d_b) = symbolic_linearisation(expr)
        lp = plants[name]
        assert lp.u0 == pytest.approx(ustar, abs=1e-12)
        assert lp.F[1] == pytest.approx([d_al, d_a], abs=1e-8)
        assert lp.G[1] == pytest.approx(d_u, abs=1e-8)
        assert list(lp.F[0]) == [0.0, 1.0] and lp.G[0] == 0.0
        if not hard and z == 0.0:
            assert lp.u0 == pytest.approx(p["k3"] * a_plus(p), rel=1e-12)   # the A+ branch
        # The wheel speed does not enter alpha'' to first order: leaving the wheel out is exact.
        assert d_b == 0.0
    if not hard:
        # Stuck: beta'' = 0, alpha'' = gamma sin(alpha) - 2 rho u / zeta, and the contact force
        # f = -gamma sin z - (alpha'' c - alpha'^2 s) zeta + 2 u / rho.
        stick = gamma * sp.sin(al) - 2 * rho * u / zeta
        f = (-gamma * sp.sin(z) - (stick * sp.cos(al - z) - a**2 * sp.sin(al - z)) * zeta
             + 2 * u / rho)
        point = {al: 0, a: 0, u: 0}
        lp = plants["stuck"]
        assert lp.F[1] == pytest.approx([float(sp.diff(stick, v).subs(point)) for v in (al, a)],
                                        abs=1e-8)
        assert lp.G[1] == pytest.approx(float(sp.diff(stick, u).subs(point)), abs=1e-8)
        assert lp.f_grad == pytest.approx([float(sp.diff(f, v).subs(point)) for v in (al, a, u)],
                                          abs=1e-8)
        assert lp.f0 == pytest.approx(float(f.subs(point)), abs=1e-12)


def test_the_kernel_wheel_speed_enters_alpha_ddot_at_second_order_only(paper):
    # The code's equations (not sympy's): d alpha''/d beta' = 0 at beta' = 0, alpha = 0.
    args = (paper["zeta"], paper["rho"], paper["nu"], paper["gamma"], 0.0)
    for model in (kernel.PAPER, kernel.NO_BETA_DOT_SQ):
        up = kernel.slip_accel(model, 0.01, 0.0, 1e-4, 0.0, 1.0, *args)[0]
        down = kernel.slip_accel(model, 0.01, 0.0, -1e-4, 0.0, 1.0, *args)[0]
        assert up == down


# --- the discrete map against the simulation ------------------------------------------------

def predicted_alpha(lp, p, n):
    """alpha_i of the linear map from alpha_0 (A_0 = 0 as the PID starts: no trapezoid step)."""
    M = stability.closed_loop_matrix(lp, p["k1"], p["k2"], p["k3"], p["dt"])
    a0 = p["initial.alpha"]
    w = np.array([a0, 0.0, -p["dt"] * a0, a0])   # A_{-1}, alpha_{-1} giving A_0 = 0
    out = []
    for _ in range(n):
        out.append(w[0])
        w = M @ w
    return np.array(out)


@pytest.mark.parametrize("model, contact, n", [("hard_horizontal", "rolling", 300),
                                               ("paper", "stuck", 100)])
def test_discrete_map_follows_the_simulated_loop_step_by_step(model, contact, n):
    # Tiny alpha: the loop is linear; a misplaced delay or integral step would show at once.
    p = params.validate({"model": model, **OFF_UPRIGHT, "initial.alpha": 1e-8})
    lp = next(x for x in stability.linear_plants(p) if x.name == contact)
    rows = closed_loop(p, n * p["dt"]).rows[:n]
    sim = np.array([r[2] for r in rows])
    if contact == "stuck":
        assert all(r[7] == 0 for r in rows)                  # stayed stuck all along
    pred = predicted_alpha(lp, p, n)
    assert np.max(np.abs(sim - pred)) < 1e-6 * np.max(np.abs(sim))


# --- the boundary against the simulation ----------------------------------------------------

def gain_at_radius(p, name, target, lo, hi):
    return brentq(lambda g: stability.check_gains(p, **{name: g}).radius - target, lo, hi,
                  xtol=1e-12)


def run(p, name, g, duration=400.0):
    q = params.validate({**p, name: g})
    res = closed_loop(q, duration)
    alpha = np.array([r[2] for r in res.rows])
    return res, alpha


# (model, gain scanned, bracket of the crossing, inside radius, outside radius, duration)
BOUNDARIES = [
    # Soft ground, the paper's equations: the oscillatory crossing at small k2 (the wheel
    # reverses near rest, where the check linearises). Outside, friction bounds the growth.
    ("paper", "k2", (0.03, 0.1), 0.998, 1.01, 400.0),
    # Soft ground without the beta'^2 term: the monotonic crossing at small k1.
    ("no_beta_dot_sq", "k1", (1.1, 1.25), 0.99, 1.01, 400.0),
    # Hard ground: the oscillatory crossing at large k1. Below it the integral's slow mode
    # (radius ~0.9993) sets the radius, so inside is close to 1: a longer run.
    ("hard_horizontal", "k1", (3.95, 5.0), 0.9995, 1.01, 1000.0),
]


@pytest.mark.parametrize("model, name, bracket, r_in, r_out, duration", BOUNDARIES)
def test_the_radius_boundary_is_the_simulated_one(model, name, bracket, r_in, r_out, duration):
    p = params.validate({"model": model, **OFF_UPRIGHT})
    g_in = gain_at_radius(p, name, r_in, *bracket)
    g_out = gain_at_radius(p, name, r_out, *bracket)
    res, alpha = run(p, name, g_in, duration)
    late = np.max(np.abs(alpha[-1000:]))
    assert not res.fallen and late < 1e-3, (
        f"{model} {name}={g_in:.5f} radius {r_in}: fell={res.fallen}, late |alpha| {late:.3g}")
    res, alpha = run(p, name, g_out, duration)
    peak = np.max(np.abs(alpha))
    assert res.fallen or peak > 10 * OFF_UPRIGHT["initial.alpha"], (
        f"{model} {name}={g_out:.5f} radius {r_out}: stays within |alpha| {peak:.3g}")
    if model != "paper":
        assert res.fallen


def test_the_paper_beta_dot_sq_term_only_helps_a_rolling_wheel():
    """Where the paper model leaves the check's side: at the monotonic k1 crossing the wheel
    rolls fast, and rho sin(alpha) beta'^2 lowers the stiffness to gamma - rho beta'^2."""
    p = params.validate({"model": "paper", **OFF_UPRIGHT})
    k1 = gain_at_radius(p, "k1", 1.01, 1.1, 1.25)
    res, alpha = run(p, "k1", k1)
    assert not res.fallen and np.max(np.abs(alpha[-1000:])) < 1e-3
    speed = np.mean([abs(r[5]) for r in res.rows[-1000:]])
    assert speed > 0.5
    # The check at that speed (gamma_eff on level ground) is stable; without the term it falls.
    rolling = params.validate({**p, "gamma": p["gamma"] - p["rho"] * speed**2})
    assert stability.check_gains(rolling, k1=k1).radii["rolling"] < 1.0
    assert run(params.validate({**p, "model": "no_beta_dot_sq"}), "k1", k1)[0].fallen


@pytest.mark.parametrize("nu, falls", [(1.0, False), (5.0, True)])
def test_the_stuck_wheel_governs_when_the_wheel_cannot_break_away_early(paper, nu, falls):
    p = params.validate({**paper, **OFF_UPRIGHT, "nu": nu})
    c = stability.check_gains(p)
    assert (c.governing == ("rolling", "stuck")) == falls
    assert c.stable != falls, c.reason
    res = closed_loop(p, 300.0)
    assert res.fallen == falls


def test_reason_states_the_radius(paper):
    ok = stability.check_gains(paper)
    assert f"spectral radius {ok.radius:.4f}" in ok.reason and "stable" in ok.reason
    assert f"margin {ok.margin:.4f}" in ok.reason
    bad = stability.check_gains(paper, k1=1.1)
    assert not bad.stable and bad.radius > 1.0
    assert bad.reason.startswith(f"closed loop unstable at upright: spectral radius "
                                 f"{bad.radius:.4f} (rolling wheel) >= 1"), bad.reason
    # The radius is the closed loop's: other gains, other radius.
    assert stability.check_gains(paper, k2=0.05).radius != pytest.approx(bad.radius, abs=1e-3)


def test_integral_gain_zero_leaves_the_integral_out(paper):
    c = stability.check_gains(paper, k3=0.0)
    assert c.stable and c.radius < stability.check_gains(paper).radius, c.reason


@pytest.mark.parametrize("model", params.MODELS)
def test_the_interpreted_linearisation_is_the_compiled_one(paper, model, monkeypatch):
    """The check evaluates a plain-Python copy of the kernel (no numba in the PID node and the
    bring-up): the same plants, bit for bit, as the compiled kernel's."""
    p = dict(paper, model=model)
    plain = stability.linear_plants(p)
    stability._linear_plants.cache_clear()
    monkeypatch.setattr(stability, "_kernel", lambda: kernel)
    compiled = stability.linear_plants(p)
    stability._linear_plants.cache_clear()
    assert not isinstance(stability.plain_module("wip_core.dynamics.kernel").slip_accel,
                          type(kernel.slip_accel))            # the copy is not compiled
    assert [lp.name for lp in plain] == [lp.name for lp in compiled]
    for a, b in zip(plain, compiled):
        assert a.F.tobytes() == b.F.tobytes() and a.G.tobytes() == b.G.tobytes()
        assert a.u0 == b.u0 and a.f0 == b.f0
        assert (a.f_grad is None and b.f_grad is None) or a.f_grad.tobytes() == b.f_grad.tobytes()


def test_check_is_fast(paper):
    stability.check_gains(paper)
    t0 = time.perf_counter()
    n = 200
    for i in range(n):
        stability.check_gains(paper, k1=1.5 + 1e-3 * i, k2=0.2, k3=0.02)
    assert (time.perf_counter() - t0) / n < 5e-3


def test_allow_unstable_gains_is_declared_off():
    spec = params.SPECS["allow_unstable_gains"]
    assert spec.type is bool and spec.default is False


def test_wip_simulate_warns_about_unstable_gains_only(tmp_path, capsys):
    out = str(tmp_path / "w.csv")
    assert main(["--duration", "1", "--out", out]) == 0
    assert "unstable" not in capsys.readouterr().err
    main(["--duration", "1", "--out", out, "--set", "k1=1.1"])
    err = capsys.readouterr().err.strip().splitlines()
    radius = stability.check_gains(params.validate({"k1": 1.1})).radius
    assert len(err) == 1 and err[0].startswith("wip-simulate: warning: closed loop unstable")
    assert f"{radius:.4f}" in err[0]


def test_expm_equals_scipy_to_rounding():
    import numpy as np
    import scipy.linalg
    from wip_core.control.stability import expm
    rng = np.random.default_rng(7)
    # normwise relative error: 1e-14 where the loop's matrices are (F dt ~ 0.1-1), and the
    # squarings' growth beyond
    for scale, tol in ((1e-6, 1e-14), (0.01, 1e-14), (0.3, 1e-14), (1.0, 5e-14), (5.0, 1e-11),
                       (40.0, 1e-10)):
        for _ in range(20):
            a = rng.normal(size=(3, 3)) * scale
            ref = scipy.linalg.expm(a)
            assert np.abs(expm(a) - ref).max() <= tol * np.abs(ref).max()
    # nilpotent (a defective matrix: no eigenbasis) and zero
    n = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    assert np.allclose(expm(n), [[1, 1, 0.5], [0, 1, 1], [0, 0, 1]], rtol=0, atol=1e-15)
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))
