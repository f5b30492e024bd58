"""What an observer gives the controller, and why.

The estimate (Estimate), why (Why, Reason), and the interface every observer has (Observer).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

COVARIANCE_ORDER = ("alpha", "alpha_dot", "u", "beta", "beta_dot")


class Why(enum.Enum):
    """The typed cause of an estimate being what it is (Estimate.status).

    OK and the notes CLIPPED, BREAKAWAY, FORECAST and SLIP come with a valid estimate; the
    others with an invalid one (the last values, valid = False). Estimate.reason says the same
    in words, with the details, for logs.
    """

    OK = "ok"
    # valid, with a note
    CLIPPED = "stuck: clipped to |f| = nu"      # the stick inequality bounds alpha
    BREAKAWAY = "breakaway"                     # the wheel breaks away at this sample
    FORECAST = "forecast"                       # a Kalman filter bridged an unusable reading
    SLIP = "encoder slip"                       # the encoder is distrusted on this sample
    # invalid: the reading
    MALFORMED = "accelerometer needs 2 channels"
    NON_FINITE = "non-finite reading"
    NO_RATE = "no encoder rate"
    SATURATED = "saturated"
    OUT_OF_ORDER = "out of order"
    STALE = "stale"                             # no recent enough measurement (fusion)
    # invalid: the inversion
    NO_ROOT = "no root"
    NO_BOUND = "stuck: |f| > nu and no bound"
    UNOBSERVABLE = "torque not observable"
    BEYOND_LINEARIZATION = "reading beyond the linearization (non-finite estimate)"
    # invalid: a Kalman filter's covariance beyond repair
    RESTARTED = "filter restarted"


@dataclass(frozen=True)
class Reason:
    """A Why with its words (the text goes to Estimate.reason)."""

    why: Why
    text: str

    @classmethod
    def of(cls, why: Why) -> "Reason":
        """Return the reason in the enum's own words."""
        return cls(why, why.value)


@dataclass(frozen=True)
class Estimate:
    """What the controller is given at t_i.

    u is the torque the observer recovers: the one held since t_{i-1} (the accelerometer
    at t_i reads what that torque produced). A is the observer's integral (observer.integral).
    covariance, when the method has one, is over COVARIANCE_ORDER = (alpha, alpha_dot, u,
    beta, beta_dot). contact is the contact hypothesis used (-1/+1 slipping, 0 stuck or
    frictionless). A rejected reading gives valid=False and the last values. status says
    why (code branches on it), reason the same in words. slip: the observer distrusts the
    encoder on this sample; slip_statistic: the slip test's windowed encoder NIS (NaN when
    not tested).
    """

    alpha: float
    alpha_dot: float
    u: float
    A: float | None = None
    valid: bool = True
    beta: float = math.nan
    beta_dot: float = math.nan
    reason: str = ""
    covariance: object = None          # numpy (5, 5) over COVARIANCE_ORDER, or None
    contact: int = 0
    alpha_ddot: float = math.nan
    beta_ddot: float = math.nan
    slip: bool = False
    slip_statistic: float = math.nan
    status: Why = Why.OK


class Observer(Protocol):
    """What the loop (harness.simulate, estimation.fusion, the observer node) calls.

    needs_truth: update() is given the plant's TrueSample (the exact observer), else a
    sensors.Reading at its stamp. command(u): the torque held from the last update on.
    takes_command: the observer forecasts with that torque (a Kalman filter; the others
    ignore it), so a node subscribes to the command for it. sequential: the fusion front end
    fuses each sample at its own stamp (predict_to, fuse, estimate_at) instead of handing
    update() the readings aligned at the instant. slip: the encoder slip detector, or None.
    health(): counters for the diagnostics.
    """

    needs_truth: bool
    takes_command: bool
    sequential: bool
    slip: object

    def health(self) -> dict: ...

    def update(self, sample) -> Estimate: ...

    def command(self, u: float) -> None: ...

    def reset(self) -> None: ...
