"""The dwell-time law, part 3: the prediction from the reduced model, its regime beside it."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from wip_core import params
from wip_core.analysis import dwell

from wip_core.sensing.noise_codes import SENSOR_CODES

from .linear import (AGREE_REL, RELATIVE, check_supported, coefficient_vector)
from .reduced import (reduced_batch)
from .closed_forms import (Kicks, crossing, kicks, walk_mean)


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


def regime(cfg: params.Config, w: float, source: str, kk: Kicks | None = None) -> str:
    """Name the mechanism that sets the dwell, from the closed forms (for the tables)."""
    cfg = params.config(cfg)
    kind = cfg.sensors.model
    if kind != "paper_additive" or cfg.observer.method == "exact":
        if source == "true":
            return "deterministic crossing"
        return "deterministic crossing, measured edge" if kind in RELATIVE else \
            "deterministic crossing"
    kk = kk or kicks(cfg)
    if source == "observed":
        return "measured rate: kicks + sensor error"
    if kk.force_sd < 2.0 * cfg.nu:
        return "stick-slip walk"            # the contact sticks at beta' = 0 between kicks
    if kk.sd > 2.0 * w:
        return "kicks >> w: ~1 sample"
    return "random walk"


def predict(cfg: params.Config, widths, duration: float, trajectories: int = 600, seed: int = 16,
            lmax: int = 200, conf: float = 0.95) -> list[Prediction]:
    """Predict the dwell for the Monte Carlo protocol of cfg (initial state, duration, censoring).

    One Prediction per width and source ('true', 'observed'), in that order.
    """
    cfg = params.config(cfg)
    check_supported(cfg)
    widths = [float(w) for w in widths]
    if not widths or not all(w > 0 and math.isfinite(w) for w in widths):
        raise ValueError(f"layer widths {widths!r}: allowed finite values > 0")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration {duration!r} must be a finite value > 0")
    if trajectories < 2:
        raise ValueError(f"trajectories = {trajectories!r}: at least 2 (for a CI)")
    dt = float(cfg.dt)
    n_periods = int(round(duration / dt))
    cf = coefficient_vector(cfg)
    seeds = np.random.SeedSequence(seed).generate_state(trajectories, dtype=np.uint32)
    seeds = seeds.astype(np.int64)
    W = np.array(widths)
    nw = W.size
    st = np.zeros((trajectories, nw), np.int64)
    ct = np.zeros_like(st)
    ht = np.zeros((trajectories, nw, lmax + 1), np.int64)
    so, co, ho = np.zeros_like(st), np.zeros_like(st), np.zeros_like(ht)
    info = np.zeros((trajectories, 4), np.int64)
    y0 = np.array([cfg.initial.alpha, cfg.initial.alpha_dot, cfg.initial.beta_dot], float)
    nsub = max(8, int(math.ceil(dt / 0.0125)))
    reduced_batch(y0, float(cfg.initial.A), n_periods, dt, nsub, cf, float(cfg.rho),
                  SENSOR_CODES[cfg.sensors.model], float(cfg.sensors.error_bound),
                  cfg.observer.method == "exact", seeds, W, int(lmax), st, ct, ht, so, co, ho,
                  info)
    kk = kicks(cfg)
    additive = cfg.sensors.model == "paper_additive" and cfg.observer.method != "exact"
    out = []
    for k, w in enumerate(widths):
        if additive:
            cform = walk_mean(w, kk.mu, kk.sd)
        else:
            cform = crossing(cfg, w).samples
        for source, S, N, H in (("true", st, ct, ht), ("observed", so, co, ho)):
            ds = dwell.summarize_clusters(S[:, k], N[:, k], dt, conf)
            h = H[:, k, 1:].sum(0).astype(float)
            tot = h.sum()
            pmf = tuple(float(v) for v in (h[:PMF_N] / tot if tot else np.full(PMF_N, np.nan)))
            out.append(Prediction(w, source, dt, ds.mean_samples, ds.ci_samples, pmf,
                                  ds.n_visits, cform if source == "true" else math.nan,
                                  regime(cfg, w, source, kk), trajectories, int(info[:, 1].sum()),
                                  {"stops": int(info[:, 2].sum()),
                                   "kick_sd": kk.sd, "kick_mu": kk.mu}))
    return out
