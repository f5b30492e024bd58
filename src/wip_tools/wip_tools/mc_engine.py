"""Compiled Monte Carlo engine: many noisy closed-loop trajectories in parallel (numba prange).

One trajectory is exactly wip_core.loop.closed_loop's loop — Plant -> SensorSuite.read
-> observer.update -> DiscretePID, torque held one period by wip_core.kernel.advance — with
the core's own compiled functions called from one compiled loop:

* sensors: wip_core.sensors' models 'ideal', 'paper_relative' (the caption's channels:
  a2, gyro, encoder rate), 'paper_relative_all' (every channel), 'paper_additive' (errors
  uniform in (-b, b), b = sensors.error_bound; five draws per sample in the order gyro,
  accel_0, accel_1, encoder angle, encoder rate, drawn whether used or not, as the core
  draws them), either accelerometer definition
  (sensors.accel_definition: the paper's (y''/l, x''/r) or the body-frame specific force),
  channel values from sensors.accel_reading; the counted encoder angle accumulated as
  SensorSuite does. Not compiled here: 'datasheet' and encoder slip intervals.
* observer: observer.method 'inversion' (wip_core.estimation.InversionObserver: contact
  hypothesis from the encoder rate, root of the trigonometric equation nearest the
  gyro-advanced seed via inversion.nearest_root / torque_of / stick_force, the stick-layer
  breakaway and clipping branches, the same rejections) or 'exact' (the true state). A
  rejected estimate holds the last torque, as closed_loop does. The observer's own A is
  not needed: the PID integrates the estimated alpha itself (DiscretePID).
* dwell: at every sample, for each layer width w, whether |beta'| < w, for the true beta'
  and for the encoder rate the observer is given; complete visits (not touching the
  series' ends, nor cut off by a fall) are accumulated per trajectory: count, total
  length, length histogram.

Random numbers: the core draws from numpy's PCG64 (one stream per run, seed = 'seed');
here each trajectory j seeds numba's generator with seeds[j] inside the parallel loop,
which seeds the executing thread's generator, so trajectory j's noise depends only on
seeds[j], not on the number of threads. numba's generator is NumPy's MT19937 (legacy
RandomState); test_montecarlo.py gives closed_loop's SensorSuite a RandomState with the same
seed and checks the two draw for draw.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from wip_core import kernel
from wip_core import params as P
from wip_core.dwell import dwell_update
from wip_core.estimation import inversion as INV
from wip_core.sensors import accel_reading, surface_dz

SENSOR_IDEAL = 0
SENSOR_RELATIVE = 1          # the caption's channels (a2, gyro, encoder rate)
SENSOR_ADDITIVE = 2
SENSOR_RELATIVE_ALL = 3      # every channel
SENSOR_MODELS = {"ideal": SENSOR_IDEAL, "paper_relative": SENSOR_RELATIVE,
                 "paper_relative_all": SENSOR_RELATIVE_ALL, "paper_additive": SENSOR_ADDITIVE}
OBSERVER_EXACT = 0
OBSERVER_INVERSION = 1
OBSERVERS = {"exact": OBSERVER_EXACT, "inversion": OBSERVER_INVERSION}


@njit(cache=True)
def read_sensors(y, add, bdd, counted, kind, bound, defn, rho, gamma, dmount, zkind, zpar, out):
    """SensorSuite.read for the paper models: out = (gyro, acc0, acc1, angle, rate)."""
    z = kernel.surface_z(y[3], zkind, zpar)
    zb = surface_dz(y[3], zkind, zpar)
    acc0, acc1 = accel_reading(defn, y[1], y[2], y[4], add, bdd, z, zb, rho, gamma, dmount)
    if kind == SENSOR_IDEAL:
        out[0], out[1], out[2], out[3], out[4] = y[2], acc0, acc1, counted, y[4]
        return
    e0 = np.random.uniform(-bound, bound)
    e1 = np.random.uniform(-bound, bound)
    e2 = np.random.uniform(-bound, bound)
    e3 = np.random.uniform(-bound, bound)
    e4 = np.random.uniform(-bound, bound)
    if kind == SENSOR_RELATIVE or kind == SENSOR_RELATIVE_ALL:
        every = kind == SENSOR_RELATIVE_ALL
        if defn == 0:
            out[1] = gamma + (acc0 - gamma) * (1.0 + e1)
        else:
            out[1] = acc0 * (1.0 + e1)
        out[0] = y[2] * (1.0 + e0)
        out[2] = acc1 * (1.0 + e2) if every or defn != 0 else acc1
        out[3] = counted * (1.0 + e3) if every else counted
        out[4] = y[4] * (1.0 + e4)
    else:
        out[0] = y[2] + e0
        out[1] = acc0 + e1
        out[2] = acc1 + e2
        out[3] = counted + e3
        out[4] = y[4] + e4


@njit(cache=True)
def invert(r, seed, nu, stick_threshold, zkind, zpar, par):
    """InversionObserver.solve + update's checks: (ok, alpha). par is the observer's vector."""
    for k in range(5):
        if not math.isfinite(r[k]):
            return False, math.nan
    par[INV.A1] = r[0]
    par[INV.ACC0] = r[1]
    par[INV.ACC1] = r[2]
    par[INV.B1] = r[4]
    par[INV.Z] = kernel.surface_z(r[3], zkind, zpar)
    par[INV.ZB] = surface_dz(r[3], zkind, zpar)
    if nu <= 0.0:
        hyp = 1
    elif abs(r[4]) <= stick_threshold:
        hyp = 0
    else:
        hyp = 1 if r[4] > 0.0 else -1
    if hyp != 0:
        st, alpha = INV.nearest_root(0, hyp, seed, par)
        if st != INV.OK:
            return False, math.nan
        u = INV.torque_of(hyp, alpha, par)
        return math.isfinite(u), alpha
    st, alpha = INV.nearest_root(0, 0, seed, par)
    if st != INV.OK:
        return False, math.nan
    f = INV.stick_force(alpha, par)
    if abs(f) <= nu * (1.0 + 1e-9) + 1e-12:
        return math.isfinite(INV.torque_of(0, alpha, par)), alpha
    # At rest but |f| > nu: the stick-layer bound (|f| = nu) or a breakaway slip solution,
    # whichever is nearer the seed (first of equals), as InversionObserver.solve.
    best = math.nan
    best_u = math.nan
    par[INV.TARGET] = math.copysign(nu, f)
    st, ab = INV.nearest_root(1, 0, alpha, par)
    if st == INV.OK:
        best = ab
        best_u = INV.torque_of(0, ab, par)
    for sigma in (1, -1):
        st, a_s = INV.nearest_root(0, sigma, seed, par)
        if st == INV.OK:
            u_s = INV.torque_of(sigma, a_s, par)
            _add, f_s = kernel.stick_accel_and_force(a_s, par[INV.A1], u_s, par[INV.ZETA],
                                                     par[INV.RHO], par[INV.GAMMA], par[INV.Z])
            if sigma * f_s > nu and (math.isnan(best) or abs(a_s - seed) < abs(best - seed)):
                best = a_s
                best_u = u_s
    if math.isnan(best):
        return False, math.nan
    return math.isfinite(best_u), best


@njit(cache=True)
def sample_accelerations(y, mode, u, model, zeta, rho, nu, gamma, zkind, zpar):
    """(alpha'', beta'') at the sample, as wip_core.model.Plant.accelerations."""
    z = kernel.surface_z(y[3], zkind, zpar)
    if mode == 0 and nu > 0.0:
        add, _f = kernel.stick_accel_and_force(y[1], y[2], u, zeta, rho, gamma, z)
        return add, 0.0
    return kernel.slip_accel(model, y[1], y[2], y[4], u, float(mode), zeta, rho, nu, gamma, z)


@njit(cache=True)
def trajectory(y, n_periods, dt, nsub, k1, k2, k3, umax, fall_limit, A0,
               model, zeta, rho, nu, gamma, zkind, zpar, sensor_kind, bound, defn, dmount,
               obs_kind, stick_threshold, alpha_prior, seed,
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
    work = np.empty((2, 5))
    counts = np.zeros(4, np.int64)
    elog = np.zeros((64, 2))
    r = np.empty(5)
    par = np.zeros(INV.NPAR)
    par[INV.DEFN] = defn
    par[INV.MODEL] = model
    par[INV.ZETA] = zeta
    par[INV.RHO] = rho
    par[INV.NU] = nu
    par[INV.GAMMA] = gamma
    par[INV.DMOUNT] = dmount
    u_held = 0.0
    mode = kernel.initial_mode(y, u_held, zeta, rho, nu, gamma, zkind, zpar)
    counted = y[3]
    beta_prev = y[3]
    # observer state (InversionObserver: last accepted estimate and its time)
    est_alpha = alpha_prior
    est_alpha_dot = 0.0
    t_last = -1.0
    have_est = False
    # PID state (DiscretePID)
    a_ctrl = A0
    alpha_prev = 0.0
    have_prev = False
    rejected = 0
    fallen = 0
    done = 0
    for i in range(n_periods + 1):
        t = i * dt
        add, bdd = sample_accelerations(y, mode, u_held, model, zeta, rho, nu, gamma, zkind, zpar)
        if i > 0:
            counted += y[3] - beta_prev
        beta_prev = y[3]
        read_sensors(y, add, bdd, counted, sensor_kind, bound, defn, rho, gamma, dmount,
                     zkind, zpar, r)
        if obs_kind == OBSERVER_EXACT:
            ok, alpha_hat, alpha_dot_hat = True, y[1], y[2]
        else:
            seed_alpha = est_alpha
            if have_est:
                seed_alpha = est_alpha + 0.5 * (t - t_last) * (est_alpha_dot + r[0])
            ok, alpha_hat = invert(r, seed_alpha, nu, stick_threshold, zkind, zpar, par)
            alpha_dot_hat = r[0]
            if ok:
                est_alpha, est_alpha_dot, t_last, have_est = alpha_hat, r[0], t, True
        if not ok:
            rejected += 1
            u = u_held
        else:
            if have_prev:
                a_ctrl += 0.5 * dt * (alpha_prev + alpha_hat)
            alpha_prev = alpha_hat
            have_prev = True
            u = k1 * alpha_hat + k2 * alpha_dot_hat + k3 * a_ctrl
            if umax > 0.0:
                u = min(max(u, -umax), umax)
        dwell_update(y[4], i, widths, run_t, cens_t, sums_t, cnts_t, hist_t, lmax)
        dwell_update(r[4], i, widths, run_o, cens_o, sums_o, cnts_o, hist_o, lmax)
        if not (abs(y[1]) <= fall_limit) or not (math.isfinite(y[0]) and math.isfinite(y[2])
                                                 and math.isfinite(y[3]) and math.isfinite(y[4])):
            fallen = 1
            break
        if i == n_periods:
            break
        if i == 0 and y[4] == 0.0 and nu > 0.0:
            mode = kernel.mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
        counts[3] = 0
        mode = kernel.advance(y, mode, t, u, dt, nsub, model, zeta, rho, nu, gamma,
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
              model, zeta, rho, nu, gamma, zkind, zpar, sensor_kind, bound, defn, dmount,
              obs_kind, stick_threshold, seeds,
              widths, lmax, sums_t, cnts_t, hist_t, sums_o, cnts_o, hist_o, info, final):
    """Trajectories j = 0..len(seeds)-1 from y0 (len 5), in parallel; results per row j."""
    for j in prange(seeds.shape[0]):
        y = y0.copy()
        trajectory(y, n_periods, dt, nsub, k1, k2, k3, umax, fall_limit, y0[0],
                   model, zeta, rho, nu, gamma, zkind, zpar, sensor_kind, bound, defn, dmount,
                   obs_kind, stick_threshold, y0[1], seeds[j],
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


def check_supported(p: dict) -> None:
    """Refuse, naming the parameter, what the compiled loop does not reproduce."""
    from wip_core.params import ParameterError
    if p["model"] not in ("paper", "no_beta_dot_sq"):
        raise ParameterError("model", p["model"], "'paper' or 'no_beta_dot_sq' in the Monte "
                             "Carlo (the dwell layer needs the soft-surface friction)")
    if p["sensors.model"] not in SENSOR_MODELS:
        raise ParameterError("sensors.model", p["sensors.model"],
                             f"one of {sorted(SENSOR_MODELS)} in the Monte Carlo")
    if p["observer.method"] not in OBSERVERS:
        raise ParameterError("observer.method", p["observer.method"],
                             f"one of {sorted(OBSERVERS)} in the Monte Carlo")
    if p["sensors.encoder.slip_ratio"] != 0.0 and p["sensors.encoder.slip_intervals"]:
        raise ParameterError("sensors.encoder.slip_intervals", p["sensors.encoder.slip_intervals"],
                             "[] in the Monte Carlo (encoder slip is not compiled)")
    if p["sensors.model"] in ("paper_relative", "paper_relative_all") and \
            p["sensors.error_bound"] >= 1.0:
        raise ParameterError("sensors.error_bound", p["sensors.error_bound"],
                             "< 1 for relative errors")


def simulate_batch(p: dict, n_periods: int, seeds, widths, lmax: int = 200) -> BatchResult:
    """Run len(seeds) trajectories of the validated parameters p; see the module docstring."""
    from wip_core.model import MODEL_CODES, surface_arrays
    from wip_core.sensors import accel_code

    check_supported(p)
    seeds = np.asarray(seeds, dtype=np.int64)
    if seeds.ndim != 1 or np.any(seeds < 0) or np.any(seeds >= 2**32):
        raise ValueError("seeds must be a 1-D list in [0, 2^32) (numba's MT19937 seed range)")
    widths = np.asarray(widths, dtype=float)
    if widths.ndim != 1 or widths.size == 0 or not np.all(np.isfinite(widths) & (widths > 0)):
        raise ValueError(f"layer widths {widths!r}: allowed finite values > 0")
    zkind, zpar = surface_arrays(p)
    nsub = P.substeps(p["dt"], p["h"])
    y0 = np.array([p["initial.A"], p["initial.alpha"], p["initial.alpha_dot"],
                   p["initial.beta"], p["initial.beta_dot"]], dtype=float)
    res = BatchResult(seeds.size, widths.size, lmax)
    run_batch(y0, int(n_periods), p["dt"], nsub, p["k1"], p["k2"], p["k3"], p["torque_limit"],
              p["fall_limit"], MODEL_CODES[p["model"]], p["zeta"], p["rho"], p["nu"],
              p["gamma"], zkind, zpar, SENSOR_MODELS[p["sensors.model"]],
              float(p["sensors.error_bound"]), accel_code(p), float(p["sensors.mount_distance"]),
              OBSERVERS[p["observer.method"]], float(p["observer.stick_threshold"]), seeds,
              widths, int(lmax), res.sums_true, res.counts_true, res.hist_true, res.sums_obs,
              res.counts_obs, res.hist_obs, res.info, res.final)
    return res
