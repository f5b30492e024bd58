"""The discrete PID of the paper: u_i = k1 alpha_i + k2 alpha'_i + k3 A_i."""
from __future__ import annotations

import math

from wip_core import params


def pid_step(k1: float, k2: float, k3: float, dt: float, torque_limit: float, A: float,
             alpha_prev: float, alpha: float, alpha_dot: float) -> tuple[float, float]:
    """Return (u, A) of one update: A stepped by the trapezoid from alpha_prev (NaN: none).

    Plain arithmetic on floats, so that the compiled loop (harness.fastloop) compiles this
    same function; a torque_limit of 0 is no limit.
    """
    if not math.isnan(alpha_prev):
        A += 0.5 * dt * (alpha_prev + alpha)
    u = k1 * alpha + k2 * alpha_dot + k3 * A
    if torque_limit > 0.0:
        u = min(max(u, -torque_limit), torque_limit)
    return u, A


class DiscretePID:
    """A_i is the trapezoidal integral of the alpha the controller is given (the observed one).

    The first update only records alpha; A starts at ``A0``.
    """

    def __init__(self, k1: float, k2: float, k3: float, dt: float, A0: float = 0.0,
                 torque_limit: float = 0.0):
        self.k1, self.k2, self.k3 = k1, k2, k3
        self.dt = dt
        self.A = A0
        self.torque_limit = torque_limit
        self._alpha_prev = math.nan      # none yet

    @classmethod
    def from_params(cls, cfg: params.Config) -> "DiscretePID":
        cfg = params.config(cfg)
        return cls(cfg.k1, cfg.k2, cfg.k3, cfg.dt, cfg.initial.A, cfg.torque_limit)

    def restart(self) -> None:
        """Restart after a pause (a deactivated controller): A is kept, the trapezoid starts anew.

        The trapezoid starts anew since the alpha of the last update is not the one next to the
        coming one.
        """
        self._alpha_prev = math.nan

    def update(self, alpha: float, alpha_dot: float) -> float:
        if not (math.isfinite(alpha) and math.isfinite(alpha_dot)):
            raise ValueError(f"PID input not finite: alpha={alpha!r}, alpha_dot={alpha_dot!r}")
        u, self.A = pid_step(self.k1, self.k2, self.k3, self.dt, self.torque_limit, self.A,
                             self._alpha_prev, alpha, alpha_dot)
        self._alpha_prev = alpha
        return u
