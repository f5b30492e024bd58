"""The dwell-time law: how long the wheel stays in the layer |beta'| < w (docs/analysis.md).

The paper's section 5 asserts a mean time of 2 dt near the upright position. The derivation
in docs/analysis.md replaces it by a law with three layers, all built here from the model's
own equations (no number is taken from a Monte Carlo run):

1. The identity every estimate rests on (renewal-reward / Kac): the mean visit length is
   E[samples in the layer] / E[entries into it] = 1 / <P(exit at the next sample)>, the exit
   chance averaged over where the process sits in the layer. The paper's 2 dt is the case
   P(exit) = 1/2 everywhere.
2. Closed forms (exact for the idealised processes named, the limits the tests pin):
   * ``crossing``: the noise-free crossing (relative errors vanish at beta' = 0): the wheel
     decelerates through (0, w) at the closed-form beta'' = -nu rho / ((zeta+2) rho^2 + zeta)
     (time w/|beta''|), stops, sticks while the unstable stuck loop grows until the contact
     needs more than nu, then breaks away backwards and leaves through -w. The stick and the
     backward exit come from the linearised loop, in closed form per period.
   * ``walk_mean``: a random walk with drift mu and stationary increments D passing through
     (-w, w) (far from its start) spends on average n = 2 w / E[min(|D|, 2 w)] samples per
     visit (renewal theorem: its occupation density is flat, 1/|mu|, whatever the increments'
     correlation); n -> 2 w / |mu| as the kicks vanish and n -> 1 as they grow beyond w.
     ``walk_pmf`` gives the visit-length distribution (iid Gaussian kicks, entered with the
     flux density ``entry_density``: concentrated at the edges when the kicks are small).
   * ``geometric``: the paper's limit: P(n) = (1-q) q^(n-1) when each sample is in the layer
     with the same chance q whatever came before: for a walk with kicks much wider than the
     layer q = 2 w f_D(0); for the measured rate beta' + e, e ~ U(-b, b) with b >> |beta'|,
     q = w / b. It is geometric(1/2) (mean 2 dt) only where q = 1/2.
   * ``kicks``: the per-period increment of beta' of the noisy linearised loop (drift and
     standard deviation, its autocorrelation): the paper's additive sensor errors reach the
     torque through the observer's small-angle sensitivities and the PID.
3. ``predict``: the reduced model, the same loop linearised in alpha, alpha' and the errors
   but keeping what the closed forms leave out: the stick-slip contact at beta' = 0 (stops,
   sticking, breakaways, located within the period), the contact hypothesis the observer
   takes from the sign of the measured rate, the kicks' correlation through the loop, the
   slow drift of the PID's integral, beta'-dependent stiffness (the paper model's beta'^2
   term), and the Monte Carlo's protocol (initial state, duration, censoring). Its closed-form
   solution per contact mode (cosh/sinh per period) is integrated for many trajectories; the
   mean and P(n) carry their own statistical CI. It covers the engine's settings with the
   paper accelerometer, constant level ground, the 'inversion' or 'exact' observer and the
   paper sensor models.

Pure numpy/numba, no ROS. The parts: .linear, .reduced (compiled), .closed_forms, .prediction.
"""
from __future__ import annotations

from .linear import (AGREE_REL, FD, Linear, NCOEF, RELATIVE, check_supported,
                     coefficient_vector, linearise, stop_beta_ddot)
from .reduced import (advance_linear, mode_solution, observe, reduced_batch, reduced_trajectory,
                      sample_accel)
from .closed_forms import (Crossing, Kicks, crossing, entry_density, expected_min_abs,
                           geometric_q_measured, geometric_q_walk, kac_mean, kicks, walk_mean,
                           walk_pmf)
from .prediction import (PMF_N, Prediction, predict, regime)

__all__ = ["AGREE_REL", "FD", "Linear", "NCOEF", "RELATIVE", "check_supported",
           "coefficient_vector", "linearise", "stop_beta_ddot", "advance_linear", "mode_solution",
           "observe", "reduced_batch", "reduced_trajectory", "sample_accel", "Crossing", "Kicks",
           "crossing", "entry_density", "expected_min_abs", "geometric_q_measured",
           "geometric_q_walk", "kac_mean", "kicks", "walk_mean", "walk_pmf", "PMF_N", "Prediction",
           "predict", "regime"]
