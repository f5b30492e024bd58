"""The dwell-time law, part 1: the model linearised about the upright stop, its own equations.

kernel.slip_accel / stick_accel_and_force differentiated at the stop (``linearise``), the
coefficient vector the compiled reduced model reads (``coefficient_vector``, indices C_*), and
what the law covers (``check_supported``). Package docstring: wip_core.analysis.dwell_law.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wip_core import params
from wip_core.dynamics import kernel
from wip_core.dynamics.model import MODEL_CODES, a_plus, branch_beta_ddot
from wip_core.harness.fastloop_scope import check_batch


# 1: the caption's channels (a2, gyro, encoder rate); 3: every channel (b2 and the angle too).
RELATIVE = ("paper_relative", "paper_relative_all")
AGREE_REL = 0.10          # the tolerance: within 10 % of the measured mean ...
FD = 1e-6                 # central-difference step of the linearisation

# Indices of the coefficient vector handed to the compiled reduced model.
(C_LR, C_LB, C_AU, C_AN, C_BA, C_BB, C_BU, C_BN, C_LS, C_SU, C_FA, C_FU, C_NU,
 C_K1, C_K2, C_K3, C_UMAX, C_FALL, C_THR, C_APLUS, C_BSQ) = range(21)
NCOEF = 21


@dataclass(frozen=True)
class Linear:
    """First-order model about alpha = alpha' = 0 on level ground (dimensionless).

    Rolling wheel, friction sign sigma = sgn(beta'):
        alpha'' = (lr + lb beta'^2) alpha + au u + an sigma
        beta''  = (ba + bb beta'^2) alpha + bu u + bn sigma
    (lb, bb: the paper model's rho sin(alpha) beta'^2 term; 0 for no_beta_dot_sq).
    Stuck wheel: alpha'' = ls alpha + su u, and the force the contact must supply
    f = fa alpha + fu u (it sticks while |f| <= nu; rolling, beta'' = (f - nu sigma)/(2 rho)).
    Observer (paper accelerometer, the first-order inversion of these equations):
    alpha_hat = sa d + sb b2 + sn sigma_hyp, d = a2 - gamma, b2 = x''/r, sigma_hyp the
    contact hypothesis (sign of the measured rate).
    """

    lr: float
    lb: float
    au: float
    an: float
    ba: float
    bb: float
    bu: float
    bn: float
    ls: float
    su: float
    fa: float
    fu: float
    nu: float
    rho: float
    zeta: float
    gamma: float

    @property
    def det(self) -> float:
        return self.bu * self.lr - self.au * self.ba

    @property
    def sa(self) -> float:
        """Sensitivity d alpha_hat / d a2 (docs/observer.md: (1 + rho^2)/gamma)."""
        return self.bu / self.det

    @property
    def sb(self) -> float:
        """Sensitivity d alpha_hat / d b2 (docs/observer.md: rho (1+(zeta+2) rho^2/zeta)/gamma)."""
        return -self.au / self.det

    @property
    def sn(self) -> float:
        """alpha_hat per unit of the contact hypothesis (nu rho^2 / (zeta gamma))."""
        return (self.au * self.bn - self.bu * self.an) / self.det


def check_supported(cfg: params.Config) -> None:
    """Refuse, naming the parameter, what the law's linear model does not cover."""
    cfg = params.config(cfg)
    from wip_core.params import ParameterError
    where = "for the dwell law"
    check_batch(cfg, where)
    if cfg.nu <= 0.0:
        raise ParameterError("nu", cfg.nu, f"> 0 {where}")
    if cfg.surface.kind != "constant" or cfg.surface.z0 != 0.0:
        raise ParameterError("surface.kind", cfg.surface.kind,
                             f"'constant' with z0 = 0 (level ground) {where}")
    if cfg.sensors.accel_definition != "paper":
        raise ParameterError("sensors.accel_definition", cfg.sensors.accel_definition,
                             f"'paper' {where} (its linear observer)")


def linearise(cfg: params.Config) -> Linear:
    """Central differences of the kernel's accelerations about the upright, wheel at rest."""
    cfg = params.config(cfg)
    code = MODEL_CODES[cfg.model]
    zeta, rho, nu, gamma = float(cfg.zeta), float(cfg.rho), float(cfg.nu), float(cfg.gamma)

    def roll(al, a, b, u, sig):
        return np.array(kernel.slip_accel(code, al, a, b, u, sig, zeta, rho, nu, gamma, 0.0))

    def stuck(al, u):
        return np.array(kernel.stick_accel_and_force(al, 0.0, u, zeta, rho, gamma, 0.0))

    h = FD
    d_al = (roll(h, 0, 0, 0, 0.0) - roll(-h, 0, 0, 0, 0.0)) / (2 * h)
    d_al1 = (roll(h, 0, 1.0, 0, 0.0) - roll(-h, 0, 1.0, 0, 0.0)) / (2 * h)
    d_u = (roll(0, 0, 0, h, 0.0) - roll(0, 0, 0, -h, 0.0)) / (2 * h)
    d_sig = (roll(0, 0, 0, 0, 1.0) - roll(0, 0, 0, 0, -1.0)) / 2.0
    s_al = (stuck(h, 0) - stuck(-h, 0)) / (2 * h)
    s_u = (stuck(0, h) - stuck(0, -h)) / (2 * h)
    f = float
    return Linear(lr=f(d_al[0]), lb=f(d_al1[0] - d_al[0]), au=f(d_u[0]), an=f(d_sig[0]),
                  ba=f(d_al[1]), bb=f(d_al1[1] - d_al[1]), bu=f(d_u[1]), bn=f(d_sig[1]),
                  ls=f(s_al[0]), su=f(s_u[0]), fa=f(s_al[1]), fu=f(s_u[1]),
                  nu=nu, rho=rho, zeta=zeta, gamma=gamma)


def stop_beta_ddot(cfg: params.Config) -> float:
    """Return beta'' of the wheel rolling forward on the alpha = 0 branch (closed form)."""
    cfg = params.config(cfg)
    return branch_beta_ddot(cfg, 1)


def coefficient_vector(cfg: params.Config, lin: Linear | None = None) -> np.ndarray:
    cfg = params.config(cfg)
    lin = lin or linearise(cfg)
    cf = np.zeros(NCOEF)
    cf[C_LR], cf[C_LB], cf[C_AU], cf[C_AN] = lin.lr, lin.lb, lin.au, lin.an
    cf[C_BA], cf[C_BB], cf[C_BU], cf[C_BN] = lin.ba, lin.bb, lin.bu, lin.bn
    cf[C_LS], cf[C_SU], cf[C_FA], cf[C_FU], cf[C_NU] = lin.ls, lin.su, lin.fa, lin.fu, lin.nu
    cf[C_K1], cf[C_K2], cf[C_K3] = cfg.k1, cfg.k2, cfg.k3
    cf[C_UMAX], cf[C_FALL] = cfg.torque_limit, cfg.fall_limit
    cf[C_THR] = cfg.observer.stick_threshold
    cf[C_APLUS] = a_plus(cfg)
    # The beta'^2 stiffness correction is followed up to rho beta'^2 = gamma / 2, where the
    # first-order inversion's noise gain has doubled (it is singular at rho beta'^2 = gamma);
    # beyond, the coefficients are frozen (far from the layer; see docs/analysis.md).
    cf[C_BSQ] = 0.5 * lin.gamma / lin.rho
    return cf
