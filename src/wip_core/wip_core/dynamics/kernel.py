"""Compiled stick-slip kernel: the WIP equations of motion and the event-locating RK4.

Everything here is dimensionless (time in units of sqrt(l/g), see docs/model.md) and
written for numba's nopython mode; ``<function>.py_func`` is the same code run by the
interpreter, which the benchmark uses as the straightforward pure-Python loop.

State vector ``y`` = (A, alpha, alpha', beta, beta'), A = integral of alpha.
Contact mode: -1 slipping backwards, 0 stuck, +1 slipping forwards.
"""
import math

import numpy as np

from wip_core.compiled.jit import njit

from .model_data import (HARD_HORIZONTAL, HARD_INCLINED, NO_BETA_DOT_SQ,  # noqa: F401
                         PAPER, Z_CONSTANT, Z_PIECEWISE, Z_SINUSOID)

MAX_EVENTS_PER_STEP = 16
ROOT_TOL = 1e-14
# The event kinds (event_fn, locate) and the stuck mode as typed integers: numba types a
# literal 0 or 1 at a call site as that constant and compiles the callee once more for it,
# and each extra copy of rk4_cold or locate costs one to two seconds of a cold compile.
SLIP_ENDS = np.int64(0)
BREAKAWAY = np.int64(1)
STUCK = np.int64(0)


@njit(cache=True, inline="always")
def surface_z(beta, zkind, zpar):
    """z(beta); zpar may also be the constant surface's z0 itself (see advance)."""
    if isinstance(zpar, float):
        return zpar
    if zkind == Z_CONSTANT:
        return zpar[0]
    if zkind == Z_SINUSOID:
        return zpar[0] + zpar[1] * math.sin(zpar[2] * beta + zpar[3])
    n = int(zpar[0])
    k = 0
    while k < n - 1 and beta >= zpar[1 + k]:
        k += 1
    return zpar[n + k]


@njit(cache=True, inline="always")
def slip_accel(model, alpha, a, b, u, sigma, zeta, rho, nu, gamma, z):
    """(alpha'', beta'') while the wheel moves; sigma is the sign of the friction force."""
    s = math.sin(alpha - z)
    c = math.cos(alpha - z)
    if model == HARD_INCLINED or model == HARD_HORIZONTAL:
        # The reduced equation as printed in the paper (gamma = 1 there), nu = 0.
        e = z
        add = ((2.0 + zeta) * gamma * math.sin(alpha)
               + gamma * math.sin(e) * math.cos(e - alpha)
               + 0.5 * zeta * a * a * math.sin(2.0 * (e - alpha))
               - 2.0 * (math.cos(e - alpha) / rho + (1.0 + 2.0 / zeta) * rho) * u
               ) / (math.sin(e - alpha) ** 2 * zeta + 2.0)
        bdd = ((-gamma * math.sin(z) - (add * c - a * a * s) * zeta + 2.0 * u / rho)
               / ((zeta + 2.0) * rho))
        return add, bdd
    # Linear system  alpha'' + rho c beta'' = r1,  zeta c alpha'' + (zeta+2) rho beta'' = r2.
    r1 = gamma * math.sin(alpha) - 2.0 * rho * u / zeta
    if model == PAPER:
        r1 -= rho * s * b * b
    r2 = -gamma * math.sin(z) + zeta * a * a * s + 2.0 * u / rho - nu * sigma
    det = rho * (2.0 + zeta * s * s)
    add = ((zeta + 2.0) * rho * r1 - rho * c * r2) / det
    bdd = (r2 - zeta * c * r1) / det
    return add, bdd


@njit(cache=True, inline="always")
def stick_accel_and_force(alpha, a, u, zeta, rho, gamma, z):
    """Return alpha'' with the wheel held (beta'' = 0) and the force f the contact must supply."""
    s = math.sin(alpha - z)
    c = math.cos(alpha - z)
    add = gamma * math.sin(alpha) - 2.0 * rho * u / zeta
    f = -gamma * math.sin(z) - (add * c - a * a * s) * zeta + 2.0 * u / rho
    return add, f


@njit(cache=True, inline="always")
def accelerations(mode, alpha, a, b, u, model, zeta, rho, nu, gamma, z):
    """(alpha'', beta'') in a contact mode: 0 held on soft ground, else slipping with its sign.

    The integrator's derivative, the plant's sample (dynamics.model.Plant, harness.fastloop)
    and the Kalman filters' state model all take the accelerations from here.
    """
    if mode == 0 and nu > 0.0:
        add, _f = stick_accel_and_force(alpha, a, u, zeta, rho, gamma, z)
        return add, 0.0
    return slip_accel(model, alpha, a, b, u, float(mode), zeta, rho, nu, gamma, z)


@njit(cache=True, inline="always")
def deriv(y0, y1, y2, y3, y4, mode, u, model, zeta, rho, nu, gamma, zkind, zpar):
    """d/dt of the state (A, alpha, alpha', beta, beta') in a fixed contact mode."""
    add, bdd = accelerations(mode, y1, y2, y4, u, model, zeta, rho, nu, gamma,
                             surface_z(y3, zkind, zpar))
    if mode == 0 and nu > 0.0:
        return y1, y2, add, 0.0, 0.0        # held: the wheel angle stays
    return y1, y2, add, y4, bdd


@njit(cache=True, inline="always")
def rk4(y, hs, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """One classical RK4 step of size hs with a fixed contact mode; result in out.

    Scalars rather than work arrays: this is the hot loop of every simulation.
    """
    y0, y1, y2, y3, y4 = y[0], y[1], y[2], y[3], y[4]
    h2 = 0.5 * hs
    # The four stages in a loop, so that the derivative is compiled (inlined) once.
    x0, x1, x2, x3, x4 = y0, y1, y2, y3, y4
    s0 = s1 = s2 = s3 = s4 = 0.0
    for stage in range(4):
        k0, k1, k2, k3, k4 = deriv(x0, x1, x2, x3, x4, mode, u, model, zeta, rho, nu, gamma,
                                   zkind, zpar)
        if stage == 0:
            s0, s1, s2, s3, s4 = k0, k1, k2, k3, k4
        elif stage == 3:
            s0, s1, s2, s3, s4 = s0 + k0, s1 + k1, s2 + k2, s3 + k3, s4 + k4
        else:
            s0, s1, s2, s3, s4 = (s0 + 2.0 * k0, s1 + 2.0 * k1, s2 + 2.0 * k2, s3 + 2.0 * k3,
                                  s4 + 2.0 * k4)
        c = hs if stage == 2 else h2
        x0, x1, x2, x3, x4 = y0 + c * k0, y1 + c * k1, y2 + c * k2, y3 + c * k3, y4 + c * k4
    h6 = hs / 6.0
    out[0] = y0 + h6 * s0
    out[1] = y1 + h6 * s1
    out[2] = y2 + h6 * s2
    if mode == 0 and nu > 0.0:
        out[3] = y3
        out[4] = 0.0
    else:
        out[3] = y3 + h6 * s3
        out[4] = y4 + h6 * s4


@njit(cache=True)
def rk4_cold(y, hs, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """Call rk4, for the rare steps (event location, breakaway, the chattering guard).

    Each inlined copy of rk4 costs seconds of compile time.
    """
    rk4(y, hs, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out)


@njit(cache=True)
def stuck_force(y, u, zeta, rho, gamma, zkind, zpar):
    z = surface_z(y[3], zkind, zpar)
    _add, f = stick_accel_and_force(y[1], y[2], u, zeta, rho, gamma, z)
    return f


@njit(cache=True)
def mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar):
    """Contact mode for a wheel at rest: stick while |f| <= nu, else break away along f."""
    f = stuck_force(y, u, zeta, rho, gamma, zkind, zpar)
    if abs(f) <= nu:
        return 0
    return 1 if f > 0.0 else -1


@njit(cache=True)
def event_fn(y, kind, m, u, zeta, rho, nu, gamma, zkind, zpar):
    """Return the event function of the given kind.

    kind SLIP_ENDS: m*beta' (slip ends where it reaches 0); kind BREAKAWAY: |f| - nu (breakaway
    at 0).
    """
    if kind == SLIP_ENDS:
        return m * y[4]
    return abs(stuck_force(y, u, zeta, rho, gamma, zkind, zpar)) - nu


@njit(cache=True)
def locate(y0, lo, glo, hi, ghi, kind, m, u, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """Illinois regula falsi for the event time in (lo, hi]; the state there is left in out."""
    side = 0
    theta = hi
    g = ghi
    before = glo > 0.0
    for _ in range(100):
        theta = (lo * ghi - hi * glo) / (ghi - glo)
        if not (lo < theta < hi):
            theta = 0.5 * (lo + hi)
        rk4_cold(y0, theta, m, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
        g = event_fn(out, kind, m, u, zeta, rho, nu, gamma, zkind, zpar)
        if g == 0.0 or hi - lo < ROOT_TOL * (1.0 + hi):
            break
        if (g > 0.0) == (glo > 0.0):
            lo = theta
            glo = g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi = theta
            ghi = g
            if side == 1:
                glo *= 0.5
            side = 1
    # Take the side past the event so that the new mode starts consistently.
    if g != 0.0 and (g > 0.0) == before and theta < hi:
        theta = hi
        rk4_cold(y0, theta, m, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
    return theta


@njit(cache=True)
def log_event(elog, counts, t, new_mode):
    k = counts[3]
    if k < elog.shape[0]:
        elog[k, 0] = t
        elog[k, 1] = new_mode
    counts[3] = k + 1


@njit(cache=True)
def step(y, mode, t0, hs, u, model, zeta, rho, nu, gamma, zkind, zpar, work, counts, elog):
    """Advance y in place from t0 by hs, switching contact mode at located events.

    work is a (2, 5) scratch array: the trial step and the state at the step's start.
    counts[0] += wheel stops (slip ends), counts[1] += breakaways, counts[2] += steps
    finished by the chattering guard; each mode change is logged as (t, new mode) in elog
    (counts[3] rows). Returns the new mode.

    rk4 is inlined at one call site (each inlined copy costs seconds of compile time, and
    advance compiles step twice); the rare steps call rk4_cold.
    """
    out = work[0]
    y0 = work[1]
    remaining = hs
    for _ in range(MAX_EVENTS_PER_STEP):
        if nu <= 0.0:
            # Frictionless: no discontinuity, the contact mode is only reported.
            mode = 0 if y[4] == 0.0 else (1 if y[4] > 0.0 else -1)
        elif mode == 0:
            m = mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
            if m != 0:
                counts[1] += 1
                log_event(elog, counts, t0 + hs - remaining, m)
                mode = m
                continue
        rk4(y, remaining, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
        if nu <= 0.0:
            for j in range(5):
                y[j] = out[j]
            return 0 if y[4] == 0.0 else (1 if y[4] > 0.0 else -1)
        if mode == 0:
            g1 = event_fn(out, BREAKAWAY, STUCK, u, zeta, rho, nu, gamma, zkind, zpar)
            if g1 <= 0.0:
                for j in range(5):
                    y[j] = out[j]
                return 0
            for j in range(5):
                y0[j] = y[j]
            g0 = event_fn(y0, BREAKAWAY, STUCK, u, zeta, rho, nu, gamma, zkind, zpar)
            theta = locate(y0, 0.0, g0, remaining, g1, BREAKAWAY, STUCK, u, model, zeta, rho,
                           nu, gamma, zkind, zpar, out)
            for j in range(5):
                y[j] = out[j]
            remaining -= theta
            counts[1] += 1
            mode = 1 if stuck_force(y, u, zeta, rho, gamma, zkind, zpar) > 0.0 else -1
            log_event(elog, counts, t0 + hs - remaining, mode)
            if remaining <= 0.0:
                return mode
            continue
        # Slipping with friction sign = mode.
        g1 = mode * out[4]
        if g1 >= 0.0 and not (g1 == 0.0 and y[4] != 0.0):
            for j in range(5):
                y[j] = out[j]
            return mode
        for j in range(5):
            y0[j] = y[j]
        g0 = mode * y0[4]
        lo = 0.0
        if g0 <= 0.0:
            # Just broke away (beta' = 0): find a time at which beta' has the mode's sign.
            t = remaining
            found = False
            for _k in range(40):
                t *= 0.5
                rk4_cold(y0, t, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
                if mode * out[4] > 0.0:
                    found = True
                    break
            if not found:
                # The wheel cannot leave rest in this direction: re-decide at rest.
                y[4] = 0.0
                log_event(elog, counts, t0 + hs - remaining, 0)
                mode = mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
                if mode != 0:
                    # Breakaway keeps being demanded but reverses at once: hold for this step.
                    rk4_cold(y, remaining, STUCK, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
                    for j in range(5):
                        y[j] = out[j]
                    return 0
                continue
            lo = t
            g0 = mode * out[4]
        theta = locate(y0, lo, g0, remaining, g1, SLIP_ENDS, mode, u, model, zeta, rho, nu, gamma,
                       zkind, zpar, out)
        for j in range(5):
            y[j] = out[j]
        y[4] = 0.0
        remaining -= theta
        counts[0] += 1
        mode = mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
        log_event(elog, counts, t0 + hs - remaining, 0)
        if mode != 0:
            counts[1] += 1
            log_event(elog, counts, t0 + hs - remaining, mode)
        if remaining <= 0.0:
            return mode
    # Chattering guard: more events than MAX_EVENTS_PER_STEP in one step; finish the step.
    counts[2] += 1
    rk4_cold(y, remaining, mode, u, model, zeta, rho, nu, gamma, zkind, zpar, out)
    for j in range(5):
        y[j] = out[j]
    if mode == 0:
        y[4] = 0.0
    return mode


@njit(cache=True)
def advance(y, mode, t0, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, work, counts,
            elog):
    """One control period dt from t0 with torque u held (zero-order hold), nsub RK4 substeps.

    A constant surface goes to a compiled copy of the substeps that has z0 as a constant of the
    derivative (surface_z with a float zpar): the same operations, about 25 % faster with rk4
    inlined into step.
    """
    if zkind == Z_CONSTANT:
        return substeps(y, mode, t0, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar[0],
                        work, counts, elog)
    return substeps(y, mode, t0, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, work,
                    counts, elog)


@njit(cache=True)
def substeps(y, mode, t0, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, work, counts,
             elog):
    hs = dt / nsub
    for k in range(nsub):
        mode = step(y, mode, t0 + k * hs, hs, u, model, zeta, rho, nu, gamma, zkind, zpar, work,
                    counts, elog)
    return mode


@njit(cache=True)
def initial_mode(y, u, zeta, rho, nu, gamma, zkind, zpar):
    if nu <= 0.0 or y[4] != 0.0:
        return 0 if y[4] == 0.0 else (1 if y[4] > 0.0 else -1)
    return mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)


@njit(cache=True)
def run_exact_pid(y, n_periods, dt, nsub, k1, k2, k3, umax, model, zeta, rho, nu, gamma,
                  zkind, zpar, out_states, out_u, out_mode, counts, elog):
    """Run the closed loop with the noise-free state: u_i = k1 alpha_i + k2 alpha'_i + k3 A_i.

    A_i is the controller's trapezoidal integral of the sampled alpha (starting at y[0]).
    Rows of out_states hold the state at t_i (row n_periods: the final state).
    """
    work = np.empty((2, 5))
    a_ctrl = y[0]
    alpha_prev = y[1]
    mode = 0
    for i in range(n_periods):
        if i > 0:
            a_ctrl += 0.5 * dt * (alpha_prev + y[1])
            alpha_prev = y[1]
        u = k1 * y[1] + k2 * y[2] + k3 * a_ctrl
        if umax > 0.0:
            u = min(max(u, -umax), umax)
        if i == 0:
            mode = initial_mode(y, u, zeta, rho, nu, gamma, zkind, zpar)
        for j in range(5):
            out_states[i, j] = y[j]
        out_u[i] = u
        out_mode[i] = mode
        mode = advance(y, mode, i * dt, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar,
                       work, counts, elog)
    for j in range(5):
        out_states[n_periods, j] = y[j]
    out_mode[n_periods] = mode
    return mode
