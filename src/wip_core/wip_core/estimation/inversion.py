"""observer.method = 'inversion': readings inverted into (alpha, alpha', u, A, beta, beta').

The paper's section 3, corrected (docs/model-notes.md section 3; docs/observer.md): the
accelerometer's two components and the equations of motion give one trigonometric equation
in alpha per reading (inversion_algebra, which also finds its roots); the gyro gives alpha',
the encoder beta and beta'.

Because the accelerometer at t_i reads the accelerations produced by the torque held since
t_{i-1}, the u recovered at t_i is that held torque (TrueSample.u), not the one about to be
commanded.

On soft ground with the wheel at rest (|beta'| <= observer.stick_threshold) the inclusion
becomes beta'' = 0 plus the inequality |f| <= nu. beta'' = 0 and the accelerometer pin alpha;
a solution violating |f| <= nu (noise) is moved to the nearest alpha with |f| = nu, i.e. the
inequality bounds the estimate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wip_core import params
from wip_core.dynamics import kernel
from wip_core.dynamics.model import MODEL_CODES
from wip_core.sensing.sensors import Reading, accel_code, surface_dz
from .base import ReadingObserver
from .estimate import Estimate, Reason, Why
from .inversion_algebra import (A1, ACC0, ACC1, B1, DEFN, DMOUNT, GAMMA, MODEL, NO_BOUND,
                                NO_ROOT, NO_ROOT_STUCK, NOTE_BREAKAWAY, NOTE_CLIPPED, NOTE_NONE,
                                NPAR, NU, OK, RHO, Z, ZB, ZETA, accelerations, invert)


@dataclass(frozen=True)
class Solution:
    """The inversion of one reading.

    alpha and the held torque u under contact hypothesis ``contact`` (-1/+1 slipping, 0 stuck or
    frictionless); note: CLIPPED or BREAKAWAY, or None.
    """

    alpha: float
    u: float
    contact: int
    note: Reason | None = None


CLIPPED = Reason.of(Why.CLIPPED)
BREAKAWAY = Reason.of(Why.BREAKAWAY)
NOTES = {NOTE_NONE: None, NOTE_CLIPPED: CLIPPED, NOTE_BREAKAWAY: BREAKAWAY}
FAILED = {NO_ROOT: Reason.of(Why.NO_ROOT), NO_ROOT_STUCK: Reason(Why.NO_ROOT, "no root (stuck)"),
          NO_BOUND: Reason.of(Why.NO_BOUND)}


class InversionObserver(ReadingObserver):
    """The corrected trigonometric inversion, for either accelerometer definition.

    With p = K + M D - acc and q = M E at alpha (module docstring), alpha is the root of

        g(alpha) = p0 q1 - p1 q0

    nearest the seed alpha_{i-1} + (t_i - t_{i-1}) (alpha'_{i-1} + gyro_i) / 2, and

        u = -(p . q) / (q . q),   alpha' = gyro,   (beta, beta') = the encoder's.

    Stuck (|beta'| <= observer.stick_threshold on soft ground) the hypothesis is beta'' = 0;
    a root whose stuck force breaks |f| <= nu is replaced by the nearer of the bound |f| = nu
    and a breakaway (a slip root whose stuck force exceeds nu with its sign).
    """

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        super().__init__(cfg)
        self.par = np.zeros(NPAR)
        self.par[DEFN] = accel_code(cfg)
        self.par[MODEL] = MODEL_CODES[cfg.model]
        self.par[ZETA], self.par[RHO], self.par[NU], self.par[GAMMA] = (self.zeta, self.rho,
                                                                        self.nu, self.gamma)
        self.par[DMOUNT] = cfg.sensors.mount_distance

    def load(self, r: Reading) -> None:
        par = self.par
        par[A1], par[ACC0], par[ACC1], par[B1] = r.gyro, r.accel[0], r.accel[1], r.encoder_velocity
        par[Z] = kernel.surface_z(r.encoder_angle, self.zkind, self.zpar)
        par[ZB] = surface_dz(r.encoder_angle, self.zkind, self.zpar)

    def solve(self, r: Reading) -> Solution | Reason:
        """Return the inversion of r, or why there is none (NO_ROOT, NO_BOUND)."""
        self.load(r)
        st, alpha, u, contact, note = invert(self.hypothesis(r), self.seed(r), self.nu, self.par)
        if st != OK:
            return FAILED[st]
        return Solution(alpha, float(u), contact, NOTES[note])

    def update(self, r: Reading) -> Estimate:
        why = self.check(r)
        if why is not None:
            return self.reject(r, why)
        sol = self.solve(r)
        if isinstance(sol, Reason):
            return self.reject(r, sol)
        if not math.isfinite(sol.u):
            return self.reject(r, Reason.of(Why.UNOBSERVABLE))
        add, bdd = accelerations(sol.contact, sol.alpha, sol.u, self.par)
        return self.accept(r, sol.alpha, sol.u, sol.contact, sol.note, float(add), float(bdd))
