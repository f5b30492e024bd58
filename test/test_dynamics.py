"""Simulation checks of the integrator and the closed loop (model notes, sec. 1-2)."""
import math

import numpy as np
import pytest

from wip_core.dynamics import kernel
from wip_core import params
from wip_core.dynamics.model import Plant, a_plus, branch_beta_ddot
from wip_core.harness.loop import closed_loop


def first_integral(p, y, u):
    e, ze, rh = p["surface.z0"], p["zeta"], p["rho"]
    al, a = y[1], y[2]
    return (math.cos(al) * (ze + 2) + math.sin(e) * math.sin(e - al)
            + (0.5 * math.sin(e - al)**2 * ze + 1) * a * a
            + (2 * (1 + 2 / ze) * rh * al - 2 / rh * math.sin(e - al)) * u)


def energy_drift(model, h, u=0.05, duration=10.0):
    """Largest |E_i - E_0| over a swing of the hanging pendulum on a 0.1 rad incline."""
    p = params.validate({"model": model, "nu": 0.0, "surface.z0": 0.1, "h": h, "dt": 0.1,
                         "initial.alpha": math.pi - 0.5, "initial.alpha_dot": 0.1,
                         "fall_limit": math.pi})
    pl = Plant(p)
    pl.u = u
    e0 = first_integral(p, pl.y, u)
    drift = 0.0
    for _ in range(int(round(duration / p["dt"]))):
        pl.advance(u)
        drift = max(drift, abs(first_integral(p, pl.y, u) - e0))
    return drift


def test_rk4_conserves_the_first_integral_to_fourth_order():
    d = [energy_drift("hard_inclined", h) for h in (0.1, 0.05, 0.025, 0.0125)]
    assert d[-1] < 1e-7
    for coarse, fine in zip(d, d[1:]):
        order = math.log2(coarse / fine)
        assert 3.8 < order < 5.5                  # at least h^4 (measured here: ~4.6-4.9)


def test_first_integral_is_not_conserved_with_the_beta_dot_sq_term():
    assert energy_drift("paper", 0.0125) > 1e6 * energy_drift("hard_inclined", 0.0125)
    # no_beta_dot_sq with nu = 0 on the same incline is the reduced equation.
    assert energy_drift("no_beta_dot_sq", 0.0125) < 1e-7


def branch_params(**kw):
    base = {"nu": 0.5, "initial.alpha": 0.0, "initial.alpha_dot": 0.0, "initial.beta": 0.0,
            "initial.beta_dot": 0.3037}
    base.update(kw)
    p = params.validate(base)
    return params.validate({**base, "initial.A": a_plus(p)})


def test_alpha_zero_branch_keeps_A_plus_and_the_notes_beta_ddot():
    p = branch_params()
    res = closed_loop(p, 5.0)
    rows = np.array(res.rows)
    assert np.max(np.abs(rows[:, 2])) < 1e-12              # alpha stays 0
    assert np.allclose(rows[:, 10], a_plus(p), rtol=0, atol=1e-12)   # A (controller) stays A+
    bdd = np.diff(rows[:, 5]) / p["dt"]
    assert np.allclose(bdd, branch_beta_ddot(p, +1), rtol=1e-9)


def test_event_location_finds_the_closed_form_stop_then_sticks_and_reverses():
    p = branch_params()
    bdd = branch_beta_ddot(p, +1)
    T = p["initial.beta_dot"] * ((p["zeta"] + 2) * p["rho"]**2 + p["zeta"]) / (p["nu"] * p["rho"])
    assert -p["initial.beta_dot"] / bdd == pytest.approx(T, rel=1e-14)
    res = closed_loop(p, T + 20.0)
    ev = res.plant.events
    t_stop, mode = ev[0]
    assert mode == 0
    assert t_stop == pytest.approx(T, abs=1e-9)            # located, not rounded to a step
    assert not math.isclose(t_stop / (p["h"]), round(t_stop / p["h"]), abs_tol=1e-3)
    # It does not stay stuck: it breaks away backwards after a finite time.
    t_break, m2 = ev[1]
    assert m2 == -1 and t_break > t_stop
    rows = np.array(res.rows)
    beta_stop = p["initial.beta_dot"]**2 / (2 * abs(bdd))
    stuck = rows[(rows[:, 0] > t_stop) & (rows[:, 0] <= t_break)]
    assert len(stuck) > 0 and np.all(stuck[:, 7] == 0)
    assert np.allclose(stuck[:, 4], beta_stop, rtol=1e-10) and np.all(stuck[:, 5] == 0.0)


def test_seed_pid_sign_stabilizes_and_the_opposite_sign_falls(paper):
    up = closed_loop(paper, 1000.0)
    assert not up.fallen and max(abs(r[2]) for r in up.rows) < 0.05
    flipped = params.validate({**paper, "k1": -paper["k1"], "k2": -paper["k2"],
                               "k3": -paper["k3"]})
    down = closed_loop(flipped, 1000.0)
    assert down.fallen and down.rows[-1][0] < 10.0


def exact_kernel_run(p, n):
    pl = Plant(p)
    states = np.zeros((n + 1, 5))
    us = np.zeros(n)
    modes = np.zeros(n + 1, dtype=np.int64)
    counts = np.zeros(4, dtype=np.int64)
    elog = np.zeros((64, 2))
    kernel.run_exact_pid(pl.y.copy(), n, p["dt"], pl.nsub, p["k1"], p["k2"], p["k3"],
                         p["torque_limit"], pl.model, pl.zeta, pl.rho, pl.nu, pl.gamma,
                         pl.zkind, pl.zpar, states, us, modes, counts, elog)
    return states, us, modes, counts, elog


def test_compiled_closed_loop_equals_the_python_loop_bit_for_bit(paper):
    n = 6000
    states, us, modes, _, _ = exact_kernel_run(paper, n)
    rows = np.array(closed_loop(paper, n * paper["dt"]).rows)
    assert np.array_equal(rows[:n, 1:6], states[:n])
    assert np.array_equal(rows[:n, 6], us)
    assert np.array_equal(rows[:n, 7], modes[:n])


def test_noise_free_paper_run_stops_sticks_reverses_and_loops(paper):
    n = 30000                                       # 3000 time units
    states, _, modes, counts, elog = exact_kernel_run(paper, n)
    ev = elog[:counts[3]]
    assert list(ev[:4, 1]) == [0, -1, 0, 1]       # stop, reverse, stop, forward again
    stick1, stick2 = ev[1, 0] - ev[0, 0], ev[3, 0] - ev[2, 0]
    assert 0.5 < stick1 < 50 and 0.5 < stick2 < 50   # finite, not instantaneous
    beta_dot = states[:, 4]
    assert beta_dot.max() > 0.1 and beta_dot.min() < -0.1
    # A loop, not a line traced back and forth: the two stops are far apart in beta.
    b = states[:, 3]
    i1, i2 = int(ev[0, 0] / paper["dt"]) + 1, int(ev[2, 0] / paper["dt"]) + 1
    assert abs(b[i1] - b[i2]) > 10.0
    assert np.max(np.abs(states[:, 1])) < 0.05


def test_surface_profiles():
    zpar = np.array([0.01, 0.05, 2.0, 0.0])
    for beta in (0.0, 0.3, -1.2):
        assert kernel.surface_z(beta, kernel.Z_SINUSOID, zpar) == pytest.approx(
            0.01 + 0.05 * math.sin(2 * beta))
    pw = np.array([3.0, 1.0, 2.0, 0.0, 0.1, -0.1])
    assert ([kernel.surface_z(x, kernel.Z_PIECEWISE, pw) for x in (0.5, 1.0, 1.5, 2.5)]
            == [0.0, 0.1, 0.1, -0.1])


def test_upright_on_a_gentle_sinusoidal_slope():
    p = params.validate({"surface.kind": "sinusoid", "surface.amplitude": 0.01,
                         "surface.wavenumber": 0.05})
    res = closed_loop(p, 500.0)
    assert not res.fallen
    assert max(abs(r[2]) for r in res.rows) < 0.1
