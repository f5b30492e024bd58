"""The dwell-time law, part 2b: the closed forms (wip_core.analysis.dwell_law's layer 2).

Kac's identity (``kac_mean``), the random walk through the layer (``walk_mean``,
``walk_pmf``, ``entry_density``), the geometric limit (``geometric_q_*``), the kicks of the
noisy linearised loop (``kicks``) and the noise-free crossing (``crossing``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy import stats as _st

from wip_core import params
from wip_core.compiled.jit import njit

from .linear import (C_APLUS, C_FALL, C_FU, C_K1, C_K2, C_K3, C_NU, C_UMAX, Linear,
                     check_supported, coefficient_vector, linearise, stop_beta_ddot)
from .reduced import (advance_linear)


def kac_mean(samples_in_layer: float, entries: float) -> float:
    """Mean visit length (samples) = samples in the layer / entries into it (exact ratio)."""
    return samples_in_layer / entries if entries > 0 else math.nan


def expected_min_abs(w2: float, mu: float, sd: float) -> float:
    """E[min(|D|, w2)] for D ~ N(mu, sd^2) (sd = 0: min(|mu|, w2)) = int_0^w2 P(|D| > x) dx."""
    if sd <= 0.0:
        return min(abs(mu), w2)

    def g(z):           # an antiderivative: d/dz (z Phi(z) + phi(z)) = Phi(z)
        return z * _st.norm.cdf(z) + _st.norm.pdf(z)

    def tail(a, m):     # int_0^a P(D > x) dx for D ~ N(m, sd^2)
        return sd * (g(m / sd) - g((m - a) / sd))
    return tail(w2, mu) + tail(w2, -mu)


def walk_mean(w: float, mu: float, sd: float) -> float:
    """Mean samples per visit to (-w, w): 2 w / E[min(|D|, 2 w)].

    The walk has drift mu and N(mu, sd^2) increments D and passes through the layer far from
    its start.

    Exact for any stationary increments (the occupation density of a drifting walk is flat,
    1/|mu|, by the renewal theorem; entries = density x E[min(|D|, 2 w)]); the Gaussian form
    of D is the approximation. Limits: 2 w / |mu| without kicks, -> 1 as sd >> w.
    """
    if not (w > 0 and math.isfinite(w)):
        raise ValueError(f"layer width w = {w!r} must be a finite number > 0")
    e = expected_min_abs(2.0 * w, mu, sd)
    return 2.0 * w / e if e > 0 else math.inf


def entry_density(x, w: float, mu: float, sd: float) -> np.ndarray:
    """Density of the entry point x in (-w, w) for the walk of walk_mean.

    The flux P(x - D outside the layer), normalised (mass at the edges when sd << w).
    """
    x = np.asarray(x, dtype=float)
    if sd <= 0.0:
        raise ValueError("entry_density needs kicks (sd > 0); without them entry is at the edge")
    out = _st.norm.cdf((x - w - mu) / sd) + _st.norm.sf((x + w - mu) / sd)
    return out / expected_min_abs(2.0 * w, mu, sd)


def walk_pmf(w: float, mu: float, sd: float, n_max: int = 5, panels: int | None = None
             ) -> np.ndarray:
    """Return P(n = 1..n_max) of the walk's visit lengths (iid Gaussian kicks).

    The first passage out of (-w, w) from the entry density, by a Nystrom discretisation of
    the kernel f_D(y - x) on the layer (composite 8-point Gauss-Legendre, panels no wider
    than sd/2).
    """
    if sd <= 0.0:
        n = int(math.floor(2.0 * w / abs(mu))) if mu != 0 else 0
        out = np.zeros(n_max)
        if 1 <= n <= n_max:
            out[n - 1] = 1.0
        return out
    m = panels or int(min(600, max(8, math.ceil(4.0 * w / sd))))
    g, gw = np.polynomial.legendre.leggauss(8)
    edges = np.linspace(-w, w, m + 1)
    half = 0.5 * (edges[1:] - edges[:-1])
    mid = 0.5 * (edges[1:] + edges[:-1])
    x = (mid[:, None] + half[:, None] * g[None, :]).ravel()
    wt = (half[:, None] * gw[None, :]).ravel()
    K = _st.norm.pdf((x[None, :] - x[:, None] - mu) / sd) / sd * wt[None, :]
    v = entry_density(x, w, mu, sd) * wt          # row vector: mass at each node
    surv = [float(v.sum())]
    for _ in range(n_max):
        v = v @ K
        surv.append(float(v.sum()))
    surv = np.array(surv)
    return surv[:-1] - surv[1:]


def geometric_q_walk(w: float, mu: float, sd: float) -> float:
    """Chance to stay in the layer per sample when the kicks are much wider than it.

    q = P(|x + D| < w) at x = 0, ~ 2 w f_D(0). The visits are then geometric(1 - q).
    """
    return float(_st.norm.cdf((w - mu) / sd) - _st.norm.cdf((-w - mu) / sd))


def geometric_q_measured(w: float, b: float) -> float:
    """Chance that the measured rate beta' + e, e ~ U(-b, b), is inside (-w, w).

    While |beta'| <= b - w: q = w / b, independent per sample: geometric(1 - q) visits.
    """
    return min(1.0, w / b)


@dataclass(frozen=True)
class Kicks:
    """Per-period increment D of beta' in the noisy linearised loop.

    The wheel rolls forward on the branch: D = mu + noise, sd its standard deviation, acf
    its autocorrelation at lags 1.., sd_long the long-run rate (sqrt of the sum over all
    lags of the autocovariance), force_sd the standard deviation of the free contact force
    2 rho D / dt, radius the loop's spectral radius.
    """

    mu: float
    sd: float
    acf: tuple
    sd_long: float
    force_sd: float
    radius: float


def kicks(cfg: params.Config, lin: Linear | None = None, lags: int = 400) -> Kicks:
    """Derive the kick distribution from the linearised observer and PID (additive errors).

    Errors e0 (gyro), e1 (a2), e2 (b2) uniform in (-b, b), variance b^2/3; the observer's
    alpha_hat = alpha + sa e1 + sb e2 (the small-angle sensitivities), the gyro alpha' + e0;
    the PID u_i = k1 alpha_hat_i + k2 gyro_i + k3 A_i, A_i = A_{i-1} + dt (alpha_hat_{i-1} +
    alpha_hat_i)/2; the plant held over the period (exact, expm). Stationary covariance by the
    discrete Lyapunov equation; D = beta'(t_{i+1}) - beta'(t_i). Relative errors and the
    ideal sensors: no kicks at the stop (sd = 0).
    """
    cfg = params.config(cfg)
    lin = lin or linearise(cfg)
    dt = float(cfg.dt)
    mu = stop_beta_ddot(cfg) * dt
    k1, k2, k3 = cfg.k1, cfg.k2, cfg.k3
    b = float(cfg.sensors.error_bound) if cfg.sensors.model == "paper_additive" else 0.0
    if cfg.observer.method == "exact":
        b_obs = 0.0
    else:
        b_obs = b
    Ac = np.zeros((4, 4))                 # (alpha, alpha', beta', u); u held
    Ac[0, 1] = 1.0
    Ac[1, 0], Ac[1, 3] = lin.lr, lin.au
    Ac[2, 0], Ac[2, 3] = lin.ba, lin.bu
    E = scipy.linalg.expm(Ac * dt)
    Ad, Bd, Hb, Db = E[:2, :2], E[:2, 3], E[2, :2], E[2, 3]
    # X = (alpha_i, alpha'_i, A_{i-1}, alpha_hat_{i-1}); eps = (e0, n), n = sa e1 + sb e2
    uX = np.array([k1 + k3 * dt / 2, k2, k3, k3 * dt / 2])
    ue = np.array([k2, k1 + k3 * dt / 2])
    M = np.zeros((4, 4))
    N = np.zeros((4, 2))
    M[:2, :2] = Ad
    M[:2] += np.outer(Bd, uX)
    N[:2] += np.outer(Bd, ue)
    M[2] = [dt / 2, 0, 1, dt / 2]
    N[2] = [0, dt / 2]
    M[3] = [1, 0, 0, 0]
    N[3] = [0, 1]
    var = b_obs * b_obs / 3.0
    Q = np.diag([var, (lin.sa ** 2 + lin.sb ** 2) * var])
    radius = float(np.max(np.abs(np.linalg.eigvals(M))))
    if var == 0.0:
        return Kicks(mu, 0.0, (), 0.0, 0.0, radius)
    P = scipy.linalg.solve_discrete_lyapunov(M, N @ Q @ N.T)
    H = np.array([Hb[0], Hb[1], 0.0, 0.0]) + Db * uX
    J = Db * ue
    c0 = float(H @ P @ H + J @ Q @ J)
    G = M @ P @ H + N @ Q @ J
    acov = []
    Mk = np.eye(4)
    for _ in range(lags):
        acov.append(float(H @ Mk @ G))
        Mk = M @ Mk
    acov = np.array(acov)
    long = c0 + 2.0 * float(H @ np.linalg.solve(np.eye(4) - M, G))
    sd = math.sqrt(c0)
    return Kicks(mu, sd, tuple(float(a) for a in acov[:10] / c0), math.sqrt(max(long, 0.0)),
                 2.0 * lin.rho * sd / dt, radius)


@njit(cache=True)
def _after_stop(cf, dt, phase, w, nsub, max_periods, out):
    """Run the noise-free linearised loop from the stop on the branch.

    alpha = alpha' = 0, u* held, the stop `phase` after the last sample: out = (breakaway
    time, exit time at beta' = -w), both measured from the stop; inf if it stays stuck or
    never leaves.
    """
    out[0] = math.inf
    out[1] = math.inf
    u_star = cf[C_K3] * cf[C_APLUS]
    a_ctrl = cf[C_APLUS]
    y = np.zeros(3)
    ytry = np.zeros(3)
    events = np.zeros(2, np.int64)
    f = cf[C_FU] * u_star
    mode = 0 if abs(f) <= cf[C_NU] else -1
    if mode != 0:
        out[0] = 0.0
    u = u_star
    t = 0.0                 # time since the stop
    span = dt - phase       # the rest of the period in which the wheel stopped
    ahat_prev = 0.0
    for _k in range(max_periods):
        y0 = y.copy()
        m0 = mode
        ytry[:] = y0
        m1 = advance_linear(ytry, m0, u, span, cf, nsub, events)
        if out[0] == math.inf and m0 == 0 and m1 != 0:
            lo, hi = 0.0, span
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                ytry[:] = y0
                if advance_linear(ytry, m0, u, mid, cf, nsub, events) == 0:
                    lo = mid
                else:
                    hi = mid
            out[0] = t + hi
        ytry[:] = y0
        advance_linear(ytry, m0, u, span, cf, nsub, events)
        if ytry[2] <= -w:
            lo, hi = 0.0, span
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                ytry[:] = y0
                advance_linear(ytry, m0, u, mid, cf, nsub, events)
                if ytry[2] > -w:
                    lo = mid
                else:
                    hi = mid
            out[1] = t + hi
            return
        y[:] = ytry
        mode = m1
        t += span
        span = dt
        # the sample: exact noise-free estimate, the PID
        a_ctrl += 0.5 * dt * (ahat_prev + y[0])
        ahat_prev = y[0]
        u = cf[C_K1] * y[0] + cf[C_K2] * y[1] + cf[C_K3] * a_ctrl
        if cf[C_UMAX] > 0.0:
            u = min(max(u, -cf[C_UMAX]), cf[C_UMAX])
        if not abs(y[0]) <= cf[C_FALL]:
            return


@dataclass(frozen=True)
class Crossing:
    """The noise-free crossing of (-w, w) (relative errors vanish there).

    Times in model units: decel = w/|beta''| (closed form) from beta' = w to the stop; stick
    from the stop to the breakaway; reverse from the breakaway to beta' = -w; total their
    sum. All averaged over the stop's phase within the control period unless one phase is
    given; samples: the expected number of samples in the layer (the visit length the Monte
    Carlo counts).
    """

    width: float
    dt: float
    beta_ddot: float
    decel: float
    stick: float
    reverse: float
    total: float
    samples: float

    @property
    def mean_time(self) -> float:
        return self.samples * self.dt


def crossing(cfg: params.Config, w: float, phase: float | None = None, n_phases: int = 64,
             max_time: float = 1000.0) -> Crossing:
    """Deterministic crossing time of the layer |beta'| < w, from the closed-form stop."""
    cfg = params.config(cfg)
    check_supported(cfg)
    if not (w > 0 and math.isfinite(w)):
        raise ValueError(f"layer width w = {w!r} must be a finite number > 0")
    dt = float(cfg.dt)
    cf = coefficient_vector(cfg)
    bdd = stop_beta_ddot(cfg)
    decel = w / abs(bdd)
    nsub = max(8, int(math.ceil(dt / 0.0125)))
    if phase is not None:
        phases = [float(phase)]
    else:
        phases = list((np.arange(n_phases) + 0.5) / n_phases * dt)
    out = np.zeros(2)
    st, tot, smp = [], [], []
    for ph in phases:
        if not 0.0 <= ph < dt:
            raise ValueError(f"phase {ph!r} must lie in [0, dt)")
        _after_stop(cf, dt, ph, w, nsub, int(max_time / dt), out)
        st.append(out[0])
        tot.append(decel + out[1])
        # samples at k dt strictly inside (t_stop - decel, t_stop + after), t_stop = ph
        t_in, t_out = ph - decel, ph + out[1]
        if math.isfinite(t_out):
            n = math.ceil(t_out / dt - 1e-12) - math.floor(t_in / dt + 1e-12) - 1
        else:
            n = math.inf
        smp.append(n)
    stick = float(np.mean(st))
    total = float(np.mean(tot))
    return Crossing(w, dt, bdd, decel, stick, total - decel - stick, total, float(np.mean(smp)))
