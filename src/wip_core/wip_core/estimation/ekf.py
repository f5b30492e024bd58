"""observer.method = 'ekf': the extended Kalman filter (the baseline).

It runs over the same state and measurement model as the UKF, with the same process noise,
corrections (observer.ukf.measure), command handling and slip test (kalman.KalmanObserver);
only the way the uncertainty is carried differs. The mean goes through the compiled stick-slip
forecast (kernel.advance, located stops and breakaways) and the covariance through its
Jacobian F, taken by central differences at the mean with steps observer.ekf.fd_step
(1 + |x_i|), all 2n + 1 points in one compiled call; the measurement Jacobian likewise. This
is the classical EKF: on hard ground (smooth dynamics) it is as good as the UKF; on soft
ground the friction term -nu sgn(beta') and the stuck mode make the model non-differentiable
at beta' = 0, where a linearization at the mean is blind to the other side (a stuck mean has
dbeta'/dbeta' = 0; a mean within a step of beta' = 0 differences across the friction jump).
The paper's remark; benchmarks/compare_filters.py measures it.
"""
from __future__ import annotations

import numpy as np

from .kalman import IA, IAD, IB, IBD, IU, KalmanObserver

N = 5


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

    def __init__(self, p: dict):
        self.fd = p["observer.ekf.fd_step"]
        self._inc = None    # (increment, its gradient, the rate's, P) of the last forecast
        super().__init__(p)

    def new_filter(self) -> None:
        self.Q = np.zeros((N, N))

    def _stencil(self, x):
        """x, then x + h_i e_i, then x - h_i e_i (rows) and the steps h."""
        h = self.fd * (1.0 + np.abs(x))
        pts = np.tile(x, (2 * N + 1, 1))
        idx = np.arange(N)
        pts[1 + idx, idx] += h
        pts[1 + N + idx, idx] -= h
        return pts, h

    def forecast(self, dt: float) -> None:
        pts, h = self._stencil(self.x)
        out = self.propagate(pts, dt)
        F = ((out[1:6] - out[6:11]) / (2.0 * h)[:, None]).T      # F[:, i] = d f / d x_i
        P = F @ self.P @ F.T + self.Q
        self._inc = (out[0, IB] - self.x[IB], F[IB] - np.eye(N)[IB], F[IBD], self.P.copy())
        self.x = out[0].copy()
        self.P = 0.5 * (P + P.T)

    def increment_prediction(self, R):
        if self._inc is None:
            return None
        mean, g, grate, P0 = self._inc
        G = np.vstack([g] if len(self.enc_idx) == 1 else [g, grate])
        return mean, self.increment_covariance(G @ P0 @ G.T, R)

    def predicted_measurement(self, z, R):
        """aux: (zp, J)."""
        pts, h = self._stencil(self.x)
        if self.measure == "raw":
            Hp = np.empty((2 * N + 1, self.nz))
            self.measure_raw(pts, Hp)
        else:
            Hp = pts[:, [IA, IAD, IB, IU]]
        zp = Hp[0].copy()
        J = ((Hp[1:6] - Hp[6:11]) / (2.0 * h)[:, None]).T        # (nz, 5)
        S = J @ self.P @ J.T + R
        return zp, S, (zp, J)

    def correct(self, z, R, keep, aux) -> None:
        zp, J = aux
        Jk = J[keep]
        Rk = R[np.ix_(keep, keep)]
        S = Jk @ self.P @ Jk.T + Rk
        K = np.linalg.solve(S, Jk @ self.P).T                     # P J^T S^-1 (S symmetric)
        self.x = self.x + K @ (z[keep] - zp[keep])
        IKH = np.eye(N) - K @ Jk
        P = IKH @ self.P @ IKH.T + K @ Rk @ K.T                   # Joseph form
        self.P = 0.5 * (P + P.T)
