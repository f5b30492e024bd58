"""Sympy checks of section 2 of the paper and of the kernel's formulas (model notes, sec. 1-2)."""
import numpy as np
import pytest
import sympy as sp

from wip_core.dynamics import kernel

al, a, b, u, zeta, rho, nu, gam, eps, sig, add, bdd = sp.symbols(
    "alpha a b u zeta rho nu gamma epsilon sigma add bdd", real=True)
k3, A = sp.symbols("k3 A", real=True)


def full_system(z, beta_dot_sq=True, gamma=gam):
    """Section 2 with the standard slip rule (zeta+2) rho beta'' = f - nu sigma."""
    s, c = sp.sin(al - z), sp.cos(al - z)
    e1 = add - (gamma * sp.sin(al) - (c * bdd + (s * b**2 if beta_dot_sq else 0)) * rho
                - 2 * rho / zeta * u)
    f = -gamma * sp.sin(z) - (add * c - a**2 * s) * zeta + 2 / rho * u
    e2 = (zeta + 2) * rho * bdd - (f - nu * sig)
    return e1, e2


def solve(z, beta_dot_sq=True, gamma=gam):
    sol = sp.solve(full_system(z, beta_dot_sq, gamma), [add, bdd], dict=True)[0]
    return sol[add], sol[bdd]


def printed_reduced_inclined():
    """The paper's (EqPendulumOnWheel1WithStab), solved for alpha''."""
    e = eps
    rhs = ((2 + zeta) * sp.sin(al) + sp.sin(e) * sp.cos(e - al)
           + sp.Rational(1, 2) * zeta * a**2 * sp.sin(2 * (e - al))
           - 2 * (sp.cos(e - al) / rho + (1 + 2 / zeta) * rho) * u)
    return rhs / (sp.sin(e - al)**2 * zeta + 2)


def printed_reduced_horizontal():
    rhs = ((2 + zeta) * sp.sin(al) - sp.Rational(1, 2) * zeta * a**2 * sp.sin(2 * al)
           - 2 * (sp.cos(al) / rho + (1 + 2 / zeta) * rho) * u)
    return rhs / (sp.sin(al)**2 * zeta + 2)


def is_zero(expr, n=6, seed=1):
    """Exact simplification where sympy manages it, backed by evaluation at random points."""
    rng = np.random.default_rng(seed)
    syms = sorted(expr.free_symbols, key=str)
    f = sp.lambdify(syms, expr, "math")
    for _ in range(n):
        vals = [rng.uniform(0.1, 0.9) if str(s) in ("rho", "zeta", "gamma") else rng.uniform(-1, 1)
                for s in syms]
        if abs(f(*vals)) > 1e-10:
            return False
    return True


def test_reduction_to_hard_inclined_needs_the_beta_dot_sq_term_dropped():
    add_no, _ = solve(eps, beta_dot_sq=False, gamma=1)
    add_paper, _ = solve(eps, beta_dot_sq=True, gamma=1)
    printed = printed_reduced_inclined()
    assert sp.simplify((add_no - printed).subs(nu, 0)) == 0
    residual = sp.simplify((add_paper - printed).subs(nu, 0))
    assert residual != 0 and not is_zero(residual)
    # What is left over is exactly the beta'^2 term's share.
    assert sp.simplify(residual.subs(b, 0)) == 0


def test_hard_horizontal_is_the_inclined_equation_at_zero_slope():
    assert sp.simplify(printed_reduced_inclined().subs(eps, 0) - printed_reduced_horizontal()) == 0


def test_first_integral_is_conserved_by_the_reduced_equation_only():
    e = eps
    E = (sp.cos(al) * (zeta + 2) + sp.sin(e) * sp.sin(e - al)
         + (sp.Rational(1, 2) * sp.sin(e - al)**2 * zeta + 1) * a**2
         + (2 * (1 + 2 / zeta) * rho * al - 2 / rho * sp.sin(e - al)) * u)
    dE = sp.diff(E, al) * a + sp.diff(E, a) * add
    assert sp.simplify(dE.subs(add, printed_reduced_inclined())) == 0
    add_paper, _ = solve(eps, beta_dot_sq=True, gamma=1)
    assert not is_zero(dE.subs(add, add_paper).subs(nu, 0))


@pytest.mark.parametrize("model, bdsq", [(kernel.PAPER, True), (kernel.NO_BETA_DOT_SQ, False)])
def test_kernel_soft_accelerations_equal_the_symbolic_solution(model, bdsq):
    z = sp.Symbol("z", real=True)
    sa, sb = solve(z, beta_dot_sq=bdsq)
    syms = (al, a, b, u, sig, zeta, rho, nu, gam, z)
    fa, fb = sp.lambdify(syms, sa, "math"), sp.lambdify(syms, sb, "math")
    rng = np.random.default_rng(7)
    for _ in range(50):
        v = (rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-1, 1),
             float(rng.choice([-1.0, 0.0, 1.0])), rng.uniform(1, 20), rng.uniform(0.05, 1),
             rng.uniform(0, 0.5), rng.uniform(0.5, 2), rng.uniform(-0.3, 0.3))
        ka, kb = kernel.slip_accel(model, v[0], v[1], v[2], v[3], v[4], *v[5:])
        assert ka == pytest.approx(fa(*v), rel=1e-12, abs=1e-12)
        assert kb == pytest.approx(fb(*v), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("model", [kernel.HARD_INCLINED, kernel.HARD_HORIZONTAL])
def test_kernel_hard_models_are_the_printed_reduced_equations(model):
    printed = (printed_reduced_inclined() if model == kernel.HARD_INCLINED
               else printed_reduced_horizontal())
    f = sp.lambdify((al, a, u, zeta, rho, eps),
                    printed.subs(eps, eps if model == kernel.HARD_INCLINED else 0), "math")
    _, sb = solve(eps, beta_dot_sq=False, gamma=1)
    fb = sp.lambdify((al, a, b, u, zeta, rho, eps), sb.subs({nu: 0, sig: 0}), "math")
    rng = np.random.default_rng(3)
    for _ in range(50):
        al_, a_, u_, ze, rh = (rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(-1, 1),
                               rng.uniform(1, 20), rng.uniform(0.05, 1))
        e_ = rng.uniform(-0.3, 0.3) if model == kernel.HARD_INCLINED else 0.0
        ka, kb = kernel.slip_accel(model, al_, a_, 0.3, u_, 0.0, ze, rh, 0.0, 1.0, e_)
        assert ka == pytest.approx(f(al_, a_, u_, ze, rh, e_), rel=1e-12, abs=1e-12)
        assert kb == pytest.approx(fb(al_, a_, 0.3, u_, ze, rh, e_), rel=1e-12, abs=1e-12)


def branch_equations():
    """alpha = 0 identically on a horizontal soft surface: alpha' = alpha'' = 0, u = k3 A."""
    e1, e2 = full_system(0, beta_dot_sq=True, gamma=1)
    sub = {al: 0, a: 0, add: 0, u: k3 * A}
    return e1.subs(sub), e2.subs(sub)


def test_particular_solution_A_pm_and_beta_ddot_of_the_notes():
    sol = sp.solve(branch_equations(), [A, bdd], dict=True)[0]
    A_notes = sig * zeta * nu * rho / (2 * k3 * (zeta + (zeta + 2) * rho**2))
    bdd_notes = -sig * nu * rho / ((zeta + 2) * rho**2 + zeta)
    assert sp.simplify(sol[A] - A_notes) == 0
    assert sp.simplify(sol[bdd] - bdd_notes) == 0
    # The paper's own A+- expression is the same value ...
    A_paper = sig * zeta * nu * rho / ((2 * k3 * zeta + 4 * k3) * rho**2 + 2 * k3 * zeta)
    assert sp.simplify(A_paper - A_notes) == 0
    # ... but its beta(t) uses A as the deceleration, which is not beta''.
    assert not is_zero(sol[bdd] + A_paper)
    # And the attractor statement (2/rho) k0 A = nu contradicts the alpha equation.
    assert not is_zero((sol[A] - nu * rho / (2 * k3)).subs(sig, 1))


def test_stop_time_of_the_notes_and_not_the_paper():
    b1 = sp.Symbol("beta1", positive=True)
    bdd_notes = -nu * rho / ((zeta + 2) * rho**2 + zeta)
    T_notes = b1 * ((zeta + 2) * rho**2 + zeta) / (nu * rho)
    assert sp.simplify(b1 + bdd_notes * T_notes) == 0          # beta' reaches 0 at T
    A_paper = zeta * nu * rho / ((2 * k3 * zeta + 4 * k3) * rho**2 + 2 * k3 * zeta)
    T_paper = A_paper / b1
    assert not is_zero(b1 + bdd_notes * T_paper)
