"""Extended Kalman filter over the same state and measurement model as the UKF (the baseline).

State x = (alpha, alpha', u, beta, beta') = simulate.COVARIANCE_ORDER, the same process noise,
the same corrections (observer.ukf.measure: 'raw' readings through the sensor model, or the
inversion's output), the same command handling and the same slip test (wip_core.slip) as
ukf.UKFObserver; only the way the uncertainty is carried differs. The mean goes through the
compiled stick-slip forecast (kernel.advance, located stops and breakaways) and the
covariance through its Jacobian F, taken by central differences at the mean with steps
observer.ekf.fd_step (1 + |x_i|), all 2n + 1 points in one compiled call; the measurement
Jacobian likewise. This is the classical EKF: on hard ground (smooth dynamics) it is as good
as the UKF; on soft ground the friction term -nu sgn(beta') and the stuck mode make the model
non-differentiable at beta' = 0, where a linearization at the mean is blind to the other
side (a stuck mean has dbeta'/dbeta' = 0; a mean within a step of beta' = 0 differences
across the friction jump). The paper's remark; benchmarks/compare_filters.py measures it.
"""
from __future__ import annotations

import numpy as np

from .ukf import IA, IAD, IB, IBD, IU, UKFObserver, measure_points


class _State:
    """x, P and Q of the EKF (the attributes UKFObserver's shared code reads and writes)."""

    def __init__(self):
        self.x = np.zeros(5)
        self.P = np.eye(5)
        self.Q = np.zeros((5, 5))


class EKFObserver(UKFObserver):
    """observer.method = 'ekf'."""

    def __init__(self, p: dict):
        self.fd = p["observer.ekf.fd_step"]
        super().__init__(p)

    def make_filter(self):
        return _State()

    def _stencil(self, x):
        """x, then x + h_i e_i, then x - h_i e_i (rows) and the steps h."""
        h = self.fd * (1.0 + np.abs(x))
        pts = np.tile(x, (11, 1))
        idx = np.arange(5)
        pts[1 + idx, idx] += h
        pts[6 + idx, idx] -= h
        return pts, h

    def predict(self, dt: float) -> None:
        f = self.f
        f.Q = self.process_noise(dt)
        pts, h = self._stencil(f.x)
        out = self.fx_batch(pts, dt)
        F = ((out[1:6] - out[6:11]) / (2.0 * h)[:, None]).T      # F[:, i] = d f / d x_i
        P = F @ f.P @ F.T + f.Q
        # the wheel increment over the period and its Jacobian (the slip test)
        self._inc = (out[0, IB] - f.x[IB], F[IB] - np.eye(5)[IB], F[IBD], f.P.copy())
        f.x = out[0].copy()
        f.P = 0.5 * (P + P.T)

    def increment_prediction(self, R):
        inc = getattr(self, "_inc", None)
        if inc is None:
            return None
        mean, g, grate, P0 = inc
        f = self.f
        G = np.vstack([g] if len(self.enc_idx) == 1 else [g, grate])
        cov = G @ P0 @ G.T
        cov[0, 0] += f.Q[IB, IB] + 2.0 * R[self.angle_idx, self.angle_idx]
        if len(self.enc_idx) == 2:
            cov[1, 1] += f.Q[IBD, IBD] + R[self.enc_idx[1], self.enc_idx[1]]
            cov[0, 1] += f.Q[IB, IBD]
            cov[1, 0] += f.Q[IB, IBD]
        return mean, cov

    def predicted_measurement(self, z, R):
        f = self.f
        pts, h = self._stencil(f.x)
        if self.measure == "raw":
            Hp = np.empty((11, self.nz))
            measure_points(pts, self.rate_channel, self.defn, self.d, self.model, self.zeta,
                           self.rho, self.nu, self.gamma, self.zkind, self.zpar, Hp)
        else:
            Hp = pts[:, [IA, IAD, IB, IU]]
        zp = Hp[0].copy()
        J = ((Hp[1:6] - Hp[6:11]) / (2.0 * h)[:, None]).T        # (nz, 5)
        S = J @ f.P @ J.T + R
        return zp, S, (zp, J)

    def correct(self, z, R, keep, aux) -> None:
        f = self.f
        zp, J = aux
        Jk = J[keep]
        Rk = R[np.ix_(keep, keep)]
        S = Jk @ f.P @ Jk.T + Rk
        K = np.linalg.solve(S, Jk @ f.P).T                        # P J^T S^-1 (S symmetric)
        f.x = f.x + K @ (z[keep] - zp[keep])
        IKH = np.eye(5) - K @ Jk
        P = IKH @ f.P @ IKH.T + K @ Rk @ K.T                     # Joseph form
        f.P = 0.5 * (P + P.T)


__all__ = ["EKFObserver"]
