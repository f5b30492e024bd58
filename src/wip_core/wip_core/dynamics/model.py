"""The plant: the WIP state advanced by the compiled stick-slip kernel.

The state advances one control period at a time.
"""
from __future__ import annotations

import math

import numpy as np

from wip_core.dynamics import kernel
from wip_core import params
from .model_data import (MODEL_CODES, TRUE_STATE_NAMES, TrueSample,  # noqa: F401 (here too)
                         surface_arrays)

CONTACT_NAMES = {-1: "slip_backward", 0: "stuck", 1: "slip_forward"}


class Plant:
    """The WIP of the parameters cfg (a wip_core.params.Config)."""

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.cfg = cfg
        self.model = MODEL_CODES[cfg.model]
        self.nu = 0.0 if cfg.hard else cfg.nu
        self.zeta, self.rho, self.gamma = cfg.zeta, cfg.rho, cfg.gamma
        self.zkind, self.zpar = surface_arrays(cfg)
        self.dt = cfg.dt
        self.nsub = cfg.substeps
        self.y = np.array([cfg.initial.A, cfg.initial.alpha, cfg.initial.alpha_dot,
                           cfg.initial.beta, cfg.initial.beta_dot], dtype=float)
        self.t = 0.0
        self.periods = 0
        self.u = 0.0  # no torque before the first command
        self.work = np.empty((2, 5))
        # counts: wheel stops, breakaways, chattering-guard steps, events in elog this period
        self.counts = np.zeros(4, dtype=np.int64)
        self.elog = np.zeros((64, 2))
        self.events: list[tuple[float, int]] = []  # (t, new contact mode) at located instants
        self.mode = int(kernel.initial_mode(self.y, self.u, self.zeta, self.rho, self.nu,
                                            self.gamma, self.zkind, self.zpar))

    def args(self):
        return (self.model, self.zeta, self.rho, self.nu, self.gamma, self.zkind, self.zpar)

    def z(self) -> float:
        return float(kernel.surface_z(self.y[3], self.zkind, self.zpar))

    def accelerations(self, z: float | None = None) -> tuple[float, float]:
        """(alpha'', beta'') now, under the held torque and the current contact mode.

        z: the surface height now, if the caller has it.
        """
        y = self.y.tolist()
        z = self.z() if z is None else z
        add, bdd = kernel.accelerations(self.mode, y[1], y[2], y[4], self.u, self.model,
                                        self.zeta, self.rho, self.nu, self.gamma, z)
        return float(add), float(bdd)

    def sample(self) -> TrueSample:
        z = self.z()
        add, bdd = self.accelerations(z)
        y = self.y.tolist()
        return TrueSample(self.t, y[0], y[1], y[2], y[3], y[4], add, bdd, self.u, self.mode, z)

    def advance(self, u: float, stops=()) -> list[TrueSample]:
        """Hold torque u for one control period; return the samples at ``stops``.

        ``stops`` are increasing model times strictly inside the period (sensor instants; none:
        one integration).
        """
        if not math.isfinite(u):
            raise ValueError(f"torque u = {u!r} is not finite")
        self.u = float(u)
        if self.periods == 0 and self.y[4] == 0.0 and self.nu > 0.0:
            self.mode = int(kernel.mode_at_rest(self.y, self.u, self.zeta, self.rho, self.nu,
                                                self.gamma, self.zkind, self.zpar))
        self.counts[3] = 0
        t0 = self.t
        end = t0 + self.dt
        samples = []
        for stop in (*stops, end):
            if stops:
                span = stop - self.t
                nsub = params.substeps(span, self.cfg.h)
            else:
                span, nsub = self.dt, self.nsub
            self.mode = int(kernel.advance(self.y, self.mode, self.t, self.u, span, nsub,
                                           *self.args(), self.work, self.counts, self.elog))
            k = min(int(self.counts[3]), len(self.elog))
            if k:
                self.events.extend((float(t), int(m)) for t, m in self.elog[:k])
                self.counts[3] = 0
            self.t = stop
            if stop is not end:
                samples.append(self.sample())
        self.periods += 1
        self.t = self.periods * self.dt
        return samples

    def fallen(self) -> bool:
        # Called per sensor sample by the realtime plant: floats, not a numpy reduction (10x).
        return is_fallen(*self.y.tolist(), self.cfg.fall_limit)


def is_fallen(A: float, alpha: float, alpha_dot: float, beta: float, beta_dot: float,
              fall_limit: float) -> bool:
    """Return whether |alpha| is beyond fall_limit or the state is not finite.

    Plain arithmetic: Plant.fallen calls it, and the compiled loop (harness.fastloop) compiles
    this same function.
    """
    return not (abs(alpha) <= fall_limit) or not (math.isfinite(A) and math.isfinite(alpha_dot)
                                                  and math.isfinite(beta)
                                                  and math.isfinite(beta_dot))


def a_plus(cfg: params.Config) -> float:
    """Return A+ of the alpha = 0 particular solution (model notes, section 2)."""
    cfg = params.config(cfg)
    z, r, nu = cfg.zeta, cfg.rho, cfg.nu
    return z * nu * r / (2.0 * cfg.k3 * (z + (z + 2.0) * r * r))


def branch_beta_ddot(cfg: params.Config, sign: int) -> float:
    """Return beta'' on the alpha = 0 branch: -sgn(beta') nu rho / ((zeta+2) rho^2 + zeta)."""
    cfg = params.config(cfg)
    z, r, nu = cfg.zeta, cfg.rho, cfg.nu
    return -sign * nu * r / ((z + 2.0) * r * r + z)
