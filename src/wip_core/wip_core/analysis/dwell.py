"""Dwell statistics near the upright position (paper, section 5): visits to the layer |beta'| < w.

A *visit* is a maximal run of consecutive control samples t_i with |beta'(t_i)| < w; its
length n (samples) is the time spent in the layer in units of dt. The paper's argument
(each sample an independent exit chance p = 1/2) makes n geometric, P(n) = 2^-n, so the
mean time is dt * sum n/2^n = 2 dt. Here that is measured, not assumed:

* ``visit_lengths`` cuts a sample series into visits. Runs that touch either end of the
  series are *censored* (their true length is unknown) and left out, because keeping them
  biases the mean down for short series.
* ``summarize`` gives the mean with a confidence interval when the visits are independent
  (one long series of a renewal process).
* ``summarize_clusters`` gives it when the visits come from many independent trajectories
  (visits within one trajectory may be correlated): the ratio estimator
  sum(lengths)/sum(counts) with its cluster (delta-method) standard error, which is what
  the Monte Carlo uses.

What the mean dwell is instead (the deterministic crossing for relative errors, the kicked
stick-slip walk for additive ones): wip_core.analysis.dwell_law and docs/analysis.md.

No ROS, no plotting: pure numpy/scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from wip_core.compiled.jit import njit

PAPER_MEAN_SAMPLES = 2.0   # sum_{n>=1} n / 2^n


def visit_lengths(mask, drop_censored: bool = True) -> np.ndarray:
    """Lengths (in samples) of the runs of True in mask, in order.

    drop_censored: leave out a run that starts at the first or ends at the last sample.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 1:
        raise ValueError(f"mask must be one-dimensional, got shape {m.shape}")
    if m.size == 0:
        return np.zeros(0, dtype=np.int64)
    padded = np.concatenate(([False], m, [False])).astype(np.int8)
    d = np.diff(padded)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)          # one past the last True
    lengths = (ends - starts).astype(np.int64)
    if drop_censored:
        keep = (starts > 0) & (ends < m.size)
        lengths = lengths[keep]
    return lengths


def length_pmf(lengths, n_max: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(n, P(n)) for n = 1..n_max of the visit lengths (empirical distribution)."""
    lengths = np.asarray(lengths, dtype=np.int64)
    if lengths.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    n_max = int(n_max or lengths.max())
    n = np.arange(1, n_max + 1)
    counts = np.bincount(lengths, minlength=n_max + 1)[1:n_max + 1]
    return n, counts / lengths.size


def geometric_pmf(n, p: float = 0.5) -> np.ndarray:
    """P(n) = (1-p)^(n-1) p, n >= 1: the paper's model with exit chance p per sample."""
    n = np.asarray(n, dtype=float)
    return (1.0 - p) ** (n - 1.0) * p


@dataclass(frozen=True)
class DwellStats:
    """Mean time per visit with a confidence interval, against the paper's 2 dt."""

    dt: float
    n_visits: int
    mean_samples: float          # nan if no visits
    ci_samples: tuple[float, float]
    conf: float
    method: str                  # 'iid' or 'cluster'
    n_clusters: int = 1
    sd_samples: float = float("nan")
    extra: dict = field(default_factory=dict)

    @property
    def mean_time(self) -> float:
        return self.mean_samples * self.dt

    @property
    def ci_time(self) -> tuple[float, float]:
        return (self.ci_samples[0] * self.dt, self.ci_samples[1] * self.dt)

    @property
    def paper_time(self) -> float:
        return PAPER_MEAN_SAMPLES * self.dt

    @property
    def agrees(self) -> bool | None:
        """True if 2 dt lies in the CI, False if not, None if there is nothing to test."""
        lo, hi = self.ci_samples
        if self.n_visits < 2 or not (math.isfinite(lo) and math.isfinite(hi)):
            return None
        return lo <= PAPER_MEAN_SAMPLES <= hi

    def verdict(self) -> str:
        """State the verdict in words, for a table or a report."""
        a = self.agrees
        if a is None:
            return (f"cannot test 2 dt: only {self.n_visits} complete visit(s) to the layer")
        lo, hi = self.ci_time
        rel = self.mean_samples / PAPER_MEAN_SAMPLES
        s = (f"mean dwell {self.mean_time:.4g} (CI{100 * self.conf:.0f}% {lo:.4g}..{hi:.4g}) "
             f"= {rel:.3g} x 2dt over {self.n_visits} visits")
        return ("AGREES with 2 dt: " if a else "DISAGREES with 2 dt: ") + s


# A visit lasts one sample at least: no interval of the mean reaches below it.
MIN_VISIT = 1.0


def _t_quantile(conf: float, dof: int) -> float:
    """Student's t quantile of a two-sided conf interval (scipy.stats, imported when asked)."""
    from scipy import stats
    return float(stats.t.ppf(0.5 + conf / 2.0, dof))


def _check_dt(dt: float) -> None:
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r} must be a finite number > 0")


def summarize(lengths, dt: float, conf: float = 0.95) -> DwellStats:
    """Mean and Student-t CI of independent visit lengths (samples)."""
    _check_dt(dt)
    x = np.asarray(lengths, dtype=float)
    n = x.size
    if n == 0:
        return DwellStats(dt, 0, float("nan"), (float("nan"), float("nan")), conf, "iid")
    mean = float(x.mean())
    if n < 2:
        return DwellStats(dt, n, mean, (float("nan"), float("nan")), conf, "iid")
    sd = float(x.std(ddof=1))
    half = _t_quantile(conf, n - 1) * sd / math.sqrt(n)
    return DwellStats(dt, n, mean, (max(mean - half, MIN_VISIT), mean + half), conf, "iid", 1,
                      sd)


def summarize_clusters(sums, counts, dt: float, conf: float = 0.95) -> DwellStats:
    """Ratio estimator over independent trajectories j: sum_j S_j / sum_j N_j.

    S_j = total length (samples) of trajectory j's complete visits, N_j = their number.
    Standard error by the delta method (cluster-robust), Student-t with J-1 degrees of
    freedom, J = number of trajectories that contribute (all trajectories count, those
    with no visit too: they carry N_j = 0).
    """
    _check_dt(dt)
    S = np.asarray(sums, dtype=float)
    N = np.asarray(counts, dtype=float)
    if S.shape != N.shape or S.ndim != 1:
        raise ValueError(f"sums {S.shape} and counts {N.shape} must be equal 1-D shapes")
    J = S.size
    total = float(N.sum())
    if total == 0:
        return DwellStats(dt, 0, float("nan"), (float("nan"), float("nan")), conf,
                          "cluster", J)
    r = float(S.sum() / total)
    if J < 2:
        return DwellStats(dt, int(total), r, (float("nan"), float("nan")), conf, "cluster", J)
    nbar = total / J
    resid = S - r * N
    se = math.sqrt(float(np.sum(resid ** 2)) / (J * (J - 1))) / nbar
    half = _t_quantile(conf, J - 1) * se
    return DwellStats(dt, int(total), r, (max(r - half, MIN_VISIT), r + half), conf, "cluster", J,
                      extra={"se_samples": se})


@njit(cache=True)
def dwell_update(x, i, widths, run, cens, sums, cnts, hist, lmax):
    """Count sample i's |x| against each layer width, in a compiled loop.

    A run of samples inside width k is a visit; run, cens, sums, cnts and hist are that
    width's open run, whether it started at sample 0 (censored: not counted), the summed and
    counted visit lengths, and their histogram up to lmax.
    """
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
