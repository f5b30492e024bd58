"""Compiled Monte Carlo engine: many noisy closed-loop trajectories in parallel (numba prange).

One trajectory is wip_core.harness.fastloop.run: closed_loop's loop (Plant -> SensorSuite.read ->
observer -> DiscretePID, torque held one period by dynamics.kernel.advance) compiled whole,
the same function wip-simulate runs, here without rows and with the dwell counts:

* sensors: 'ideal', 'paper_relative' (the caption's channels: a2, gyro, encoder rate),
  'paper_relative_all' (every channel), 'paper_additive' (errors uniform in (-b, b),
  b = sensors.error_bound; five draws per sample in the order gyro, accel_0, accel_1,
  encoder angle, encoder rate, drawn whether used or not, as the core draws them), either
  accelerometer definition. Not here: 'datasheet' and encoder slip intervals.
* observer: observer.method 'inversion' or 'exact' (the true state). A rejected estimate
  holds the last torque, as closed_loop does.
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

import numpy as np
from wip_core import params
from wip_core.compiled.jit import njit, prange

from wip_core.harness import fastloop
from wip_core.harness.fastloop_scope import check_batch

INFO = (fastloop.I_PERIODS, fastloop.I_FALLEN, fastloop.I_REJECTED,
        fastloop.I_STOPS, fastloop.I_BREAKAWAYS, fastloop.I_GUARD)


@njit(parallel=True, cache=True)
def run_batch(y0, n_periods, fp, ip, zpar, slips, seeds, widths, lmax, sums_t, cnts_t, hist_t,
              sums_o, cnts_o, hist_o, info, final):
    """Trajectories j = 0..len(seeds)-1 from y0 (len 5), in parallel; results per row j.

    info[j]: periods advanced, fallen (0/1), rejected estimates, wheel stops, breakaways,
    chattering-guard steps.
    """
    no_noise = np.zeros((0, 5))
    no_rows = np.zeros((0, fastloop.NCOL))
    no_events = np.zeros((0, 2))
    for j in prange(seeds.shape[0]):
        y = y0.copy()
        out = np.zeros(fastloop.NINFO, np.int64)
        fastloop.run(y, n_periods, fp, ip, zpar, slips, no_noise, seeds[j], widths, lmax,
                     sums_t[j], cnts_t[j], hist_t[j], sums_o[j], cnts_o[j], hist_o[j], no_rows,
                     no_events, out)
        for k in range(len(INFO)):
            info[j, k] = out[INFO[k]]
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


def check_supported(cfg: params.Config) -> None:
    """Refuse, naming the parameter, what the compiled loop does not reproduce."""
    cfg = params.config(cfg)
    from wip_core.params import ParameterError
    check_batch(cfg, "in the Monte Carlo")
    if cfg.sensors.model in ("paper_relative", "paper_relative_all") and \
            cfg.sensors.error_bound >= 1.0:
        raise ParameterError("sensors.error_bound", cfg.sensors.error_bound,
                             "< 1 for relative errors")


def simulate_batch(cfg: params.Config, n_periods: int, seeds, widths,
                   lmax: int = 200) -> BatchResult:
    """Run len(seeds) trajectories of the validated parameters cfg; see the module docstring."""
    cfg = params.config(cfg)
    check_supported(cfg)
    seeds = np.asarray(seeds, dtype=np.int64)
    if seeds.ndim != 1 or np.any(seeds < 0) or np.any(seeds >= 2**32):
        raise ValueError("seeds must be a 1-D list in [0, 2^32) (numba's MT19937 seed range)")
    widths = np.asarray(widths, dtype=float)
    if widths.ndim != 1 or widths.size == 0 or not np.all(np.isfinite(widths) & (widths > 0)):
        raise ValueError(f"layer widths {widths!r}: allowed finite values > 0")
    fp, ip, zpar, slips = fastloop.settings(cfg)
    ip[fastloop.RNG] = fastloop.RNG_MT19937
    res = BatchResult(seeds.size, widths.size, lmax)
    run_batch(fastloop.initial_state(cfg), int(n_periods), fp, ip, zpar, slips, seeds, widths,
              int(lmax), res.sums_true, res.counts_true, res.hist_true, res.sums_obs,
              res.counts_obs, res.hist_obs, res.info, res.final)
    return res
