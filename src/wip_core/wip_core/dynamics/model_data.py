"""What the plant shares without numba: model and surface codes, surface arrays, the sample.

The gains check (wip_core.control.stability) and the ROS contract (wip_ros.contract) run
in processes that never load compiled code, the PID node and the bring-up: they take these
from here, not from wip_core.dynamics.model, whose import compiles or loads the kernel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wip_core import params

# Model codes (names in wip_core.params.MODELS).
PAPER = 0              # section 2 as printed, with the rho*sin(alpha-z)*beta'^2 term
NO_BETA_DOT_SQ = 1     # the same without that term (what a Lagrangian derivation gives)
HARD_INCLINED = 2      # reduced equation (EqPendulumOnWheel1WithStab), nu = 0, z = const
HARD_HORIZONTAL = 3    # reduced equation (EqPendulumOnWheel0WithStab), nu = 0, z = 0

# Surface profile codes z(beta).
Z_CONSTANT = 0         # zpar = [z0]
Z_SINUSOID = 1         # zpar = [z0, amplitude, wavenumber (1/rad of wheel turn), phase]
Z_PIECEWISE = 2        # zpar = [n, b_1..b_{n-1}, z_1..z_n]: z = z_k on [b_{k-1}, b_k)

MODEL_CODES = {"paper": PAPER, "no_beta_dot_sq": NO_BETA_DOT_SQ,
               "hard_inclined": HARD_INCLINED, "hard_horizontal": HARD_HORIZONTAL}


def surface_arrays(cfg: params.Config) -> tuple[int, np.ndarray]:
    """(surface code, its parameter array zpar) of the validated parameters cfg."""
    cfg = params.config(cfg)
    kind = cfg.surface.kind
    if kind == "constant":
        return Z_CONSTANT, np.array([cfg.surface.z0], dtype=float)
    if kind == "sinusoid":
        return Z_SINUSOID, np.array([cfg.surface.z0, cfg.surface.amplitude,
                                     cfg.surface.wavenumber, cfg.surface.phase], dtype=float)
    b, z = cfg.surface.breaks, cfg.surface.values
    return Z_PIECEWISE, np.array([len(z), *b, *z], dtype=float)


@dataclass(frozen=True)
class TrueSample:
    """The plant's state at t with the torque u that is being held (what sensors see)."""

    t: float
    A: float
    alpha: float
    alpha_dot: float
    beta: float
    beta_dot: float
    alpha_ddot: float
    beta_ddot: float
    u: float
    contact: int
    z: float


# The state's names as /wip/true_state and the CSVs carry them (t is the stamp).
TRUE_STATE_NAMES = tuple(f for f in TrueSample.__dataclass_fields__ if f != "t")
