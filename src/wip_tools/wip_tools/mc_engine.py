"""Compiled Monte Carlo engine: many noisy closed-loop trajectories in parallel (numba prange).

One trajectory is exactly wip_core.simulate.closed_loop's loop (Plant -> sensors ->
observer -> DiscretePID, torque held one period by wip_core.kernel.advance), with the
sensor and observer math below compiled into the same loop:

* sensors (paper, section 4): the gyro rate a1 = alpha', the angular accelerations
  a2 = alpha'' and b2 = beta'' and the wheel rate b1 = beta' at t_i, each with an
  independent error drawn per sample from one noise model:
    NOISE_RELATIVE  x (1 + d),  d ~ U(-e, e)        (the paper's figures, e = 0.003/0.02/0.05)
    NOISE_ADDITIVE  x + d,      d ~ U(-e, e)
    NOISE_GAUSSIAN  x + d,      d ~ N(0, e^2)
* observer: alpha from the first row of the equations of motion with z = 0 (as the
  paper's observer assumes), given the measured a2, b1, b2 and the torque u that the
  controller itself holds:
      (gamma - rho b1^2) sin(alpha) - rho b2 cos(alpha) = a2 + 2 rho u / zeta
  ('no_beta_dot_sq' drops the rho b1^2). Solved in closed form; with no noise it returns
  the true alpha. If the measured values admit no solution (|rhs| > amplitude) the estimate
  is rejected and the last torque is held (counted per trajectory), as closed_loop does
  with an invalid Estimate.
* dwell: at every sample, for each layer width w, whether |beta'| < w, for the true beta'
  and for the measured b1; complete visits (not touching the series' ends, nor cut off
  by a fall) are accumulated per trajectory: count, total length, length histogram.

Random numbers: np.random seeded per trajectory inside the parallel loop, which in numba
seeds the executing thread's generator, so trajectory j's noise depends only on seeds[j]
(not on the number of threads). numba's generator is NumPy's MT19937 (legacy RandomState),
which the tests use to check this loop draw for draw against a Python reference.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from wip_core import kernel

NOISE_RELATIVE = 0
NOISE_ADDITIVE = 1
NOISE_GAUSSIAN = 2
NOISE_MODELS = {"relative": NOISE_RELATIVE, "additive": NOISE_ADDITIVE,
                "gaussian": NOISE_GAUSSIAN}


@njit(cache=True)
def measure(x, kind, level):
    if level == 0.0:
        return x
    if kind == NOISE_RELATIVE:
        return x * (1.0 + level * (2.0 * np.random.random() - 1.0))
    if kind == NOISE_ADDITIVE:
        return x + level * (2.0 * np.random.random() - 1.0)
    return x + level * np.random.standard_normal()


@njit(cache=True)
def observe_alpha(a2, b1, b2, u, model, zeta, rho, gamma):
    """alpha from (gamma - rho b1^2) sin a - rho b2 cos a = a2 + 2 rho u / zeta; nan if none."""
    p = gamma - (rho * b1 * b1 if model == kernel.PAPER else 0.0)
    q = -rho * b2
    amp = math.hypot(p, q)
    rhs = a2 + 2.0 * rho * u / zeta
    if not (amp > 0.0) or abs(rhs) > amp or not math.isfinite(rhs):
        return math.nan
    return math.asin(rhs / amp) - math.atan2(q, p)


@njit(cache=True)
def sample_accelerations(y, mode, u, model, zeta, rho, nu, gamma, zkind, zpar):
    """(alpha'', beta'') at the sample, as wip_core.model.Plant.accelerations."""
    z = kernel.surface_z(y[3], zkind, zpar)
    if mode == 0 and nu > 0.0:
        add, _f = kernel.stick_accel_and_force(y[1], y[2], u, zeta, rho, gamma, z)
        return add, 0.0
    return kernel.slip_accel(model, y[1], y[2], y[4], u, float(mode), zeta, rho, nu, gamma, z)


@njit(cache=True)
def _dwell_update(x, i, widths, run, cens, sums, cnts, hist, lmax):
    for k in range(widths.shape[0]):
        if abs(x) < widths[k]:
            if run[k] == 0 and i == 0:
                cens[k] = True
            run[k] += 1
        elif run[k] > 0:
            if not cens[k]:
                n = run[k]
                sums[k] += n
                cnts[k] += 1
                hist[k, min(n, lmax)] += 1
            run[k] = 0
            cens[k] = False


@njit(cache=True)
def trajectory(y, n_periods, dt, nsub, k1, k2, k3, umax, fall_limit, A0,
               model, zeta, rho, nu, gamma, zkind, zpar, noise_kind, noise_level, seed,
               widths, lmax, sums_t, cnts_t, hist_t, sums_o, cnts_o, hist_o, info):
    """One closed-loop trajectory from state y (modified in place).

    info: [periods advanced, fallen (0/1), rejected estimates, wheel stops, breakaways,
    chattering-guard steps].
    """
    np.random.seed(seed)
    nw = widths.shape[0]
    run_t = np.zeros(nw, np.int64)
    run_o = np.zeros(nw, np.int64)
    cens_t = np.zeros(nw, np.bool_)
    cens_o = np.zeros(nw, np.bool_)
    work = np.empty((7, 5))
    counts = np.zeros(4, np.int64)
    elog = np.zeros((64, 2))
    u_held = 0.0
    mode = kernel.initial_mode(y, u_held, zeta, rho, nu, gamma, zkind, zpar)
    a_ctrl = A0
    alpha_prev = 0.0
    have_prev = False
    rejected = 0
    fallen = 0
    done = 0
    for i in range(n_periods + 1):
        add, bdd = sample_accelerations(y, mode, u_held, model, zeta, rho, nu, gamma, zkind, zpar)
        a1 = measure(y[2], noise_kind, noise_level)
        a2 = measure(add, noise_kind, noise_level)
        b1 = measure(y[4], noise_kind, noise_level)
        b2 = measure(bdd, noise_kind, noise_level)
        alpha_hat = observe_alpha(a2, b1, b2, u_held, model, zeta, rho, gamma)
        if math.isnan(alpha_hat):
            rejected += 1
            u = u_held
        else:
            if have_prev:
                a_ctrl += 0.5 * dt * (alpha_prev + alpha_hat)
            alpha_prev = alpha_hat
            have_prev = True
            u = k1 * alpha_hat + k2 * a1 + k3 * a_ctrl
            if umax > 0.0:
                u = min(max(u, -umax), umax)
        _dwell_update(y[4], i, widths, run_t, cens_t, sums_t, cnts_t, hist_t, lmax)
        _dwell_update(b1, i, widths, run_o, cens_o, sums_o, cnts_o, hist_o, lmax)
        if not (abs(y[1]) <= fall_limit) or not (math.isfinite(y[0]) and math.isfinite(y[2])
                                                 and math.isfinite(y[3]) and math.isfinite(y[4])):
            fallen = 1
            break
        if i == n_periods:
            break
        if i == 0 and y[4] == 0.0 and nu > 0.0:
            mode = kernel.mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
        counts[3] = 0
        mode = kernel.advance(y, mode, i * dt, u, dt, nsub, model, zeta, rho, nu, gamma,
                              zkind, zpar, work, counts, elog)
        u_held = u
        done += 1
    info[0] = done
    info[1] = fallen
    info[2] = rejected
    info[3] = counts[0]
    info[4] = counts[1]
    info[5] = counts[2]


@njit(parallel=True, cache=True)
def run_batch(y0, n_periods, dt, nsub, k1, k2, k3, umax, fall_limit,
              model, zeta, rho, nu, gamma, zkind, zpar, noise_kind, noise_level, seeds,
              widths, lmax, sums_t, cnts_t, hist_t, sums_o, cnts_o, hist_o, info, final):
    """Trajectories j = 0..len(seeds)-1 from y0 (len 5), in parallel; results per row j."""
    for j in prange(seeds.shape[0]):
        y = y0.copy()
        trajectory(y, n_periods, dt, nsub, k1, k2, k3, umax, fall_limit, y0[0],
                   model, zeta, rho, nu, gamma, zkind, zpar, noise_kind, noise_level, seeds[j],
                   widths, lmax, sums_t[j], cnts_t[j], hist_t[j], sums_o[j], cnts_o[j],
                   hist_o[j], info[j])
        for k in range(5):
            final[j, k] = y[k]


class BatchResult:
    """Per-trajectory arrays of one setting (rows = trajectories, columns = widths)."""

    def __init__(self, n_traj: int, n_widths: int, lmax: int):
        self.sums_true = np.zeros((n_traj, n_widths), np.int64)
        self.counts_true = np.zeros((n_traj, n_widths), np.int64)
        self.hist_true = np.zeros((n_traj, n_widths, lmax + 1), np.int64)
        self.sums_obs = np.zeros((n_traj, n_widths), np.int64)
        self.counts_obs = np.zeros((n_traj, n_widths), np.int64)
        self.hist_obs = np.zeros((n_traj, n_widths, lmax + 1), np.int64)
        self.info = np.zeros((n_traj, 6), np.int64)
        self.final = np.zeros((n_traj, 5))

    @classmethod
    def concat(cls, parts: list["BatchResult"]) -> "BatchResult":
        out = cls.__new__(cls)
        for name in ("sums_true", "counts_true", "hist_true", "sums_obs", "counts_obs",
                     "hist_obs", "info", "final"):
            setattr(out, name, np.concatenate([getattr(p, name) for p in parts]))
        return out


def simulate_batch(p: dict, n_periods: int, noise: str, level: float, seeds, widths,
                   lmax: int = 200) -> BatchResult:
    """Run len(seeds) trajectories of the validated parameters p; see the module docstring."""
    from wip_core.model import MODEL_CODES, surface_arrays

    if p["model"] not in ("paper", "no_beta_dot_sq"):
        raise ValueError(f"model '{p['model']}': the Monte Carlo observer needs the soft-surface "
                         "models 'paper' or 'no_beta_dot_sq'")
    if noise not in NOISE_MODELS:
        raise ValueError(f"noise model {noise!r}: allowed {sorted(NOISE_MODELS)}")
    if not (math.isfinite(level) and level >= 0.0):
        raise ValueError(f"noise level {level!r}: allowed a finite value >= 0")
    if noise == "relative" and level >= 1.0:
        raise ValueError(f"relative noise level {level!r}: allowed [0, 1)")
    seeds = np.asarray(seeds, dtype=np.int64)
    if np.any(seeds < 0) or np.any(seeds >= 2**32):
        raise ValueError("seeds must be in [0, 2^32) (numba's MT19937 seed range)")
    widths = np.asarray(widths, dtype=float)
    if widths.ndim != 1 or widths.size == 0 or not np.all(np.isfinite(widths) & (widths > 0)):
        raise ValueError(f"layer widths {widths!r}: allowed finite values > 0")
    zkind, zpar = surface_arrays(p)
    nsub = max(1, math.ceil(p["dt"] / p["h"] - 1e-9))
    y0 = np.array([p["initial.A"], p["initial.alpha"], p["initial.alpha_dot"],
                   p["initial.beta"], p["initial.beta_dot"]], dtype=float)
    res = BatchResult(seeds.size, widths.size, lmax)
    run_batch(y0, int(n_periods), p["dt"], nsub, p["k1"], p["k2"], p["k3"], p["torque_limit"],
              p["fall_limit"], MODEL_CODES[p["model"]], p["zeta"], p["rho"], p["nu"],
              p["gamma"], zkind, zpar, NOISE_MODELS[noise], float(level), seeds, widths,
              int(lmax), res.sums_true, res.counts_true, res.hist_true, res.sums_obs,
              res.counts_obs, res.hist_obs, res.info, res.final)
    return res


class PythonNoisyObserver:
    """The engine's sensors + observer as a wip_core.simulate observer, for closed_loop.

    Same equations and the same random stream (NumPy's legacy MT19937, seeded like the
    engine, draws in the same order a1, a2, b1, b2), so closed_loop(p, T, observer=this)
    is the single-trajectory version of one engine trajectory. Keeps the measured beta'
    series in ``b1`` for the dwell check.
    """

    def __init__(self, p: dict, noise: str, level: float, seed: int):
        from wip_core.model import MODEL_CODES
        if noise not in NOISE_MODELS:
            raise ValueError(f"noise model {noise!r}: allowed {sorted(NOISE_MODELS)}")
        self.kind = NOISE_MODELS[noise]
        self.level = float(level)
        self.rng = np.random.RandomState(int(seed))
        self.model = MODEL_CODES[p["model"]]
        self.zeta, self.rho, self.gamma = p["zeta"], p["rho"], p["gamma"]
        self.rejected = 0
        self.b1: list[float] = []

    def _measure(self, x: float) -> float:
        if self.level == 0.0:
            return x
        if self.kind == NOISE_RELATIVE:
            return x * (1.0 + self.level * (2.0 * self.rng.random_sample() - 1.0))
        if self.kind == NOISE_ADDITIVE:
            return x + self.level * (2.0 * self.rng.random_sample() - 1.0)
        return x + self.level * self.rng.standard_normal()

    def update(self, s):
        from wip_core.simulate import Estimate
        a1 = self._measure(s.alpha_dot)
        a2 = self._measure(s.alpha_ddot)
        b1 = self._measure(s.beta_dot)
        b2 = self._measure(s.beta_ddot)
        self.b1.append(b1)
        p = self.gamma - (self.rho * b1 * b1 if self.model == kernel.PAPER else 0.0)
        q = -self.rho * b2
        amp = math.hypot(p, q)
        rhs = a2 + 2.0 * self.rho * s.u / self.zeta
        if not (amp > 0.0) or abs(rhs) > amp or not math.isfinite(rhs):
            self.rejected += 1
            return Estimate(math.nan, a1, s.u, valid=False)
        return Estimate(math.asin(rhs / amp) - math.atan2(q, p), a1, s.u)
