"""observer.method = 'small_angle': the corrected first-order formulas.

They are for the paper accelerometer on horizontal ground; docs/observer.md,
docs/model-notes.md section 3. The paper's printed formula is kept to pin its error in the
tests.
"""
from __future__ import annotations

import math

from wip_core import params
from wip_core.sensing.sensors import Reading
from .base import ReadingObserver
from .estimate import Estimate, Reason, Why

from wip_core.compiled.jit import njit

CLIPPED = Reason.of(Why.CLIPPED)


def printed_small_angle(a2, b2, zeta, rho, gamma):
    """Return the paper's printed small-angle (alpha, u) for hard horizontal ground.

    The printed formula is wrong; see notes.
    """
    den = ((rho ** 2 + 1) * gamma - 1) * zeta + 2 * rho ** 2 * gamma
    alpha = -((rho ** 2 + 1) * zeta * a2 + ((rho ** 3 + rho) * zeta + 2 * rho ** 3) * b2) / den
    u = -((rho * zeta ** 2 + 2 * rho * gamma * zeta) * a2
          + (rho ** 2 * zeta ** 2 + 2 * rho ** 2 * zeta) * b2) / (2 * den)
    return alpha, u


@njit(cache=True)
def moving_wheel(a2, b2, sigma, zeta, rho, rho2, nu, gamma):
    """Return the corrected small-angle (alpha, u) with the wheel moving.

    With sigma = sgn beta' (0 on hard ground) and rho2 = rho ** 2:

    alpha = [(1+rho^2) d + rho (1 + (zeta+2) rho^2/zeta) b2 + nu rho^2 sigma/zeta] / gamma,
    u = (rho/2) [zeta d + (zeta+2) rho b2 + nu sigma],  d = a2 - gamma.

    Compiled, so that wip_core.harness.fastloop's loop calls these very operations.
    """
    d = a2 - gamma
    alpha = ((1 + rho2) * d + rho * (1 + (zeta + 2) * rho2 / zeta) * b2
             + nu * rho2 * sigma / zeta) / gamma
    u = 0.5 * rho * (zeta * d + (zeta + 2) * rho * b2 + nu * sigma)
    return alpha, u


@njit(cache=True)
def stuck_wheel(a2, b2, zeta, rho, rho2, nu, gamma):
    """Return (alpha, u, clipped) with the wheel stuck (beta'' = 0).

    beta'' = 0 makes b2 = alpha'' sin(alpha)/rho: tan alpha = rho b2 / d to second order,
    bounded by the stick layer (1 + rho^2) d / gamma -+ nu rho^2 / (zeta gamma) (clipped:
    it was outside, or not a number), and u = zeta (gamma alpha - d) / (2 rho).
    """
    d = a2 - gamma
    mid = (1 + rho2) * d / gamma
    half = nu * rho2 / (zeta * gamma)
    lo = mid - half
    hi = mid + half
    alpha = math.atan(rho * b2 / d) if d != 0.0 else 0.5 * (lo + hi)
    clipped = not (lo <= alpha <= hi)
    if alpha < lo:
        alpha = lo
    elif alpha > hi:
        alpha = hi
    u = zeta * (gamma * alpha - d) / (2 * rho)
    return alpha, u, clipped


@njit(cache=True)
def solve(hyp, a2, b2, zeta, rho, rho2, nu, gamma):
    """Return (alpha, u, contact, clipped) of one reading under contact hypothesis hyp.

    hyp: 0 stuck, else the friction sign; SmallAngleObserver and the compiled loop
    (harness.fastloop) call this.
    """
    if hyp != 0:
        sigma = hyp if nu > 0 else 0
        alpha, u = moving_wheel(a2, b2, sigma, zeta, rho, rho2, nu, gamma)
        return alpha, u, sigma, False
    alpha, u, clipped = stuck_wheel(a2, b2, zeta, rho, rho2, nu, gamma)
    return alpha, u, 0, clipped


def small_angle(a2, b2, sigma, zeta, rho, nu, gamma):
    """Return the corrected small-angle (alpha, u) with the wheel moving.

    moving_wheel's source run by the interpreter, so that it also takes sympy symbols (the
    tests derive the formula and compare).
    """
    return getattr(moving_wheel, "py_func", moving_wheel)(a2, b2, sigma, zeta, rho, rho ** 2,
                                                          nu, gamma)


class SmallAngleObserver(ReadingObserver):
    """The corrected small-angle formulas (paper accelerometer, horizontal ground).

    Wheel moving (or frictionless), d = a2 - gamma, sigma = sgn beta' (0 on hard ground):

        alpha = [(1 + rho^2) d + rho (1 + (zeta + 2) rho^2 / zeta) b2
                 + nu rho^2 sigma / zeta] / gamma
        u     = (rho / 2) [zeta d + (zeta + 2) rho b2 + nu sigma]

    Wheel stuck (beta'' = 0): tan alpha = rho b2 / d, bounded by the stick layer
    (1 + rho^2) d / gamma -+ nu rho^2 / (zeta gamma), and u = zeta (gamma alpha - d) / (2 rho).
    alpha' = gyro, (beta, beta') = the encoder's.
    """

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        if cfg.sensors.accel_definition != "paper":
            raise params.ParameterError(
                "observer.method", "small_angle",
                "'inversion' or 'ukf' with sensors.accel_definition = "
                f"'{cfg.sensors.accel_definition}' (the small-angle formulas are for the "
                "paper's accelerometer)")
        if (cfg.model == "hard_inclined" or cfg.surface.kind != "constant"
                or cfg.surface.z0 != 0.0):
            raise params.ParameterError("observer.method", "small_angle",
                                        "'inversion' or 'ukf' on inclined ground (the small-angle "
                                        "formulas are for z = 0)")
        super().__init__(cfg)

    def update(self, r: Reading) -> Estimate:
        why = self.check(r)
        if why is not None:
            return self.reject(r, why)
        a2, b2 = r.accel
        alpha, u, contact, clipped = solve(self.hypothesis(r), a2, b2, self.zeta, self.rho,
                                           self.rho ** 2, self.nu, self.gamma)
        if not (math.isfinite(alpha) and math.isfinite(u)):
            return self.reject(r, Reason.of(Why.BEYOND_LINEARIZATION))
        return self.accept(r, alpha, u, int(contact), CLIPPED if clipped else None)
