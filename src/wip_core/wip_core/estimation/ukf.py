"""observer.method = 'ukf': the unscented (sigma-point) Kalman filter over the stick-slip model.

The forecast moves every sigma point through the compiled stick-slip kernel with located
stops and breakaways (KalmanObserver.propagate), so a sigma point that crosses beta' = 0
sticks or reverses as the plant would: nothing is linearized across the discontinuity, which
is where an extended Kalman filter fails (the paper's remark). The weights are filterpy's
(MerweScaledSigmaPoints); its sigma points and unscented transform are compiled here with the
forecast and the correction, one call each per fused measurement (test_ukf checks them
against filterpy's to rounding); the rest is kalman.KalmanObserver's.
"""
from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints

from wip_core import params
from wip_core.compiled.jit import njit
from .kalman import (IB, IBD, VAR_FLOOR, KalmanObserver, forecast_points, inversion_points,
                     measure_points)

N = 5                # state dimension
NSIG = 2 * N + 1     # sigma points
REPAIRED, BEYOND_REPAIR = 1, -1


@njit(cache=True)
def _cholesky(a, out):
    """Lower L with L L^T = a into out; False if a is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        d = a[j, j]
        for k in range(j):
            d -= out[j, k] * out[j, k]
        if not d > 0.0:
            return False
        out[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = a[i, j]
            for k in range(j):
                v -= out[i, k] * out[j, k]
            out[i, j] = v / out[j, j]
        for i in range(j):
            out[i, j] = 0.0
    return True


@njit(cache=True)
def merwe_points(x, P, scale, out):
    """Write Merwe's sigma points of (x, P) into out; return 0, REPAIRED or BEYOND_REPAIR.

    x, then x + L[:, i], then x - L[:, i], where L L^T = scale P (scale = n + lambda):
    filterpy's sigma_points with its upper Cholesky factor U = L^T. REPAIRED: the eigenvalues
    of scale P were clipped at VAR_FLOOR (rounding left it a hair short of positive definite).
    """
    n = x.shape[0]
    A = scale * P
    L = np.empty((n, n))
    status = 0
    if not _cholesky(A, L):
        w, v = np.linalg.eigh(0.5 * (A + A.T))
        if not np.all(np.isfinite(w)):
            return BEYOND_REPAIR
        A = (v * np.maximum(w, VAR_FLOOR)) @ v.T
        if not _cholesky(A, L):
            return BEYOND_REPAIR
        status = REPAIRED
    for j in range(n):
        out[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            out[1 + i, j] = x[j] + L[j, i]
            out[1 + n + i, j] = x[j] - L[j, i]
    return status


@njit(cache=True)
def unscented_mean_cov(sig, Wm, Wc, noise, x, P):
    """Write filterpy's unscented_transform of the points sig into (x, P).

    x = sum Wm_i X_i, P = sum Wc_i dX_i dX_i^T + noise.
    """
    m, n = sig.shape
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += Wm[i] * sig[i, j]
        x[j] = acc
    for a in range(n):
        for b in range(a, n):
            acc = 0.0
            for i in range(m):
                acc += Wc[i] * (sig[i, a] - x[a]) * (sig[i, b] - x[b])
            P[a, b] = acc + noise[a, b]
            P[b, a] = acc + noise[b, a]


@njit(cache=True)
def ukf_forecast(x, P, Q, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, Wm, Wc, scale,
                 sig_prev, sig_f, sigmas):
    """Forecast (x, P) in place; return the repairs made (0..2) or BEYOND_REPAIR.

    sig_prev = points(x, P), sig_f = f(sig_prev), (x, P) = UT(sig_f) + Q,
    sigmas = points(x, P).
    """
    s1 = merwe_points(x, P, scale, sig_prev)
    if s1 == BEYOND_REPAIR:
        return BEYOND_REPAIR
    forecast_points(sig_prev, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, sig_f)
    unscented_mean_cov(sig_f, Wm, Wc, Q, x, P)
    s2 = merwe_points(x, P, scale, sigmas)
    if s2 == BEYOND_REPAIR:
        return BEYOND_REPAIR
    return s1 + s2


@njit(cache=True)
def ukf_measure(sigmas, Wm, Wc, R, raw, rate, defn, d, model, zeta, rho, nu, gamma, zkind,
                zpar, H, zp, S):
    """Write the measurement points H = h(sigmas), their mean zp and covariance S (with R)."""
    if raw:
        measure_points(sigmas, rate, defn, d, model, zeta, rho, nu, gamma, zkind, zpar, H)
    else:
        inversion_points(sigmas, H)
    unscented_mean_cov(H, Wm, Wc, R, zp, S)


@njit(cache=True)
def ukf_increment(prev, sigmas, Wm, Wc, with_rate, mean, cov):
    """Write the mean and covariance of the wheel increment beta(f(X)) - beta(X) (and rate)."""
    m = sigmas.shape[0]
    k = 2 if with_rate else 1
    pts = np.empty((m, k))
    for i in range(m):
        pts[i, 0] = sigmas[i, IB] - prev[i, IB]
        if with_rate:
            pts[i, 1] = sigmas[i, IBD]
    unscented_mean_cov(pts, Wm, Wc, np.zeros((k, k)), mean, cov)


@njit(cache=True)
def ukf_correct(x, P, sigmas, Wm, Wc, H, z, R, keep):
    """Correct (x, P) in place with the measurement channels keep (the class's equations)."""
    m, n = sigmas.shape
    k = keep.shape[0]
    Z = np.empty((m, k))
    for i in range(m):
        for c in range(k):
            Z[i, c] = H[i, keep[c]]
    Rk = np.empty((k, k))
    for a in range(k):
        for b in range(k):
            Rk[a, b] = R[keep[a], keep[b]]
    zp = np.empty(k)
    S = np.empty((k, k))
    unscented_mean_cov(Z, Wm, Wc, Rk, zp, S)
    Pxz = np.zeros((n, k))
    for i in range(m):
        for a in range(n):
            da = Wc[i] * (sigmas[i, a] - x[a])
            for c in range(k):
                Pxz[a, c] += da * (Z[i, c] - zp[c])
    K = Pxz @ np.linalg.inv(S)
    for a in range(n):
        acc = 0.0
        for c in range(k):
            acc += K[a, c] * (z[keep[c]] - zp[c])
        x[a] += acc
    P -= K @ (S @ K.T)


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

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        points = MerweScaledSigmaPoints(N, alpha=cfg.observer.ukf.merwe_alpha, beta=2.0,
                                        kappa=0.0)
        self.Wm, self.Wc = points.Wm, points.Wc
        self.scale = points.alpha ** 2 * (N + points.kappa)       # n + lambda
        self.repairs = 0
        super().__init__(cfg)

    def new_filter(self) -> None:
        self.Q = np.eye(N)
        self.sigmas = np.zeros((NSIG, N))    # the prior's sigma points (none forecast yet)
        self.sigmas_prev = None              # the sigma points the last forecast started from

    def covariance_repairs(self) -> int:
        return self.repairs

    def forecast(self, dt: float) -> None:
        prev, out = np.empty((NSIG, N)), np.empty((NSIG, N))
        st = ukf_forecast(self.x, self.P, self.Q, dt, self.nsub(dt), self.model, self.zeta,
                          self.rho, self.nu, self.gamma, self.zkind, self.zpar, self.Wm,
                          self.Wc, self.scale, prev, out, self.sigmas)
        if st == BEYOND_REPAIR:
            raise np.linalg.LinAlgError("covariance beyond repair")
        self.repairs += st
        self.sigmas_prev = prev      # the slip test's wheel increment needs them

    def predicted_measurement(self, z, R):
        """aux: the measurement sigma points."""
        nz = len(z)
        H, zp, S = np.empty((NSIG, nz)), np.empty(nz), np.empty((nz, nz))
        ukf_measure(self.sigmas, self.Wm, self.Wc, R, self.measure == "raw", self.rate_channel,
                    self.defn, self.d, self.model, self.zeta, self.rho, self.nu, self.gamma,
                    self.zkind, self.zpar, H, zp, S)
        return zp, S, H

    def increment_prediction(self, R):
        if self.sigmas_prev is None:
            return None
        k = len(self.enc_idx)
        mean, cov = np.empty(k), np.empty((k, k))
        ukf_increment(self.sigmas_prev, self.sigmas, self.Wm, self.Wc, k == 2, mean, cov)
        return mean[0], self.increment_covariance(cov, R)

    def correct(self, z, R, keep, aux) -> None:
        ukf_correct(self.x, self.P, self.sigmas, self.Wm, self.Wc, aux, z, R,
                    np.asarray(keep, dtype=np.int64))
