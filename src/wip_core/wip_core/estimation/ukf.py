"""observer.method = 'ukf': the unscented (sigma-point) Kalman filter over the stick-slip model.

The forecast moves every sigma point through the compiled stick-slip kernel with located
stops and breakaways (KalmanObserver.propagate), so a sigma point that crosses beta' = 0
sticks or reverses as the plant would: nothing is linearized across the discontinuity, which
is where an extended Kalman filter fails (the paper's remark). The sigma points and their
weights are filterpy's (MerweScaledSigmaPoints), the transform filterpy's
unscented_transform; the rest is kalman.KalmanObserver's.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform

from .kalman import IA, IAD, IB, IBD, IU, VAR_FLOOR, KalmanObserver

N = 5                # state dimension
NSIG = 2 * N + 1     # sigma points


def _upper_cholesky(a):
    """U with U^T U = a, as filterpy's default scipy.linalg.cholesky, in half the time."""
    return np.linalg.cholesky(a).T


class _Points(MerweScaledSigmaPoints):
    """filterpy's Merwe points, the same formula without the per-dimension Python loop.

    A covariance that rounding left a hair short of positive definite (the commanded torque's
    variance is VAR_FLOOR; a period can hold many sequential corrections) is repaired by
    clipping its eigenvalues at VAR_FLOOR and counted: a restart would throw the state away.
    """

    repairs = 0

    def sigma_points(self, x, P):
        n = self.n
        lam = self.alpha ** 2 * (n + self.kappa) - n
        P = (lam + n) * np.atleast_2d(P)
        try:
            U = self.sqrt(P)                               # upper triangular: rows are offsets
        except np.linalg.LinAlgError:
            w, v = np.linalg.eigh(0.5 * (P + P.T))
            if not np.all(np.isfinite(w)):
                raise
            self.repairs += 1
            U = self.sqrt((v * np.maximum(w, VAR_FLOOR)) @ v.T)
        x = np.asarray(x, dtype=float)
        return np.vstack((x, x + U, x - U))


class UKFObserver(KalmanObserver):
    """observer.method = 'ukf'.

    Sigma points (Merwe, alpha = observer.ukf.merwe_alpha, beta = 2, kappa = 0, n = 5,
    lambda = alpha^2 (n + kappa) - n), U the upper Cholesky factor of (n + lambda) P:

        X = (x, x + U_1..n, x - U_1..n),   weights Wm, Wc

    Forecast over dt (f: the stick-slip kernel, the torque held):

        X_f = f(X),   x = sum Wm_i X_f,i,   P = sum Wc_i (X_f,i - x)(X_f,i - x)^T + Q
        X = the sigma points of the forecast (x, P)

    Correction with the channels kept (h: the sensor model, or the state's (alpha, alpha',
    beta, u) for the inversion's measurement):

        Z_i = h(X_i),   zp = sum Wm_i Z_i,   S = sum Wc_i (Z_i - zp)(Z_i - zp)^T + R
        P_xz = sum Wc_i (X_i - x)(Z_i - zp)^T,   K = P_xz S^-1
        x+ = x + K (z - zp),   P+ = P - K S K^T

    Corrections between two forecasts reuse the forecast's sigma points.
    """

    def __init__(self, p: dict):
        self.points = _Points(N, alpha=p["observer.ukf.merwe_alpha"], beta=2.0, kappa=0.0,
                              sqrt_method=_upper_cholesky)
        self.Wm, self.Wc = self.points.Wm, self.points.Wc
        super().__init__(p)

    def new_filter(self) -> None:
        self.Q = np.eye(N)
        self.sigmas = np.zeros((NSIG, N))    # the prior's sigma points (none forecast yet)
        self.sigmas_prev = None              # the sigma points the last forecast started from

    def covariance_repairs(self) -> int:
        return self.points.repairs

    def forecast(self, dt: float) -> None:
        sigmas = self.points.sigma_points(self.x, self.P)
        self.sigmas_prev = sigmas            # the slip test's wheel increment needs them
        self.sigmas = self.propagate(sigmas, dt)
        self.x, self.P = unscented_transform(self.sigmas, self.Wm, self.Wc, self.Q)
        self.sigmas = self.points.sigma_points(self.x, self.P)

    def predicted_measurement(self, z, R):
        """aux: the measurement sigma points."""
        if self.measure == "raw":
            H = np.empty((self.sigmas.shape[0], self.nz))
            self.measure_raw(self.sigmas, H)
        else:
            H = self.sigmas[:, [IA, IAD, IB, IU]]
        zp = self.Wm @ H
        dz = H - zp
        S = (dz * self.Wc[:, None]).T @ dz + R
        return zp, S, H

    def increment_prediction(self, R):
        prev = self.sigmas_prev
        if prev is None:
            return None
        d = self.sigmas[:, IB] - prev[:, IB]
        cols = [d] if len(self.enc_idx) == 1 else [d, self.sigmas[:, IBD]]
        Hd = np.column_stack(cols)
        mean = self.Wm @ Hd
        dd = Hd - mean
        cov = (dd * self.Wc[:, None]).T @ dd
        return mean[0], self.increment_covariance(cov, R)

    def correct(self, z, R, keep, aux) -> None:
        Z = np.ascontiguousarray(aux[:, keep])
        zp, S = unscented_transform(Z, self.Wm, self.Wc, R[np.ix_(keep, keep)])
        SI = np.linalg.inv(S)
        Pxz = ((self.sigmas - self.x) * self.Wc[:, None]).T @ (Z - zp)
        K = np.dot(Pxz, SI)
        self.x = np.add(self.x, np.dot(K, np.subtract(z[keep], zp)))
        self.P = self.P - np.dot(K, np.dot(S, K.T))
