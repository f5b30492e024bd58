"""observer.method = 'ekf': the extended Kalman filter (the baseline).

It runs over the same state and measurement model as the UKF, with the same process noise,
corrections (observer.ukf.measure), command handling and slip test (kalman.KalmanObserver);
only the way the uncertainty is carried differs. The mean goes through the compiled stick-slip
forecast (kernel.advance, located stops and breakaways) and the covariance through its
Jacobian F, taken by central differences at the mean with steps observer.ekf.fd_step
(1 + |x_i|), all 2n + 1 points in one compiled call; the measurement Jacobian likewise (the
forecast, the measurement and the correction are one compiled call each). This
is the classical EKF: on hard ground (smooth dynamics) it is as good as the UKF; on soft
ground the friction term -nu sgn(beta') and the stuck mode make the model non-differentiable
at beta' = 0, where a linearization at the mean is blind to the other side (a stuck mean has
dbeta'/dbeta' = 0; a mean within a step of beta' = 0 differences across the friction jump).
The paper's remark; benchmarks/compare_filters.py measures it.
"""
from __future__ import annotations

import numpy as np

from wip_core import params
from wip_core.compiled.jit import njit
from .kalman import IB, IBD, KalmanObserver, forecast_points, inversion_points, measure_points

N = 5


@njit(cache=True)
def stencil(x, fd, pts, h):
    """x, then x + h_i e_i, then x - h_i e_i into the rows of pts; the steps into h."""
    n = x.shape[0]
    for i in range(n):
        h[i] = fd * (1.0 + abs(x[i]))
    for r in range(2 * n + 1):
        for j in range(n):
            pts[r, j] = x[j]
    for i in range(n):
        pts[1 + i, i] += h[i]
        pts[1 + n + i, i] -= h[i]


@njit(cache=True)
def central_jacobian(out, h, J):
    """J[:, i] = (out[1 + i] - out[1 + n + i]) / (2 h_i), out the stencil's images."""
    n = h.shape[0]
    for i in range(n):
        for a in range(out.shape[1]):
            J[a, i] = (out[1 + i, a] - out[1 + n + i, a]) / (2.0 * h[i])


@njit(cache=True)
def ekf_forecast(x, P, Q, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, fd, F, P0):
    """Forecast (x, P) in place; return the wheel increment beta(f(x)) - beta(x).

    x = f(x), P = F P F^T + Q (symmetrized); F and the prior P (P0) are kept for the slip
    test's increment.
    """
    n = x.shape[0]
    pts = np.empty((2 * n + 1, n))
    out = np.empty((2 * n + 1, n))
    h = np.empty(n)
    stencil(x, fd, pts, h)
    forecast_points(pts, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, out)
    central_jacobian(out, h, F)
    P0[:, :] = P
    Pn = F @ P @ F.T + Q
    inc = out[0, IB] - x[IB]
    for j in range(n):
        x[j] = out[0, j]
        for k in range(n):
            P[j, k] = 0.5 * (Pn[j, k] + Pn[k, j])
    return inc


@njit(cache=True)
def ekf_measure(x, P, R, fd, raw, rate, defn, d, model, zeta, rho, nu, gamma, zkind, zpar,
                zp, J, S):
    """Write the measurement at the mean (zp), its Jacobian J and S = J P J^T + R."""
    n = x.shape[0]
    nz = zp.shape[0]
    pts = np.empty((2 * n + 1, n))
    Hp = np.empty((2 * n + 1, nz))
    h = np.empty(n)
    stencil(x, fd, pts, h)
    if raw:
        measure_points(pts, rate, defn, d, model, zeta, rho, nu, gamma, zkind, zpar, Hp)
    else:
        inversion_points(pts, Hp)
    for a in range(nz):
        zp[a] = Hp[0, a]
    central_jacobian(Hp, h, J)
    S[:, :] = J @ P @ J.T + R


@njit(cache=True)
def ekf_correct(x, P, zp, J, z, R, keep):
    """Correct (x, P) in place, Joseph form, with the channels keep."""
    n = x.shape[0]
    k = keep.shape[0]
    Jk = np.empty((k, n))
    Rk = np.empty((k, k))
    y = np.empty(k)
    for a in range(k):
        y[a] = z[keep[a]] - zp[keep[a]]
        for j in range(n):
            Jk[a, j] = J[keep[a], j]
        for b in range(k):
            Rk[a, b] = R[keep[a], keep[b]]
    S = Jk @ P @ Jk.T + Rk
    K = np.linalg.solve(S, Jk @ P).T                   # P J^T S^-1 (S symmetric)
    x += K @ y
    IKH = np.eye(n) - K @ Jk
    Pn = IKH @ P @ IKH.T + K @ Rk @ K.T
    for j in range(n):
        for m in range(n):
            P[j, m] = 0.5 * (Pn[j, m] + Pn[m, j])


class EKFObserver(KalmanObserver):
    """observer.method = 'ekf'.

    Central differences at the mean x with steps h_i = fd_step (1 + |x_i|), e_i the unit
    vectors (f: the stick-slip kernel over dt, h: the measurement model):

        F[:, i] = (f(x + h_i e_i) - f(x - h_i e_i)) / (2 h_i)
        J[:, i] = (h(x + h_i e_i) - h(x - h_i e_i)) / (2 h_i)

    Forecast:    x = f(x),   P = F P F^T + Q   (symmetrized)
    Correction with the channels kept (J_k, R_k their rows):

        S = J_k P J_k^T + R_k,   K = P J_k^T S^-1,   x+ = x + K (z - h(x))
        P+ = (I - K J_k) P (I - K J_k)^T + K R_k K^T   (Joseph form, symmetrized)

    The slip test's wheel increment beta(x_f) - beta(x) has the gradient F[beta] - e_beta.
    """

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.fd = cfg.observer.ekf.fd_step
        self._inc = None    # (increment, its gradient, the rate's, P) of the last forecast
        super().__init__(cfg)

    def new_filter(self) -> None:
        self.Q = np.zeros((N, N))

    def forecast(self, dt: float) -> None:
        F, P0 = np.empty((N, N)), np.empty((N, N))
        inc = ekf_forecast(self.x, self.P, self.Q, dt, self.nsub(dt), self.model, self.zeta,
                           self.rho, self.nu, self.gamma, self.zkind, self.zpar, self.fd, F, P0)
        g = F[IB].copy()
        g[IB] -= 1.0
        self._inc = (inc, g, F[IBD].copy(), P0)

    def increment_prediction(self, R):
        if self._inc is None:
            return None
        mean, g, grate, P0 = self._inc
        G = np.vstack([g] if len(self.enc_idx) == 1 else [g, grate])
        return mean, self.increment_covariance(G @ P0 @ G.T, R)

    def predicted_measurement(self, z, R):
        """aux: (zp, J)."""
        nz = len(z)
        zp, J, S = np.empty(nz), np.empty((nz, N)), np.empty((nz, nz))
        ekf_measure(self.x, self.P, R, self.fd, self.measure == "raw", self.rate_channel,
                    self.defn, self.d, self.model, self.zeta, self.rho, self.nu, self.gamma,
                    self.zkind, self.zpar, zp, J, S)
        return zp, S, (zp, J)

    def correct(self, z, R, keep, aux) -> None:
        zp, J = aux
        ekf_correct(self.x, self.P, zp, J, z, R, np.asarray(keep, dtype=np.int64))
