"""What every observer of sensor readings shares.

The reading checks, the seed of the next root search, the contact hypothesis and the observer's
integral A.
"""
from __future__ import annotations

import math

from wip_core import params
from wip_core.dynamics.model import surface_arrays
from wip_core.sensing.sensors import Reading
from .estimate import Estimate, Reason, Why


# One reading's bookkeeping, as plain arithmetic: ReadingObserver calls these, and the compiled
# loop (harness.fastloop) compiles the same functions.
def gyro_seed(t_prev: float, alpha_prev: float, alpha_dot_prev: float, t: float,
              gyro: float) -> float:
    """Return the previous alpha advanced to t by the trapezoid of the gyro."""
    return alpha_prev + 0.5 * (t - t_prev) * (alpha_dot_prev + gyro)


def contact_hypothesis(nu: float, stick_threshold: float, beta_dot: float) -> int:
    """Return 0 (a wheel at rest on soft ground) or the friction sign sgn(beta').

    1 when frictionless: the sign does not enter.
    """
    if nu <= 0.0:
        return 1
    if abs(beta_dot) <= stick_threshold:
        return 0
    return 1 if beta_dot > 0.0 else -1


def integral_step(formula: bool, k1: float, k2: float, k3: float, t_prev: float,
                  alpha_prev: float, alpha_dot_prev: float, A_prev: float, t: float,
                  alpha: float, u: float) -> float:
    """Return the observer's A at t from the previous estimate and this one's alpha and u.

    The trapezoid of the estimated alpha, or (formula) A recovered from the PID law
    u = k1 alpha + k2 alpha' + k3 A of the previous sample (u was commanded there) plus the
    trapezoid step.
    """
    step = 0.5 * (t - t_prev) * (alpha_prev + alpha)
    if formula:
        return (u - k1 * alpha_prev - k2 * alpha_dot_prev) / k3 + step
    return A_prev + step


class ReadingObserver:
    """Base of the observers that read sensors.Reading (inversion, small-angle, UKF, EKF).

    The last accepted estimate is kept (t, alpha, alpha_dot, A, u, beta, beta_dot): a rejected
    reading returns it with valid = False. The integral A steps by the trapezoid of the
    estimated alpha, or (observer.integral = 'formula') is recovered from the PID law
    u = k1 alpha + k2 alpha' + k3 A of the previous sample.
    """

    needs_truth = False
    takes_command = False
    sequential = False
    slip = None

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.cfg = cfg
        self.hard = cfg.hard
        self.nu = 0.0 if self.hard else cfg.nu
        self.zeta, self.rho, self.gamma = cfg.zeta, cfg.rho, cfg.gamma
        self.k1, self.k2, self.k3 = cfg.k1, cfg.k2, cfg.k3
        self.integral = cfg.observer.integral
        if self.integral == "formula" and self.k3 == 0.0:
            raise params.ParameterError("observer.integral", "formula", "'trapezoid' when k3 = 0")
        self.stick_threshold = cfg.observer.stick_threshold
        self.zkind, self.zpar = surface_arrays(cfg)
        self.rejected = 0
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        self.t = None                          # time of the last accepted reading
        self.alpha = cfg.initial.alpha        # prior until the first accepted reading
        self.alpha_dot = cfg.initial.alpha_dot
        self.A = cfg.initial.A
        self.u = 0.0
        self.beta = cfg.initial.beta
        self.beta_dot = cfg.initial.beta_dot

    def command(self, u: float) -> None:
        """Ignore the command: an instant's inversion does not forecast."""

    def health(self) -> dict:
        return {}

    def check(self, r: Reading) -> Reason | None:
        """Why r cannot be inverted, or None."""
        try:
            if len(r.accel) != 2:
                return Reason.of(Why.MALFORMED)
        except TypeError:
            return Reason.of(Why.MALFORMED)
        vals = (r.t, r.gyro, r.accel[0], r.accel[1], r.encoder_angle)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            return Reason.of(Why.NON_FINITE)
        if not (isinstance(r.encoder_velocity, (int, float))
                and math.isfinite(r.encoder_velocity)):
            return Reason.of(Why.NO_RATE)
        if r.saturated:
            return Reason(Why.SATURATED, "saturated: " + ",".join(r.saturated))
        if self.t is not None and not r.t > self.t:
            return Reason.of(Why.OUT_OF_ORDER)
        return None

    def seed(self, r: Reading) -> float:
        """Return the previous alpha advanced to r.t by the trapezoid of the gyro."""
        if self.t is None:
            return self.alpha
        return gyro_seed(self.t, self.alpha, self.alpha_dot, r.t, r.gyro)

    def reject(self, r: Reading, reason: Reason) -> Estimate:
        """Return the last estimate, invalid, with why."""
        self.rejected += 1
        return Estimate(self.alpha, self.alpha_dot, self.u, self.A, False, beta=self.beta,
                        beta_dot=self.beta_dot, reason=reason.text, status=reason.why)

    def accept(self, r: Reading, alpha: float, u: float, contact: int,
               note: Reason | None = None, alpha_ddot: float = math.nan,
               beta_ddot: float = math.nan, covariance=None, alpha_dot: float | None = None,
               beta: float | None = None, beta_dot: float | None = None, slip: bool = False,
               slip_statistic: float = math.nan) -> Estimate:
        """Record an estimate (alpha' and the wheel default to the readings) and return it."""
        alpha_dot = r.gyro if alpha_dot is None else alpha_dot
        beta = r.encoder_angle if beta is None else beta
        beta_dot = r.encoder_velocity if beta_dot is None else beta_dot
        if self.t is None:
            A = self.A
        else:
            A = integral_step(self.integral == "formula", self.k1, self.k2, self.k3, self.t,
                              self.alpha, self.alpha_dot, self.A, r.t, alpha, u)
        self.t, self.alpha, self.alpha_dot, self.A, self.u = r.t, alpha, alpha_dot, A, u
        self.beta, self.beta_dot = beta, beta_dot
        return Estimate(alpha, alpha_dot, u, A, True, beta=beta, beta_dot=beta_dot,
                        reason="" if note is None else note.text, covariance=covariance,
                        contact=contact, alpha_ddot=alpha_ddot, beta_ddot=beta_ddot, slip=slip,
                        slip_statistic=slip_statistic,
                        status=Why.OK if note is None else note.why)

    def hypothesis(self, r: Reading) -> int:
        """Return the contact hypothesis of r.

        0 stuck (wheel at rest on soft ground), else the friction sign sgn(beta') (1 when
        frictionless: the sign does not enter).
        """
        return contact_hypothesis(self.nu, self.stick_threshold, r.encoder_velocity)
