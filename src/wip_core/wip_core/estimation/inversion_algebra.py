"""The inversion's algebra, compiled: one reading's trigonometric equation and its roots.

The paper's section 3 (corrected, docs/model-notes.md section 3; docs/observer.md):
at a sample the gyro gives alpha', the encoder beta and beta', and the accelerometer two
components that are affine in (alpha'', beta'') for fixed alpha:

    acc = K(alpha) + M(alpha) (alpha'', beta'')                    (sensors.accel_affine)

The equations of motion make (alpha'', beta'') affine in the held torque u for fixed alpha
and a contact hypothesis (slip with friction sign sigma, or stuck with beta'' = 0):

    (alpha'', beta'') = D(alpha) + E(alpha) u                      (kernel.slip_accel / stick)

so the reading must satisfy p(alpha) + q(alpha) u = 0 with p = K + M D - acc, q = M E.
Eliminating u gives one trigonometric equation, the cross product

    g(alpha) = p0 q1 - p1 q0 = 0,        u = -(p . q) / (q . q),

solved with a bracketed root finder (nearest_root) seeded by the previous estimate advanced
by the gyro. For the paper's accelerometer on hard horizontal ground g is (up to a factor) the
corrected corollary equation of the notes; test_observer.py derives both with sympy.

The inversion observer (inversion.InversionObserver) and the compiled loop (harness.fastloop)
invert a reading with ``invert``; the UKF and EKF's inversion measurement
(kalman.inversion_points) uses the root search. The reading and the constants go in a float
vector (the layout below, NPAR long).
"""
from __future__ import annotations

import math

import numpy as np

from wip_core.dynamics import kernel
from wip_core.compiled.jit import njit
from wip_core.sensing.sensors import accel_affine

# Layout of the float parameter vector handed to the compiled functions.
DEFN, MODEL, ZETA, RHO, NU, GAMMA, DMOUNT, A1, ACC0, ACC1, B1, Z, ZB, TARGET = range(14)
NPAR = 14

OK, NO_ROOT = 0, 1  # status of the compiled root search (nearest_root, tangent_root)
NO_ROOT_STUCK, NO_BOUND = 2, 3   # and of invert: no stuck root; stuck, neither bound nor slip
NOTE_NONE, NOTE_CLIPPED, NOTE_BREAKAWAY = 0, 1, 2    # what invert did at rest with |f| > nu
H0 = 1e-7          # first bracket half-width [rad]; the bracket doubles from there
ALPHA_LIMIT = 1.5  # roots are sought in (-1.5, 1.5) rad: the pendulum above the axle
DSLOPE = 1e-5      # central-difference step for a tangent root
TANGENT_SPAN = 0.05
TANGENT_TOL = 1e-13  # |g| at a tangent root, relative to residual_scale: zero to rounding


@njit(cache=True)
def dyn_affine(hyp, alpha, par):
    """(alpha'', beta'') = (d0 + e0 u, d1 + e1 u) under hypothesis hyp (-1/+1 slip, 0 stuck)."""
    model = int(par[MODEL])
    zeta, rho, nu, gamma = par[ZETA], par[RHO], par[NU], par[GAMMA]
    a, b, z = par[A1], par[B1], par[Z]
    if hyp == 0 and nu > 0.0:
        d0, _f = kernel.stick_accel_and_force(alpha, a, 0.0, zeta, rho, gamma, z)
        d1, _f = kernel.stick_accel_and_force(alpha, a, 1.0, zeta, rho, gamma, z)
        return d0, 0.0, d1 - d0, 0.0
    s = float(hyp)
    a0, b0 = kernel.slip_accel(model, alpha, a, b, 0.0, s, zeta, rho, nu, gamma, z)
    a1, b1 = kernel.slip_accel(model, alpha, a, b, 1.0, s, zeta, rho, nu, gamma, z)
    return a0, b0, a1 - a0, b1 - b0


@njit(cache=True)
def pq(hyp, alpha, par):
    d0, d1, e0, e1 = dyn_affine(hyp, alpha, par)
    k0, k1, m00, m01, m10, m11 = accel_affine(int(par[DEFN]), alpha, par[A1], par[B1], par[Z],
                                              par[ZB], par[RHO], par[GAMMA], par[DMOUNT])
    p0 = k0 + m00 * d0 + m01 * d1 - par[ACC0]
    p1 = k1 + m10 * d0 + m11 * d1 - par[ACC1]
    q0 = m00 * e0 + m01 * e1
    q1 = m10 * e0 + m11 * e1
    return p0, p1, q0, q1


@njit(cache=True)
def torque_of(hyp, alpha, par):
    p0, p1, q0, q1 = pq(hyp, alpha, par)
    qq = q0 * q0 + q1 * q1
    if qq == 0.0:
        return math.nan
    return -(p0 * q0 + p1 * q1) / qq


@njit(cache=True)
def stick_force(alpha, par):
    """Return f of the stuck wheel at alpha with the torque that best explains the reading."""
    u = torque_of(np.int64(0), alpha, par)     # int64, as every caller: one compiled copy
    add, f = kernel.stick_accel_and_force(alpha, par[A1], u, par[ZETA], par[RHO], par[GAMMA],
                                          par[Z])
    return f


@njit(cache=True)
def residual(kind, hyp, alpha, par):
    """Return the residual of the given kind.

    kind 0: the trigonometric equation g(alpha); kind 1: stick force f(alpha) - target.
    """
    if kind == 0:
        p0, p1, q0, q1 = pq(hyp, alpha, par)
        return p0 * q1 - p1 * q0
    return stick_force(alpha, par) - par[TARGET]


@njit(cache=True)
def slope(kind, hyp, alpha, par):
    """Central difference of residual: locates a tangent (double) root as its minimum."""
    return (residual(kind, hyp, alpha + DSLOPE, par)
            - residual(kind, hyp, alpha - DSLOPE, par)) / (2.0 * DSLOPE)


@njit(cache=True)
def _f(deriv, kind, hyp, x, par):
    return slope(kind, hyp, x, par) if deriv else residual(kind, hyp, x, par)


@njit(cache=True)
def _refine(kind, hyp, lo, glo, hi, ghi, par, deriv=False):
    """Illinois regula falsi on a sign-changing bracket (of the residual or of its slope)."""
    side = 0
    x = lo
    for _ in range(200):
        x = (lo * ghi - hi * glo) / (ghi - glo)
        if not (min(lo, hi) < x < max(lo, hi)):
            x = 0.5 * (lo + hi)
        g = _f(deriv, kind, hyp, x, par)
        if g == 0.0 or abs(hi - lo) < 4e-16 * (1.0 + abs(x)):
            return x
        if (g > 0.0) == (glo > 0.0):
            lo, glo = x, g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi, ghi = x, g
            if side == 1:
                glo *= 0.5
            side = 1
    return x


@njit(cache=True)
def nearest_root(kind, hyp, seed, par):
    """Return (status, root): the root of residual nearest to seed.

    The root is searched in (-ALPHA_LIMIT, ALPHA_LIMIT). The bracket grows geometrically from
    H0 on both sides; the first side(s) where the sign changes are refined and the nearer root
    is returned.
    """
    g0 = residual(kind, hyp, seed, par)
    if g0 == 0.0:
        return OK, seed
    if not math.isfinite(g0):
        return NO_ROOT, math.nan
    xl, gl, xr, gr = seed, g0, seed, g0
    h = H0
    for _ in range(80):
        nl = max(seed - h, -ALPHA_LIMIT)
        nr = min(seed + h, ALPHA_LIMIT)
        gnl = residual(kind, hyp, nl, par)
        gnr = residual(kind, hyp, nr, par)
        left = math.isfinite(gnl) and (gnl == 0.0 or (gnl > 0.0) != (gl > 0.0))
        right = math.isfinite(gnr) and (gnr == 0.0 or (gnr > 0.0) != (gr > 0.0))
        if left or right:
            best = math.nan
            if right:
                best = nr if gnr == 0.0 else _refine(kind, hyp, xr, gr, nr, gnr, par)
            if left:
                rl = nl if gnl == 0.0 else _refine(kind, hyp, xl, gl, nl, gnl, par)
                if not (abs(best - seed) <= abs(rl - seed)):
                    best = rl
            return OK, best
        if nl <= -ALPHA_LIMIT and nr >= ALPHA_LIMIT:
            break
        xl, gl, xr, gr = nl, gnl, nr, gnr
        h *= 2.0
    return tangent_root(kind, hyp, seed, g0, par)


@njit(cache=True)
def tangent_root(kind, hyp, seed, g0, par):
    """No sign change: accept the nearest minimum of |residual| if it is zero to rounding.

    Where the readings' Jacobian in (alpha, u) is singular (the body-frame accelerometer
    crosses such states) the true root is a double root that does not change sign.
    """
    sg = 1.0 if g0 > 0.0 else -1.0
    d0 = sg * slope(kind, hyp, seed, par)
    direction = 1.0 if d0 < 0.0 else -1.0
    xp, dp = seed, d0
    h = H0
    while h < TANGENT_SPAN:
        x = seed + direction * h
        d = sg * slope(kind, hyp, x, par)
        if (d > 0.0) != (dp > 0.0) or d == 0.0:
            xm = x if d == 0.0 else _refine(kind, hyp, xp, dp * sg, x, d * sg, par, True)
            gm = residual(kind, hyp, xm, par)
            if abs(gm) <= TANGENT_TOL * residual_scale(hyp, xm, par):
                return OK, xm
            return NO_ROOT, xm
        xp, dp = x, d
        h *= 2.0
    return NO_ROOT, math.nan


@njit(cache=True)
def invert(hyp, seed, nu, par):
    """Invert the reading loaded in par: (status, alpha, held torque u, contact, note).

    hyp: the contact hypothesis (0 stuck, else the friction sign; 1 when frictionless), seed:
    the gyro-propagated previous alpha. Stuck, a root whose stuck force breaks |f| <= nu is
    replaced by the nearer of the bound |f| = nu (NOTE_CLIPPED) and a slip root whose own stuck
    force exceeds nu with its sign (NOTE_BREAKAWAY), the first of equals. u may be non-finite
    (unobservable); the caller rejects that.

    The residual kinds and the stuck hypothesis go in as int64, not as literals: numba
    compiles a callee once per literal argument.
    """
    equation, bound, stuck = np.int64(0), np.int64(1), np.int64(0)
    if hyp != 0:
        st, alpha = nearest_root(equation, hyp, seed, par)
        if st != OK:
            return NO_ROOT, math.nan, math.nan, 0, NOTE_NONE
        return OK, alpha, torque_of(hyp, alpha, par), hyp if nu > 0 else 0, NOTE_NONE
    st, alpha = nearest_root(equation, stuck, seed, par)
    if st != OK:
        return NO_ROOT_STUCK, math.nan, math.nan, 0, NOTE_NONE
    f = stick_force(alpha, par)
    if abs(f) <= nu * (1.0 + 1e-9) + 1e-12:
        return OK, alpha, torque_of(stuck, alpha, par), 0, NOTE_NONE
    best, best_u, best_contact, best_note = math.nan, math.nan, 0, NOTE_NONE
    par[TARGET] = math.copysign(nu, f)
    st, ab = nearest_root(bound, stuck, alpha, par)
    if st == OK:
        best, best_u, best_note = ab, torque_of(stuck, ab, par), NOTE_CLIPPED
    for sigma in (1, -1):
        st, a_s = nearest_root(equation, sigma, seed, par)
        if st == OK:
            u_s = torque_of(sigma, a_s, par)
            _add, f_s = kernel.stick_accel_and_force(a_s, par[A1], u_s, par[ZETA], par[RHO],
                                                     par[GAMMA], par[Z])
            if sigma * f_s > nu and (math.isnan(best) or abs(a_s - seed) < abs(best - seed)):
                best, best_u, best_contact, best_note = a_s, u_s, sigma, NOTE_BREAKAWAY
    if math.isnan(best):
        return NO_BOUND, math.nan, math.nan, 0, NOTE_NONE
    return OK, best, best_u, best_contact, best_note


@njit(cache=True)
def residual_scale(hyp, alpha, par):
    _p0, _p1, q0, q1 = pq(hyp, alpha, par)
    return math.sqrt(q0 * q0 + q1 * q1) * (abs(par[ACC0]) + abs(par[ACC1]) + par[GAMMA])


@njit(cache=True)
def accelerations(hyp, alpha, u, par):
    d0, d1, e0, e1 = dyn_affine(hyp, alpha, par)
    return d0 + e0 * u, d1 + e1 * u


# -- what the paper printed (kept to pin its typos in the tests) --------------------------------

def printed_corollary_residual(alpha, a1, a2, b1, b2, zeta, rho, gamma):
    """Return the corollary's trigonometric equation (hard horizontal ground), LHS - RHS.

    As printed, it rests on the inverted-kinematics typo (-g sin z for -g cos z) and does not
    recover alpha (test_observer.py shows it); the corrected form is g(alpha) above.
    """
    s, c = math.sin(alpha), math.cos(alpha)
    lhs = (rho ** 2 * s * (2 * gamma * zeta - 2 * a2 * zeta + 4 * gamma - 4 * a2)
           + zeta * math.sin(2 * alpha) * (-a1 ** 2 * rho ** 2 + b1 ** 2 * rho + gamma - a2 - 1))
    rhs = (rho ** 2 * c * (-2 * b2 * zeta * rho - 4 * b2 * rho - 2 * a2 * zeta)
           - b2 * math.cos(2 * alpha) * zeta * rho - b2 * zeta * rho - 2 * a2 * zeta)
    return lhs - rhs
