"""The dwell-time law, part 2a: the linear loop's per-period solution, compiled.

The closed form per contact mode (cosh/sinh per period, ``mode_solution``), the stops and
breakaways located within the period (``advance_linear``), the observer's view of it
(``observe``) and the reduced model's trajectories (``reduced_trajectory``, ``reduced_batch``).
"""
from __future__ import annotations

import math

import numpy as np

from wip_core.analysis.dwell import dwell_update
from wip_core.compiled.jit import njit, prange

from .linear import (C_AN, C_AU, C_BA, C_BB, C_BN, C_BSQ, C_BU, C_FA, C_FALL, C_FU, C_K1, C_K2,
                     C_K3, C_LB, C_LR, C_LS, C_NU, C_SU, C_THR, C_UMAX)


@njit(cache=True)
def mode_solution(t, a0, ad0, lam2, q):
    """Solve alpha'' = lam2 alpha + q from (a0, ad0): (alpha(t), alpha'(t), int_0^t alpha)."""
    if lam2 > 0.0:
        lam = math.sqrt(lam2)
        c = math.cosh(lam * t)
        s = math.sinh(lam * t)
        pp = q / lam2
        return (-pp + (a0 + pp) * c + ad0 / lam * s, lam * (a0 + pp) * s + ad0 * c,
                -pp * t + (a0 + pp) * s / lam + ad0 * (c - 1.0) / lam2)
    if lam2 < 0.0:
        om = math.sqrt(-lam2)
        c = math.cos(om * t)
        s = math.sin(om * t)
        pp = q / lam2
        return (-pp + (a0 + pp) * c + ad0 / om * s, -om * (a0 + pp) * s + ad0 * c,
                -pp * t + (a0 + pp) * s / om + ad0 * (1.0 - c) / (om * om))
    return (a0 + ad0 * t + 0.5 * q * t * t, ad0 + q * t,
            a0 * t + 0.5 * ad0 * t * t + q * t * t * t / 6.0)


@njit(cache=True)
def _rolling_rate(t, y, u, sig, cf, lr, ba):
    al, ad, ia = mode_solution(t, y[0], y[1], lr, cf[C_AU] * u + cf[C_AN] * sig)
    return y[2] + (cf[C_BU] * u + cf[C_BN] * sig) * t + ba * ia


@njit(cache=True)
def _stuck_force(t, y, u, cf):
    al, ad, ia = mode_solution(t, y[0], y[1], cf[C_LS], cf[C_SU] * u)
    return cf[C_FA] * al + cf[C_FU] * u


@njit(cache=True)
def _first_crossing(kind, rem, y, u, sig, cf, lr, ba, level, nsub):
    """Find the first t in (0, rem] where the mode's event function crosses.

    kind 0 rolling (sig * (beta' - level) <= 0), kind 1 stuck (|f| > nu); -1 if none.
    A grid of nsub points, then bisection.
    """
    prev = 0.0
    for k in range(1, nsub + 1):
        tk = rem * k / nsub
        if kind == 0:
            hit = sig * (_rolling_rate(tk, y, u, sig, cf, lr, ba) - level) <= 0.0
        else:
            hit = abs(_stuck_force(tk, y, u, cf)) > cf[C_NU]
        if hit:
            lo, hi = prev, tk
            for _ in range(60):
                m = 0.5 * (lo + hi)
                if kind == 0:
                    ok = sig * (_rolling_rate(m, y, u, sig, cf, lr, ba) - level) > 0.0
                else:
                    ok = abs(_stuck_force(m, y, u, cf)) <= cf[C_NU]
                if ok:
                    lo = m
                else:
                    hi = m
            return hi
        prev = tk
    return -1.0


@njit(cache=True)
def advance_linear(y, mode, u, dt, cf, nsub, events):
    """One period of the linearised plant with u held; y = (alpha, alpha', beta') in place.

    Stops (beta' reaches 0), sticking (|f| <= nu), reversals and breakaways (|f| > nu) are
    located within the period; events[0] += stops, events[1] += breakaways. Returns the mode.
    """
    nu = cf[C_NU]
    t = 0.0
    bsq = min(y[2] * y[2], cf[C_BSQ])
    lr = cf[C_LR] + cf[C_LB] * bsq
    ba = cf[C_BA] + cf[C_BB] * bsq
    for _ev in range(16):
        rem = dt - t
        if rem <= 0.0:
            break
        if mode != 0:
            sig = float(mode)
            hit = _first_crossing(0, rem, y, u, sig, cf, lr, ba, 0.0, nsub)
            span = rem if hit < 0.0 else hit
            al, ad, ia = mode_solution(span, y[0], y[1], lr, cf[C_AU] * u + cf[C_AN] * sig)
            y[2] = y[2] + (cf[C_BU] * u + cf[C_BN] * sig) * span + ba * ia
            y[0], y[1] = al, ad
            if hit < 0.0:
                return mode
            y[2] = 0.0
            t += hit
            events[0] += 1
            lr, ba = cf[C_LR], cf[C_BA]
            f = cf[C_FA] * y[0] + cf[C_FU] * u
            if abs(f) <= nu:
                mode = 0
            else:
                mode = -int(sig)       # it stopped decelerating: |f| > nu reverses it
        else:
            f0 = cf[C_FA] * y[0] + cf[C_FU] * u
            if abs(f0) > nu:
                mode = 1 if f0 > 0.0 else -1
                events[1] += 1
                continue
            hit = _first_crossing(1, rem, y, u, 0.0, cf, lr, ba, 0.0, nsub)
            span = rem if hit < 0.0 else hit
            al, ad, ia = mode_solution(span, y[0], y[1], cf[C_LS], cf[C_SU] * u)
            y[0], y[1] = al, ad
            if hit < 0.0:
                return mode
            t += hit
            f = cf[C_FA] * y[0] + cf[C_FU] * u
            mode = 1 if f > 0.0 else -1
            events[1] += 1
    return mode


@njit(cache=True)
def sample_accel(y, mode, u_held, cf):
    """(alpha'', beta'') at the sample under the held torque, first order."""
    if mode == 0:
        return cf[C_LS] * y[0] + cf[C_SU] * u_held, 0.0
    sig = float(mode)
    b2 = min(y[2] * y[2], cf[C_BSQ])
    return ((cf[C_LR] + cf[C_LB] * b2) * y[0] + cf[C_AU] * u_held + cf[C_AN] * sig,
            (cf[C_BA] + cf[C_BB] * b2) * y[0] + cf[C_BU] * u_held + cf[C_BN] * sig)


@njit(cache=True)
def observe(y, add, bdd, kind, bound, exact, cf, rho, out):
    """Read the sensors with the paper errors and invert the readings, linearised.

    out = (alpha_hat, gyro, measured rate). kind 0 ideal, 1 relative on the caption's
    channels (b2 exact), 2 additive, 3 relative on every channel: five draws per sample as the
    core's sensors (gyro, a2, b2, encoder angle, encoder rate; drawn if unused). Contact
    hypothesis: the sign of the measured rate, stuck when |rate| <= observer.stick_threshold.
    Slipping: alpha_hat solves the first-order equations of that contact mode for (alpha, u)
    at the measured rate (d = a2 - gamma = alpha'', b2 = beta''). Stuck (beta'' = 0): the
    first-order information is gone, b2 = alpha'' sin(alpha)/rho is second order, and
    alpha_hat = atan(rho b2 / d) clipped to the stick layer (docs/observer.md).
    """
    d = add
    b2 = bdd
    d2 = add * math.cos(y[0])                     # second-order readings (stuck hypothesis)
    b22 = bdd + add * math.sin(y[0]) / rho
    g = y[1]
    rate = y[2]
    if kind != 0:
        e0 = np.random.uniform(-bound, bound)
        e1 = np.random.uniform(-bound, bound)
        e2 = np.random.uniform(-bound, bound)
        np.random.uniform(-bound, bound)        # the encoder angle (unused on level ground)
        e4 = np.random.uniform(-bound, bound)
        if kind == 1 or kind == 3:
            g *= 1.0 + e0
            d *= 1.0 + e1
            d2 *= 1.0 + e1
            if kind == 3:
                b2 *= 1.0 + e2
                b22 *= 1.0 + e2
            rate *= 1.0 + e4
        else:
            g += e0
            d += e1
            d2 += e1
            b2 += e2
            b22 += e2
            rate += e4
    out[1] = g
    out[2] = rate
    if exact:
        out[0] = y[0]
        out[1] = y[1]
        return
    lr = cf[C_LR]
    ba = cf[C_BA]
    if abs(rate) <= cf[C_THR]:
        den = cf[C_BU] * lr - cf[C_AU] * ba
        sa = cf[C_BU] / den
        sn = abs((cf[C_AU] * cf[C_BN] - cf[C_BU] * cf[C_AN]) / den)
        a = math.atan(rho * b22 / d2) if d2 != 0.0 else 0.0
        out[0] = min(max(a, sa * d - sn), sa * d + sn)
        return
    h = 1.0 if rate > 0.0 else -1.0
    r2 = min(rate * rate, cf[C_BSQ])
    lr += cf[C_LB] * r2
    ba += cf[C_BB] * r2
    den = cf[C_BU] * lr - cf[C_AU] * ba
    out[0] = (cf[C_BU] * (d - cf[C_AN] * h) - cf[C_AU] * (b2 - cf[C_BN] * h)) / den


@njit(cache=True)
def reduced_trajectory(y0, A0, n_periods, dt, nsub, cf, rho, kind, bound, exact, seed, widths,
                       lmax,
                       sums_t, cnts_t, hist_t, sums_o, cnts_o, hist_o, info):
    """Run one trajectory of the reduced model.

    The Monte Carlo engine's sample order and visit bookkeeping; info: [periods, fallen,
    stops, breakaways].
    """
    np.random.seed(seed)
    nw = widths.shape[0]
    run_t = np.zeros(nw, np.int64)
    run_o = np.zeros(nw, np.int64)
    cens_t = np.zeros(nw, np.bool_)
    cens_o = np.zeros(nw, np.bool_)
    y = y0.copy()
    mode = 0 if y[2] == 0.0 else (1 if y[2] > 0.0 else -1)
    obs = np.empty(3)
    events = np.zeros(2, np.int64)
    u_held = 0.0
    a_ctrl = A0
    ahat_prev = 0.0
    have_prev = False
    fallen = 0
    done = 0
    for i in range(n_periods + 1):
        add, bdd = sample_accel(y, mode, u_held, cf)
        observe(y, add, bdd, kind, bound, exact, cf, rho, obs)
        if have_prev:
            a_ctrl += 0.5 * dt * (ahat_prev + obs[0])
        ahat_prev = obs[0]
        have_prev = True
        u = cf[C_K1] * obs[0] + cf[C_K2] * obs[1] + cf[C_K3] * a_ctrl
        if cf[C_UMAX] > 0.0:
            u = min(max(u, -cf[C_UMAX]), cf[C_UMAX])
        dwell_update(y[2], i, widths, run_t, cens_t, sums_t, cnts_t, hist_t, lmax)
        dwell_update(obs[2], i, widths, run_o, cens_o, sums_o, cnts_o, hist_o, lmax)
        if not (abs(y[0]) <= cf[C_FALL]) or not (math.isfinite(y[1]) and math.isfinite(y[2])):
            fallen = 1
            break
        if i == n_periods:
            break
        mode = advance_linear(y, mode, u, dt, cf, nsub, events)
        u_held = u
        done += 1
    info[0] = done
    info[1] = fallen
    info[2] = events[0]
    info[3] = events[1]


@njit(parallel=True, cache=True)
def reduced_batch(y0, A0, n_periods, dt, nsub, cf, rho, kind, bound, exact, seeds, widths, lmax,
                  sums_t, cnts_t, hist_t, sums_o, cnts_o, hist_o, info):
    for j in prange(seeds.shape[0]):
        reduced_trajectory(y0, A0, n_periods, dt, nsub, cf, rho, kind, bound, exact, seeds[j],
                           widths, lmax, sums_t[j], cnts_t[j], hist_t[j], sums_o[j],
                           cnts_o[j], hist_o[j], info[j])
