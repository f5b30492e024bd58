"""The dwell-time law: how long the wheel stays in the layer |beta'| < w (docs/analysis.md).

The paper's section 5 asserts a mean time of 2 dt near the upright position. The derivation
in docs/analysis.md replaces it by a law with three layers, all built here from the model's
own equations (no number is taken from a Monte Carlo run):

1. The identity every estimate rests on (renewal-reward / Kac): the mean visit length is
   E[samples in the layer] / E[entries into it] = 1 / <P(exit at the next sample)>, the exit
   chance averaged over where the process sits in the layer. The paper's 2 dt is the case
   P(exit) = 1/2 everywhere.
2. Closed forms (exact for the idealised processes named, the limits the tests pin):
   * ``crossing``: the noise-free crossing (relative errors vanish at beta' = 0): the wheel
     decelerates through (0, w) at the closed-form beta'' = -nu rho / ((zeta+2) rho^2 + zeta)
     (time w/|beta''|), stops, sticks while the unstable stuck loop grows until the contact
     needs more than nu, then breaks away backwards and leaves through -w. The stick and the
     backward exit come from the linearised loop, in closed form per period.
   * ``walk_mean``: a random walk with drift mu and stationary increments D passing through
     (-w, w) (far from its start) spends on average n = 2 w / E[min(|D|, 2 w)] samples per
     visit (renewal theorem: its occupation density is flat, 1/|mu|, whatever the increments'
     correlation); n -> 2 w / |mu| as the kicks vanish and n -> 1 as they grow beyond w.
     ``walk_pmf`` gives the visit-length distribution (iid Gaussian kicks, entered with the
     flux density ``entry_density``: concentrated at the edges when the kicks are small).
   * ``geometric``: the paper's limit: P(n) = (1-q) q^(n-1) when each sample is in the layer
     with the same chance q whatever came before: for a walk with kicks much wider than the
     layer q = 2 w f_D(0); for the measured rate beta' + e, e ~ U(-b, b) with b >> |beta'|,
     q = w / b. It is geometric(1/2) (mean 2 dt) only where q = 1/2.
   * ``kicks``: the per-period increment of beta' of the noisy linearised loop (drift and
     standard deviation, its autocorrelation): the paper's additive sensor errors reach the
     torque through the observer's small-angle sensitivities and the PID.
3. ``predict``: the reduced model, the same loop linearised in alpha, alpha' and the errors
   but keeping what the closed forms leave out: the stick-slip contact at beta' = 0 (stops,
   sticking, breakaways, located within the period), the contact hypothesis the observer
   takes from the sign of the measured rate, the kicks' correlation through the loop, the
   slow drift of the PID's integral, beta'-dependent stiffness (the paper model's beta'^2
   term), and the Monte Carlo's protocol (initial state, duration, censoring). Its closed-form
   solution per contact mode (cosh/sinh per period) is integrated for many trajectories; the
   mean and P(n) carry their own statistical CI. It covers the engine's settings with the
   paper accelerometer, constant level ground, the 'inversion' or 'exact' observer and the
   paper sensor models.

Pure numpy/numba, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy import stats as _st

from . import dwell
from .dwell import dwell_update
from .jit import njit, prange
from . import kernel
from .model import MODEL_CODES, a_plus, branch_beta_ddot

# 1: the caption's channels (a2, gyro, encoder rate); 3: every channel (b2 and the angle too).
SENSOR_KINDS = {"ideal": 0, "paper_relative": 1, "paper_additive": 2, "paper_relative_all": 3}
RELATIVE = ("paper_relative", "paper_relative_all")
AGREE_REL = 0.10          # the tolerance: within 10 % of the measured mean ...
FD = 1e-6                 # central-difference step of the linearisation

# Indices of the coefficient vector handed to the compiled reduced model.
(C_LR, C_LB, C_AU, C_AN, C_BA, C_BB, C_BU, C_BN, C_LS, C_SU, C_FA, C_FU, C_NU,
 C_K1, C_K2, C_K3, C_UMAX, C_FALL, C_THR, C_APLUS, C_BSQ) = range(21)
NCOEF = 21


# ---------------------------------------------------------------------------------------
# 1. Linearisation of the model (its own equations, kernel.slip_accel / stick_accel_and_force)
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Linear:
    """First-order model about alpha = alpha' = 0 on level ground (dimensionless).

    Rolling wheel, friction sign sigma = sgn(beta'):
        alpha'' = (lr + lb beta'^2) alpha + au u + an sigma
        beta''  = (ba + bb beta'^2) alpha + bu u + bn sigma
    (lb, bb: the paper model's rho sin(alpha) beta'^2 term; 0 for no_beta_dot_sq).
    Stuck wheel: alpha'' = ls alpha + su u, and the force the contact must supply
    f = fa alpha + fu u (it sticks while |f| <= nu; rolling, beta'' = (f - nu sigma)/(2 rho)).
    Observer (paper accelerometer, the first-order inversion of these equations):
    alpha_hat = sa d + sb b2 + sn sigma_hyp, d = a2 - gamma, b2 = x''/r, sigma_hyp the
    contact hypothesis (sign of the measured rate).
    """

    lr: float
    lb: float
    au: float
    an: float
    ba: float
    bb: float
    bu: float
    bn: float
    ls: float
    su: float
    fa: float
    fu: float
    nu: float
    rho: float
    zeta: float
    gamma: float

    @property
    def det(self) -> float:
        return self.bu * self.lr - self.au * self.ba

    @property
    def sa(self) -> float:
        """Sensitivity d alpha_hat / d a2 (docs/observer.md: (1 + rho^2)/gamma)."""
        return self.bu / self.det

    @property
    def sb(self) -> float:
        """Sensitivity d alpha_hat / d b2 (docs/observer.md: rho (1+(zeta+2) rho^2/zeta)/gamma)."""
        return -self.au / self.det

    @property
    def sn(self) -> float:
        """alpha_hat per unit of the contact hypothesis (nu rho^2 / (zeta gamma))."""
        return (self.au * self.bn - self.bu * self.an) / self.det


def check_supported(p: dict) -> None:
    """Refuse, naming the parameter, what the law's linear model does not cover."""
    from .params import ParameterError
    if p["model"] not in ("paper", "no_beta_dot_sq"):
        raise ParameterError("model", p["model"], "'paper' or 'no_beta_dot_sq' for the dwell "
                             "law (the layer needs the soft-surface friction)")
    if p["nu"] <= 0.0:
        raise ParameterError("nu", p["nu"], "> 0 for the dwell law")
    if p["surface.kind"] != "constant" or p["surface.z0"] != 0.0:
        raise ParameterError("surface.kind", p["surface.kind"],
                             "'constant' with z0 = 0 (level ground) for the dwell law")
    if p["sensors.model"] not in SENSOR_KINDS:
        raise ParameterError("sensors.model", p["sensors.model"],
                             f"one of {sorted(SENSOR_KINDS)} for the dwell law")
    if p["sensors.accel_definition"] != "paper":
        raise ParameterError("sensors.accel_definition", p["sensors.accel_definition"],
                             "'paper' for the dwell law (its linear observer)")
    if p["observer.method"] not in ("inversion", "exact"):
        raise ParameterError("observer.method", p["observer.method"],
                             "'inversion' or 'exact' for the dwell law")
    if p["sensors.encoder.slip_ratio"] != 0.0 and p["sensors.encoder.slip_intervals"]:
        raise ParameterError("sensors.encoder.slip_intervals",
                             p["sensors.encoder.slip_intervals"], "[] for the dwell law")


def linearise(p: dict) -> Linear:
    """Central differences of the kernel's accelerations about the upright, wheel at rest."""
    code = MODEL_CODES[p["model"]]
    zeta, rho, nu, gamma = float(p["zeta"]), float(p["rho"]), float(p["nu"]), float(p["gamma"])

    def roll(al, a, b, u, sig):
        return np.array(kernel.slip_accel(code, al, a, b, u, sig, zeta, rho, nu, gamma, 0.0))

    def stuck(al, u):
        return np.array(kernel.stick_accel_and_force(al, 0.0, u, zeta, rho, gamma, 0.0))

    h = FD
    d_al = (roll(h, 0, 0, 0, 0.0) - roll(-h, 0, 0, 0, 0.0)) / (2 * h)
    d_al1 = (roll(h, 0, 1.0, 0, 0.0) - roll(-h, 0, 1.0, 0, 0.0)) / (2 * h)
    d_u = (roll(0, 0, 0, h, 0.0) - roll(0, 0, 0, -h, 0.0)) / (2 * h)
    d_sig = (roll(0, 0, 0, 0, 1.0) - roll(0, 0, 0, 0, -1.0)) / 2.0
    s_al = (stuck(h, 0) - stuck(-h, 0)) / (2 * h)
    s_u = (stuck(0, h) - stuck(0, -h)) / (2 * h)
    f = float
    return Linear(lr=f(d_al[0]), lb=f(d_al1[0] - d_al[0]), au=f(d_u[0]), an=f(d_sig[0]),
                  ba=f(d_al[1]), bb=f(d_al1[1] - d_al[1]), bu=f(d_u[1]), bn=f(d_sig[1]),
                  ls=f(s_al[0]), su=f(s_u[0]), fa=f(s_al[1]), fu=f(s_u[1]),
                  nu=nu, rho=rho, zeta=zeta, gamma=gamma)


def stop_beta_ddot(p: dict) -> float:
    """Return beta'' of the wheel rolling forward on the alpha = 0 branch (closed form)."""
    return branch_beta_ddot(p, 1)


def coefficient_vector(p: dict, lin: Linear | None = None) -> np.ndarray:
    lin = lin or linearise(p)
    cf = np.zeros(NCOEF)
    cf[C_LR], cf[C_LB], cf[C_AU], cf[C_AN] = lin.lr, lin.lb, lin.au, lin.an
    cf[C_BA], cf[C_BB], cf[C_BU], cf[C_BN] = lin.ba, lin.bb, lin.bu, lin.bn
    cf[C_LS], cf[C_SU], cf[C_FA], cf[C_FU], cf[C_NU] = lin.ls, lin.su, lin.fa, lin.fu, lin.nu
    cf[C_K1], cf[C_K2], cf[C_K3] = p["k1"], p["k2"], p["k3"]
    cf[C_UMAX], cf[C_FALL] = p["torque_limit"], p["fall_limit"]
    cf[C_THR] = p["observer.stick_threshold"]
    cf[C_APLUS] = a_plus(p)
    # The beta'^2 stiffness correction is followed up to rho beta'^2 = gamma / 2, where the
    # first-order inversion's noise gain has doubled (it is singular at rho beta'^2 = gamma);
    # beyond, the coefficients are frozen (far from the layer; see docs/analysis.md).
    cf[C_BSQ] = 0.5 * lin.gamma / lin.rho
    return cf


# ---------------------------------------------------------------------------------------
# 2a. The linear loop's per-period solution (closed form per contact mode)
# ---------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------
# 2b. Closed forms
# ---------------------------------------------------------------------------------------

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


def kicks(p: dict, lin: Linear | None = None, lags: int = 400) -> Kicks:
    """Derive the kick distribution from the linearised observer and PID (additive errors).

    Errors e0 (gyro), e1 (a2), e2 (b2) uniform in (-b, b), variance b^2/3; the observer's
    alpha_hat = alpha + sa e1 + sb e2 (the small-angle sensitivities), the gyro alpha' + e0;
    the PID u_i = k1 alpha_hat_i + k2 gyro_i + k3 A_i, A_i = A_{i-1} + dt (alpha_hat_{i-1} +
    alpha_hat_i)/2; the plant held over the period (exact, expm). Stationary covariance by the
    discrete Lyapunov equation; D = beta'(t_{i+1}) - beta'(t_i). Relative errors and the
    ideal sensors: no kicks at the stop (sd = 0).
    """
    lin = lin or linearise(p)
    dt = float(p["dt"])
    mu = stop_beta_ddot(p) * dt
    k1, k2, k3 = p["k1"], p["k2"], p["k3"]
    b = float(p["sensors.error_bound"]) if p["sensors.model"] == "paper_additive" else 0.0
    if p["observer.method"] == "exact":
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


def crossing(p: dict, w: float, phase: float | None = None, n_phases: int = 64,
             max_time: float = 1000.0) -> Crossing:
    """Deterministic crossing time of the layer |beta'| < w, from the closed-form stop."""
    check_supported(p)
    if not (w > 0 and math.isfinite(w)):
        raise ValueError(f"layer width w = {w!r} must be a finite number > 0")
    dt = float(p["dt"])
    cf = coefficient_vector(p)
    bdd = stop_beta_ddot(p)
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


# ---------------------------------------------------------------------------------------
# 3. The prediction: the reduced model, with the closed form of its regime beside it
# ---------------------------------------------------------------------------------------

PMF_N = 5     # P(n = 1..PMF_N) is reported


@dataclass(frozen=True)
class Prediction:
    """The law's prediction for one layer width and one source of beta'.

    mean_samples / ci_samples: the reduced model's mean visit length (samples) and its own
    95 % CI (cluster, over its trajectories); pmf: P(n = 1..5) of its complete visits;
    closed_form_samples: the closed form of the regime (the deterministic crossing for
    relative errors, walk_mean for additive ones; NaN for the observed beta'); regime: the
    mechanism in words.
    """

    width: float
    source: str
    dt: float
    mean_samples: float
    ci_samples: tuple
    pmf: tuple
    visits: int
    closed_form_samples: float
    regime: str
    trajectories: int
    fallen: int
    extra: dict = field(default_factory=dict)

    @property
    def mean_time(self) -> float:
        return self.mean_samples * self.dt

    @property
    def ci_time(self) -> tuple:
        return (self.ci_samples[0] * self.dt, self.ci_samples[1] * self.dt)

    @property
    def closed_form_time(self) -> float:
        return self.closed_form_samples * self.dt

    def agrees(self, measured: dwell.DwellStats, rel: float = AGREE_REL) -> bool | None:
        """Test the prediction against a measurement (the issue's test).

        True when the predicted mean lies inside the measured CI or within rel of the
        measured mean; None where the measurement has fewer than 2 visits or no CI.
        """
        lo, hi = measured.ci_samples
        m = measured.mean_samples
        if measured.n_visits < 2 or not (math.isfinite(lo) and math.isfinite(hi)):
            return None
        if not math.isfinite(self.mean_samples):
            return False
        return bool(lo <= self.mean_samples <= hi or abs(self.mean_samples - m) <= rel * m)

    def verdict(self, measured: dwell.DwellStats) -> str:
        a = self.agrees(measured)
        pred = (f"law {self.mean_time:.4g} ({self.regime}) vs measured {measured.mean_time:.4g}"
                f" (CI {measured.ci_time[0]:.4g}..{measured.ci_time[1]:.4g})")
        if a is None:
            return f"law untestable: {measured.n_visits} measured visit(s); " + pred
        dev = self.mean_samples / measured.mean_samples - 1.0
        return ("law AGREES: " if a else "law DISAGREES: ") + pred + f", {100 * dev:+.1f} %"


def regime(p: dict, w: float, source: str, kk: Kicks | None = None) -> str:
    """Name the mechanism that sets the dwell, from the closed forms (for the tables)."""
    kind = p["sensors.model"]
    if kind != "paper_additive" or p["observer.method"] == "exact":
        if source == "true":
            return "deterministic crossing"
        return "deterministic crossing, measured edge" if kind in RELATIVE else \
            "deterministic crossing"
    kk = kk or kicks(p)
    if source == "observed":
        return "measured rate: kicks + sensor error"
    if kk.force_sd < 2.0 * p["nu"]:
        return "stick-slip walk"            # the contact sticks at beta' = 0 between kicks
    if kk.sd > 2.0 * w:
        return "kicks >> w: ~1 sample"
    return "random walk"


def predict(p: dict, widths, duration: float, trajectories: int = 600, seed: int = 16,
            lmax: int = 200, conf: float = 0.95) -> list[Prediction]:
    """Predict the dwell for the Monte Carlo protocol of p (initial state, duration, censoring).

    One Prediction per width and source ('true', 'observed'), in that order.
    """
    check_supported(p)
    widths = [float(w) for w in widths]
    if not widths or not all(w > 0 and math.isfinite(w) for w in widths):
        raise ValueError(f"layer widths {widths!r}: allowed finite values > 0")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration {duration!r} must be a finite value > 0")
    if trajectories < 2:
        raise ValueError(f"trajectories = {trajectories!r}: at least 2 (for a CI)")
    dt = float(p["dt"])
    n_periods = int(round(duration / dt))
    cf = coefficient_vector(p)
    seeds = np.random.SeedSequence(seed).generate_state(trajectories, dtype=np.uint32)
    seeds = seeds.astype(np.int64)
    W = np.array(widths)
    nw = W.size
    st = np.zeros((trajectories, nw), np.int64)
    ct = np.zeros_like(st)
    ht = np.zeros((trajectories, nw, lmax + 1), np.int64)
    so, co, ho = np.zeros_like(st), np.zeros_like(st), np.zeros_like(ht)
    info = np.zeros((trajectories, 4), np.int64)
    y0 = np.array([p["initial.alpha"], p["initial.alpha_dot"], p["initial.beta_dot"]], float)
    nsub = max(8, int(math.ceil(dt / 0.0125)))
    reduced_batch(y0, float(p["initial.A"]), n_periods, dt, nsub, cf, float(p["rho"]),
                  SENSOR_KINDS[p["sensors.model"]], float(p["sensors.error_bound"]),
                  p["observer.method"] == "exact", seeds, W, int(lmax), st, ct, ht, so, co, ho,
                  info)
    kk = kicks(p)
    additive = p["sensors.model"] == "paper_additive" and p["observer.method"] != "exact"
    out = []
    for k, w in enumerate(widths):
        if additive:
            cform = walk_mean(w, kk.mu, kk.sd)
        else:
            cform = crossing(p, w).samples
        for source, S, N, H in (("true", st, ct, ht), ("observed", so, co, ho)):
            ds = dwell.summarize_clusters(S[:, k], N[:, k], dt, conf)
            h = H[:, k, 1:].sum(0).astype(float)
            tot = h.sum()
            pmf = tuple(float(v) for v in (h[:PMF_N] / tot if tot else np.full(PMF_N, np.nan)))
            out.append(Prediction(w, source, dt, ds.mean_samples, ds.ci_samples, pmf,
                                  ds.n_visits, cform if source == "true" else math.nan,
                                  regime(p, w, source, kk), trajectories, int(info[:, 1].sum()),
                                  {"stops": int(info[:, 2].sum()),
                                   "kick_sd": kk.sd, "kick_mu": kk.mu}))
    return out
