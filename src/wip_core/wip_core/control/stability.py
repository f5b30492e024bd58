"""Are the PID gains stable? The linearised discrete closed loop at the upright equilibrium.

What is linearised (docs/model.md, "Stability check of the gains"):

* The plant: alpha'' of the code's own equations (``kernel.slip_accel`` and
  ``kernel.stick_accel_and_force``, differentiated by central differences) about alpha = 0,
  alpha' = 0, the wheel at rest (beta' = 0) and the torque u* that holds alpha'' = 0 there
  (0 on hard level ground, k3 A+ on the soft ground's rolling branch; on an incline the
  holding torque, which the integral A supplies). The inclination z is
  frozen at its value under the wheel at ``initial.beta`` (exact for a constant surface). At
  beta' = 0 neither beta nor beta' enters alpha'' to first order, so the closed loop is block
  triangular: the wheel's angle and speed are integrators the PID does not regulate
  (eigenvalue 1 whatever the gains) and are left out; the radius is that of the pendulum and
  the PID.
* Two contact modes, where the model has them. ``rolling``: the wheel moves (the hard-ground
  equations; on soft ground the friction -nu sgn(beta') only shifts u*, so forward and
  backward are reported apart only where they differ, on an incline). ``stuck``: the wheel
  held by the soft surface (beta'' = 0, alpha'' = gamma sin(alpha) - 2 rho u / zeta), where
  the model has friction (nu > 0, not the hard models) and the surface can hold the wheel at
  upright (|gamma sin z| <= nu).
* The loop's timing is that of ``loop.closed_loop`` and ``kernel.run_exact_pid``: the
  command computed from the sample at t_i is held over [t_i, t_{i+1}) (zero-order hold, no
  delay); the PID updates A_i = A_{i-1} + dt (alpha_{i-1} + alpha_i) / 2 and then
  u_i = k1 alpha_i + k2 alpha'_i + k3 A_i. The discrete state is the PID's own,
  (alpha_i, alpha'_i, A_{i-1}, alpha_{i-1}), and the plant's period map is
  expm(dt [[F, G], [0, 0]]). With k3 = 0 the integral is not fed back and is left out like the
  wheel. The loop is the one closed on the true state (observer.method 'exact'); an
  observer's own dynamics are not part of it.

Which linearisation governs. The stuck wheel on the paper's soft ground needs
k1 > zeta gamma / (2 rho) (25 for the paper) even in continuous time, since the torque acts
on the pendulum only through 2 rho / zeta (with dt = 0.1 that loop is still unstable at
k1 = 30). Its motion is harmless while it leaves the stick layer (the force the contact must
supply reaches nu) at a small angle: the wheel breaks away and the rolling loop takes over
(the stick-slip cycle of the paper). So the rolling linearisation governs, and the stuck one
counts as well only where it is stable (the final approach to upright is then stuck) or where
its unstable motion leaves the stick layer only beyond ``SMALL_ANGLE`` (friction too strong to
let the wheel roll before the pendulum is far from upright). The layer is measured along the
stuck loop's dominant eigenvector. ``GainCheck.radius`` is the worst over the linearisations
that govern; ``radii`` has all of them.

The paper model's rho sin(alpha - z) beta'^2 term makes the rolling loop's stiffness
gamma - rho beta'^2 while the wheel rolls at speed beta': a fast-rolling wheel helps. The
check takes the wheel at rest, where every rolling phase ends (the friction decelerates it),
so it is exact there and conservative at the monotonic (real-eigenvalue) crossing of k1:
there the wheel rolls fast (docs/model.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from wip_core import params
from wip_core.dynamics.model_data import MODEL_CODES, surface_arrays
from wip_core.compiled.jit import plain_module

LABELS = {"rolling": "rolling wheel", "rolling forward": "wheel rolling forward",
          "rolling backward": "wheel rolling backward", "stuck": "stuck wheel"}
FD_STEP = 1e-6   # central differences of smooth (trigonometric, rational) accelerations
# The rolling linearisation vouches for the loop only if the wheel breaks away while the angle
# is still small. With the paper's gains the noise-free loop survives a stick layer of 0.30 rad
# and falls from 0.35 rad (nu = 3 against 3.5; 0.17 against 0.35 rad with k1 = 1.3).
SMALL_ANGLE = 0.25


@dataclass(frozen=True)
class LinearPlant:
    """The linearised plant in one contact mode: alpha'' ~ F (alpha, alpha') + G (u - u0).

    f_grad: for the stuck wheel, d f / d(alpha, alpha', u) of the force the contact must supply
    (None otherwise), f0 that force at the equilibrium.
    """

    name: str
    F: np.ndarray
    G: np.ndarray
    u0: float
    f_grad: np.ndarray | None = None
    f0: float = 0.0


@dataclass(frozen=True)
class GainCheck:
    radius: float                 # worst spectral radius over the governing linearisations
    radii: dict                   # every linearisation: name -> spectral radius
    governing: tuple              # the names that decide ``stable``
    stable: bool                  # radius < 1
    margin: float                 # 1 - radius
    reason: str


def _derivatives(fn, u0: float) -> tuple[float, np.ndarray]:
    """fn(alpha, alpha', u) and its gradient at (0, 0, u0)."""
    h = FD_STEP
    x0 = np.array([0.0, 0.0, u0])
    grad = np.empty(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        grad[j] = (fn(*(x0 + e)) - fn(*(x0 - e))) / (2.0 * h)
    return fn(*x0), grad


def _companion(grad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    F, G = np.array([[0.0, 1.0], [grad[0], grad[1]]]), np.array([0.0, grad[2]])
    F.setflags(write=False)   # cached and shared between calls
    G.setflags(write=False)
    return F, G


@lru_cache(maxsize=1)
def _kernel():
    """Return the kernel with plain-Python functions (compiled.jit.plain_module): no numba."""
    return plain_module("wip_core.dynamics.kernel")


def _model_key(cfg: params.Config) -> tuple:
    zkind, zpar = surface_arrays(cfg)
    z = float(_kernel().surface_z(cfg.initial.beta, zkind, zpar))
    return (cfg.model, float(cfg.zeta), float(cfg.rho), float(cfg.nu), float(cfg.gamma), z)


@lru_cache(maxsize=64)
def _linear_plants(model: str, zeta: float, rho: float, nu: float, gamma: float, z: float
                   ) -> tuple[LinearPlant, ...]:
    code = MODEL_CODES[model]
    slip_accel = _kernel().slip_accel
    stick_accel_and_force = _kernel().stick_accel_and_force
    hard = params.is_hard(model)
    nu = 0.0 if hard else nu
    plants = []
    sigmas = (1.0, -1.0) if nu > 0.0 else (0.0,)
    rolling = []
    for sigma in sigmas:
        def add(al, a, u, sigma=sigma):
            return slip_accel(code, al, a, 0.0, u, sigma, zeta, rho, nu, gamma, z)[0]
        # alpha'' is affine in u at alpha = alpha' = 0: two evaluations give u*.
        a0, a1 = add(0.0, 0.0, 0.0), add(0.0, 0.0, 1.0)
        u0 = -a0 / (a1 - a0) if a1 != a0 else 0.0
        _, grad = _derivatives(add, u0)
        rolling.append((grad, u0))
    same = len(rolling) == 1 or np.allclose(rolling[0][0], rolling[1][0], rtol=1e-9, atol=1e-12)
    names = ("rolling",) if same else ("rolling forward", "rolling backward")
    for name, (grad, u0) in zip(names, rolling):
        F, G = _companion(grad)
        plants.append(LinearPlant(name, F, G, u0))
    if nu > 0.0 and abs(gamma * math.sin(z)) <= nu:
        def stuck_add(al, a, u):
            return stick_accel_and_force(al, a, u, zeta, rho, gamma, z)[0]

        def stuck_f(al, a, u):
            return stick_accel_and_force(al, a, u, zeta, rho, gamma, z)[1]
        _, grad = _derivatives(stuck_add, 0.0)
        f0, fgrad = _derivatives(stuck_f, 0.0)
        F, G = _companion(grad)
        plants.append(LinearPlant("stuck", F, G, 0.0, fgrad, f0))
    return tuple(plants)


def linear_plants(cfg: params.Config) -> tuple[LinearPlant, ...]:
    """Return the continuous linearisations of the model of cfg (cached per model parameters)."""
    cfg = params.config(cfg)
    return _linear_plants(*_model_key(cfg))


@lru_cache(maxsize=256)
def _discrete(F_bytes: bytes, G_bytes: bytes, dt: float) -> tuple[np.ndarray, np.ndarray]:
    F = np.frombuffer(F_bytes).reshape(2, 2)
    G = np.frombuffer(G_bytes)
    aug = np.zeros((3, 3))
    aug[:2, :2] = F
    aug[:2, 2] = G
    E = expm(aug * dt)
    return E[:2, :2], E[:2, 2]


def expm(a: np.ndarray) -> np.ndarray:
    """Return the matrix exponential of a small matrix: Taylor series, scaled and squared.

    Scaled to a norm below 1/2, 20 terms leave a remainder under 2^-20 / 20! (1e-25), far below
    rounding; squaring back keeps the relative error near machine precision. (scipy.linalg's
    expm gives the same to rounding, test_stability.py, but costs a third of a second to
    import, which every wip-simulate and bring-up would pay for a 3 x 3 matrix.)
    """
    norm = float(np.abs(a).sum(axis=0).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    x = a / 2.0 ** s
    term = np.eye(a.shape[0])
    e = term.copy()
    for k in range(1, 21):
        term = term @ x / k
        e = e + term
    for _ in range(s):
        e = e @ e
    return e


def discrete_plant(lp: LinearPlant, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd): the state at t_{i+1} from the state at t_i under the torque held over dt."""
    return _discrete(lp.F.tobytes(), lp.G.tobytes(), float(dt))


def pid_rows(k1: float, k2: float, k3: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A_i and u_i as rows over (alpha_i, alpha'_i, A_{i-1}, alpha_{i-1}) (DiscretePID.update)."""
    a_row = np.array([0.5 * dt, 0.0, 1.0, 0.5 * dt])
    u_row = np.array([k1, k2, 0.0, 0.0]) + k3 * a_row
    return a_row, u_row


def closed_loop_matrix(lp: LinearPlant, k1: float, k2: float, k3: float, dt: float
                       ) -> np.ndarray:
    """Return the period map of the deviations from the equilibrium.

    Over (alpha_i, alpha'_i, A_{i-1}, alpha_{i-1}); over (alpha_i, alpha'_i) when k3 = 0.
    """
    Ad, Bd = discrete_plant(lp, dt)
    if k3 == 0.0:
        return Ad + np.outer(Bd, [k1, k2])
    a_row, u_row = pid_rows(k1, k2, k3, dt)
    M = np.zeros((4, 4))
    M[:2, :2] = Ad
    M[:2] += np.outer(Bd, u_row)
    M[2] = a_row
    M[3, 0] = 1.0
    return M


def stick_layer(lp: LinearPlant, M: np.ndarray, nu: float, k1: float, k2: float, k3: float,
                dt: float) -> float:
    """Return |alpha| where the stuck loop's dominant motion needs more than nu from the contact.

    The wheel breaks away there; inf when that motion asks no force.
    """
    w, v = np.linalg.eig(M)
    vec = v[:, int(np.argmax(np.abs(w)))]
    u = vec[:2] @ [k1, k2] if M.shape[0] == 2 else pid_rows(k1, k2, k3, dt)[1] @ vec
    df = abs(lp.f_grad[0] * vec[0] + lp.f_grad[1] * vec[1] + lp.f_grad[2] * u)
    room = nu - abs(lp.f0)
    return math.inf if df == 0.0 else room * abs(vec[0]) / df


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def check_gains(cfg: params.Config, k1: float | None = None, k2: float | None = None,
                k3: float | None = None, dt: float | None = None) -> GainCheck:
    """Check the gains (default: those of cfg) against the model of cfg."""
    cfg = params.config(cfg)
    k1 = float(cfg.k1 if k1 is None else k1)
    k2 = float(cfg.k2 if k2 is None else k2)
    k3 = float(cfg.k3 if k3 is None else k3)
    dt = float(cfg.dt if dt is None else dt)
    radii, governing, notes = {}, [], []
    for lp in linear_plants(cfg):
        M = closed_loop_matrix(lp, k1, k2, k3, dt)
        r = spectral_radius(M)
        radii[lp.name] = r
        if lp.name != "stuck":
            governing.append(lp.name)
            continue
        if r < 1.0:
            governing.append(lp.name)
            continue
        layer = stick_layer(lp, M, cfg.nu, k1, k2, k3, dt)
        if layer > SMALL_ANGLE:
            governing.append(lp.name)
            notes.append(f"{LABELS[lp.name]} {r:.4f}: breaks away only at |alpha| ~ "
                         f"{layer:.3g} rad, beyond the small-angle range {SMALL_ANGLE:g} rad")
        else:
            notes.append(f"{LABELS[lp.name]} {r:.4f}: breaks away at |alpha| ~ {layer:.3g} rad "
                         "and rolls")
    worst = max(governing, key=lambda n: radii[n])
    radius = radii[worst]
    stable = bool(radius < 1.0)
    others = [f"{LABELS[n]} {radii[n]:.4f}" for n in governing if n != worst]
    tail = "; ".join(others + notes)
    tail = f" [{tail}]" if tail else ""
    if stable:
        reason = (f"closed loop stable at upright: spectral radius {radius:.4f} ({LABELS[worst]}) "
                  f"< 1, margin {1.0 - radius:.4f}{tail}")
    else:
        reason = (f"closed loop unstable at upright: spectral radius {radius:.4f} "
                  f"({LABELS[worst]}) >= 1{tail}")
    return GainCheck(radius, radii, tuple(governing), stable, 1.0 - radius, reason)
