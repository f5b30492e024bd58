"""Encoder slip detection from the filter's own innovation on the encoder channel(s).

The UKF and EKF predict what the encoder should count from the inertial sensors and the
model (the prior mean is corrected by the gyro and the accelerometer every sample, and the
forecast integrates the wheel from the equations of motion). The tested innovation is
the counted angle's increment over the last period minus the forecast wheel increment (and,
when the sensor measures the rate, the rate innovation), y_e, with its predicted covariance
S_ee from the filter (the two counted angles' noise included): the increment's variance does
not grow while the encoder is distrusted, as the absolute angle's would. The normalized
innovation squared

    NIS = y_e^T S_ee^-1 y_e

chi-square with m degrees of freedom (m = 1: counted angle; m = 2: angle and measured rate)
when the filter is consistent and the encoder does not slip. The test sums the last
``slip.window`` NIS values (W m degrees of freedom; W = 1 is the per-sample test, larger W
trades detection delay for sensitivity to small slips) and raises an alarm when the sum
exceeds the chi-square quantile of probability 1 - ``slip.false_alarm_rate``: under no-slip
noise and a consistent filter a sample raises a false alarm with that probability for W = 1,
and with at most that probability for W > 1 (an alarm also needs the overlapping sums before
it not to have fired; measured about half for W = 4). test/test_slip.py measures it over a
long run. After an alarm the window restarts and the encoder stays distrusted for
``slip.hold`` further samples (a slip that continues while the wheel barely turns stays
flagged); a new alarm during the hold extends it. After ``slip.max_flagged`` consecutive
flagged samples the filter re-locks on the encoder (a resync: the counted angle is taken as
it is and the wheel-rate variance reopened), so a filter whose own wheel forecast went wrong
cannot lock the encoder out for good.

While flagged, the filter leaves the encoder channels out of its correction and absorbs the
angle innovation into an encoder offset, so the angle channel measures increments from then
on: after the slip the filter trusts the encoder again without the lasting offset the slip
left in the counted angle (sensors.py adds one) being read as wheel motion.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from wip_core import params

# The slip.* parameters are declared in params.py (a parameter file validates without
# importing this module).


@dataclass(frozen=True)
class Decision:
    flag: bool           # distrust the encoder on this sample
    alarm: bool          # the test fired on this sample (flag may also come from the hold)
    statistic: float     # the windowed NIS sum (NaN when not tested)
    reason: str
    resync: bool = False  # flagged too long: trust the encoder again from its present count


def normalized_square(y, S) -> float:
    """Return y^T S^-1 y (NaN for a singular S): the 1- and 2-channel cases in closed form."""
    if len(y) == 1:
        return float(y[0] * y[0] / S[0, 0]) if S[0, 0] != 0.0 else math.nan
    if len(y) == 2:
        a, b, c = S[0, 0], 0.5 * (S[0, 1] + S[1, 0]), S[1, 1]
        det = a * c - b * b
        if det == 0.0:
            return math.nan
        return float((c * y[0] * y[0] - 2.0 * b * y[0] * y[1] + a * y[1] * y[1]) / det)
    try:
        return float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        return math.nan


class SlipDetector:
    """Windowed chi-square test of the encoder NIS; counters for diagnostics."""

    def __init__(self, cfg: params.Config, dof: int):
        cfg = params.config(cfg)
        self.enabled = bool(cfg.slip.detect)
        self.rate = float(cfg.slip.false_alarm_rate)
        self.window = int(cfg.slip.window)
        self.hold = int(cfg.slip.hold)
        self.max_flagged = int(cfg.slip.max_flagged)
        self.dof = int(dof)
        from scipy.stats import chi2    # 0.7 s to import: only where a Kalman filter runs
        # thresholds for a partly filled window (start-up, after an alarm): n samples, n m dof
        self.thresholds = [math.nan] + [float(chi2.isf(self.rate, n * self.dof))
                                        for n in range(1, self.window + 1)]
        self.threshold = self.thresholds[-1]
        self.reset()

    def reset(self) -> None:
        self.nis: deque = deque(maxlen=self.window)
        self.hold_left = 0
        self.flagged_prev = False
        self.tested = 0          # samples tested
        self.alarms = 0          # samples on which the test fired
        self.flagged = 0         # samples with the encoder distrusted (alarms + hold)
        self.episodes = 0        # runs of flagged samples
        self.skipped = 0         # samples not tested (no correction, first reading, bad values)
        self.resyncs = 0         # flagged runs cut at slip.max_flagged samples
        self.run = 0             # consecutive flagged samples
        self.last_statistic = math.nan

    def untested(self) -> Decision:
        """Skip a sample without an encoder correction: nothing to test, the hold does not run."""
        self.skipped += 1
        return Decision(False, False, math.nan, "")

    def test(self, y, S) -> Decision:
        """y: encoder innovation (m,), S: its predicted covariance (m, m)."""
        y = np.atleast_1d(np.asarray(y, dtype=float))
        S = np.atleast_2d(np.asarray(S, dtype=float))
        nis = normalized_square(y, S)
        if not math.isfinite(nis) or nis < 0.0:
            return self.untested()
        self.tested += 1
        self.nis.append(nis)
        stat = float(sum(self.nis))
        thr = self.thresholds[len(self.nis)]
        self.last_statistic = stat
        alarm = stat > thr
        if alarm:
            self.alarms += 1
            self.nis.clear()
            self.hold_left = self.hold
            flag = True
            reason = f"encoder slip: NIS {stat:.3g} > {thr:.3g}"
        elif self.hold_left > 0:
            self.hold_left -= 1
            flag = True
            reason = f"encoder slip: hold ({self.hold_left} more)"
        else:
            flag = False
            reason = ""
        if flag and self.max_flagged and self.run >= self.max_flagged:
            # A filter that distrusts the encoder for long loses the wheel rate, and its
            # forecast increments then disagree with every count: re-lock on the encoder.
            self.resyncs += 1
            self.run = 0
            self.hold_left = 0
            self.nis.clear()
            self.flagged_prev = False
            return Decision(False, alarm, stat, f"encoder slip: resync after {self.max_flagged} "
                            "flagged samples", True)
        if flag:
            self.flagged += 1
            self.run += 1
            if not self.flagged_prev:
                self.episodes += 1
        else:
            self.run = 0
        self.flagged_prev = flag
        return Decision(flag, alarm, stat, reason)

    def diagnostics(self) -> dict[str, str]:
        """Key/value pairs for a diagnostics entry (strings, as diagnostic_msgs/KeyValue)."""
        return {
            "slip_detect": str(self.enabled).lower(),
            "slip_false_alarm_rate": f"{self.rate:g}",
            "slip_threshold": f"{self.threshold:.6g}",
            "slip_samples_tested": str(self.tested),
            "slip_alarms": str(self.alarms),
            "slip_samples_flagged": str(self.flagged),
            "slip_episodes": str(self.episodes),
            "slip_resyncs": str(self.resyncs),
            "slip_last_statistic": f"{self.last_statistic:.6g}",
        }
