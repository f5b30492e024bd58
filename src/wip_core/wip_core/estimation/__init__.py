"""The observers: what turns sensor readings (or the true state) into the controller's estimate.

Every observer has the Observer interface (update at a stamp, command, reset, needs_truth);
make_observer(p) builds the one observer.method names:

* 'exact' (exact.ExactObserver): the true state, needs_truth;
* 'inversion' (inversion.InversionObserver): the corrected trigonometric inversion of one
  sample (docs/observer.md);
* 'small_angle' (small_angle.SmallAngleObserver): its first-order formulas;
* 'ukf' (ukf.UKFObserver) and 'ekf' (ekf.EKFObserver): Kalman filters over the stick-slip
  model, siblings under kalman.KalmanObserver, which adds the sequential interface the
  fusion front end uses (predict_to, fuse, estimate_at, restart, rebase_encoder, health).

An Estimate's status (Why) says why it is what it is; its reason says it in words.
"""
from __future__ import annotations

from wip_core import params
from .base import ReadingObserver
from .ekf import EKFObserver
from .estimate import COVARIANCE_ORDER, Estimate, Observer, Reason, Why
from .exact import ExactObserver
from .inversion import InversionObserver
from .kalman import Fused, KalmanObserver
from .small_angle import SmallAngleObserver


def __getattr__(name: str):
    # The UKF is built on filterpy, which imports scipy.stats (0.7 s): only when it is used.
    if name == "UKFObserver":
        from .ukf import UKFObserver
        return UKFObserver
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_observer(cfg: params.Config) -> Observer:
    """Return the observer of observer.method."""
    cfg = params.config(cfg)
    m = cfg.observer.method
    if m == "exact":
        return ExactObserver()
    if m == "ukf":
        return __getattr__("UKFObserver")(cfg)
    classes = {"inversion": InversionObserver, "small_angle": SmallAngleObserver,
               "ekf": EKFObserver}
    if m not in classes:
        raise params.ParameterError("observer.method", m, ", ".join(
            map(repr, params.OBSERVER_METHODS)))
    return classes[m](cfg)


__all__ = ["COVARIANCE_ORDER", "EKFObserver", "Estimate", "ExactObserver", "Fused",
           "InversionObserver", "KalmanObserver", "Observer", "ReadingObserver", "Reason",
           "SmallAngleObserver", "UKFObserver", "Why", "make_observer"]
