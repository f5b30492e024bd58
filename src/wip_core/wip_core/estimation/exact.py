"""observer.method = 'exact': the noise-free seam, the controller sees the true state."""
from __future__ import annotations

from wip_core.dynamics.model import TrueSample
from .estimate import Estimate


class ExactObserver:
    """The true state as the estimate (needs_truth: update() is given the TrueSample)."""

    needs_truth = True
    takes_command = False
    sequential = False
    slip = None

    def health(self) -> dict:
        return {}

    def update(self, s: TrueSample) -> Estimate:
        return Estimate(s.alpha, s.alpha_dot, s.u, s.A, beta=s.beta, beta_dot=s.beta_dot,
                        contact=s.contact, alpha_ddot=s.alpha_ddot, beta_ddot=s.beta_ddot)

    def command(self, u: float) -> None:
        """Nothing to forecast."""

    def reset(self) -> None:
        """Nothing to forget."""
