"""Unscented (sigma-point) Kalman filter over the stick-slip model (filterpy).

State x = (alpha, alpha', u, beta, beta') = simulate.COVARIANCE_ORDER; u is the torque held
since the previous sample. The forecast moves every sigma point through the compiled
stick-slip kernel with located stops and breakaways (kernel.advance), so a sigma point that
crosses beta' = 0 sticks or reverses as the plant would: nothing is linearized across the
discontinuity, which is where an extended Kalman filter fails (the paper's remark).

Corrections (observer.ukf.measure):
* 'raw': the readings themselves through the sensor model (sensors.accel_reading), with the
  per-channel variances the sensor model declares. The differenced encoder rate of the
  datasheet model averages over the last period and is not a function of the state: only
  the counted angle is used then.
* 'inversion': (alpha, alpha', beta, u) from the inversion observer, with a covariance
  propagated from the reading variances by finite differences of the inversion.

When the loop says which torque it commands (``command(u)``, done by simulate.closed_loop)
the forecast holds that torque; otherwise u is a random walk with std
observer.ukf.torque_noise per control period.

Encoder slip (slip.*, wip_core.slip): before each correction the encoder part of the
innovation is tested (normalized innovation squared, chi-square); while slip is flagged the
encoder channels are left out of the correction and the angle innovation is absorbed into
an encoder offset (Estimate.slip, reason 'encoder slip: ...', counters in self.slip).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from . import kernel
from .model import MODEL_CODES
from .observer import A1, ACC0, ACC1, B1, InversionObserver, _Base, nearest_root, torque_of
from .sensors import Reading, SensorSuite, accel_reading, surface_dz
from .slip import SlipDetector

try:
    from numba import njit
except ImportError:  # pragma: no cover
    njit = kernel.njit

IA, IAD, IU, IB, IBD = range(5)
VAR_FLOOR = 1e-14   # keeps R positive definite for exact ('ideal') channels


@njit(cache=True)
def forecast_points(sig, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """Each sigma point through one interval of the stick-slip kernel, torque held."""
    work = np.empty((2, 5))
    counts = np.zeros(4, dtype=np.int64)
    elog = np.zeros((64, 2))
    y = np.empty(5)
    for i in range(sig.shape[0]):
        y[0], y[1], y[2], y[3], y[4] = 0.0, sig[i, IA], sig[i, IAD], sig[i, IB], sig[i, IBD]
        u = sig[i, IU]
        mode = kernel.initial_mode(y, u, zeta, rho, nu, gamma, zkind, zpar)
        kernel.advance(y, mode, 0.0, u, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar,
                       work, counts, elog)
        out[i, IA], out[i, IAD], out[i, IU], out[i, IB], out[i, IBD] = y[1], y[2], u, y[3], y[4]


@njit(cache=True)
def state_accel(x, model, zeta, rho, nu, gamma, zkind, zpar):
    """(alpha'', beta'', z) of state x under its own contact mode."""
    y = np.empty(5)
    y[0], y[1], y[2], y[3], y[4] = 0.0, x[IA], x[IAD], x[IB], x[IBD]
    mode = kernel.initial_mode(y, x[IU], zeta, rho, nu, gamma, zkind, zpar)
    z = kernel.surface_z(x[IB], zkind, zpar)
    if mode == 0 and nu > 0.0:
        add, _f = kernel.stick_accel_and_force(x[IA], x[IAD], x[IU], zeta, rho, gamma, z)
        return add, 0.0, z
    add, bdd = kernel.slip_accel(model, x[IA], x[IAD], x[IBD], x[IU], float(mode), zeta, rho,
                                 nu, gamma, z)
    return add, bdd, z


@njit(cache=True)
def measure_points(sig, rate, defn, d, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """The raw readings each sigma point implies: gyro, accelerometer, angle (, rate)."""
    for i in range(sig.shape[0]):
        x = sig[i]
        add, bdd, z = state_accel(x, model, zeta, rho, nu, gamma, zkind, zpar)
        zb = surface_dz(x[IB], zkind, zpar)
        a0, a1 = accel_reading(defn, x[IA], x[IAD], x[IBD], add, bdd, z, zb, rho, gamma, d)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = x[IAD], a0, a1, x[IB]
        if rate:
            out[i, 4] = x[IBD]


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


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the sigma points forecast in one compiled call (numerics unchanged)."""

    batch_fx = None

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_prev = sigmas          # the slip test's wheel increment needs them
        self.sigmas_f = self.batch_fx(sigmas, dt)

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        return ((sigmas_f - x) * self.Wc[:, None]).T @ (sigmas_h - z)


class UKFObserver(_Base):
    """observer.method = 'ukf'."""

    def __init__(self, p: dict):
        self.model = MODEL_CODES[p["model"]]
        self.measure = p["observer.ukf.measure"]
        self.use_command = p["observer.ukf.use_command"]
        self.q_acc = p["observer.ukf.accel_noise"]
        self.q_u = p["observer.ukf.torque_noise"]
        self.s0 = p["observer.ukf.initial_std"]
        self.h = p["h"]
        self.dt_ctrl = p["dt"]
        self.sensors = SensorSuite(p)          # its variances, never its readings
        self.defn = self.sensors.defn
        self.d = p["sensors.mount_distance"]
        self.rate_channel = p["sensors.model"] != "datasheet"
        self.inv = InversionObserver(p) if self.measure == "inversion" else None
        self.points = _Points(5, alpha=p["observer.ukf.merwe_alpha"], beta=2.0, kappa=0.0,
                              sqrt_method=_upper_cholesky)
        self.work = np.empty((2, 5))
        self.y = np.empty(5)
        self.counts = np.zeros(4, dtype=np.int64)
        self.elog = np.zeros((64, 2))
        self.failures = 0
        if self.measure == "raw":
            self.angle_idx = 3
            self.enc_idx = [3, 4] if self.rate_channel else [3]
        else:
            self.angle_idx = 2
            self.enc_idx = [2]
        self.slip = SlipDetector(p, len(self.enc_idx))
        super().__init__(p)

    # -- filter set-up --------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        p = self.p
        self.nz = 5 if self.measure == "raw" and self.rate_channel else 4
        self._h_rows = None
        f = self.make_filter()
        f.x = np.array([p["initial.alpha"], p["initial.alpha_dot"], 0.0, p["initial.beta"],
                        p["initial.beta_dot"]])
        f.P = np.diag([self.s0 ** 2, self.s0 ** 2, self.q_u ** 2, self.s0 ** 2, self.s0 ** 2])
        self.f = f
        self.u_cmd = None            # torque commanded at the last sample, if told
        self.t_filter = None         # the time the filter state is at
        self.failed = ""             # a restart since the last fuse / estimate: its reason
        self.enc_offset = 0.0        # counted angle minus wheel angle, absorbed while slipping
        self.resync_pending = False
        self.rebase_pending = False  # rebase_encoder(): the next count re-bases the wheel
        self.counted = None          # the counted angle of this and of the last tested sample
        self.prev_counted = None
        self.slip.reset()
        if self.inv is not None:
            self.inv.reset()

    def make_filter(self):
        f = _BatchUKF(dim_x=5, dim_z=self.nz, dt=self.dt_ctrl, hx=self.hx, fx=self.fx,
                      points=self.points)
        f.batch_fx = self.fx_batch
        return f

    def health(self) -> dict:
        """Counters for diagnostics: filter restarts and repaired covariances."""
        return {"filter_restarts": self.failures, "covariance_repairs": self.points.repairs}

    def rebase_encoder(self) -> None:
        """The encoder was silent: take its next count as it is (an offset, as after a slip)
        and reopen the wheel rate's variance, rather than read the gap's drift as motion."""
        self.rebase_pending = True
        self.prev_counted = None

    def command(self, u: float) -> None:
        """The torque held from the last reading on (called by the loop after each update)."""
        if self.use_command and math.isfinite(u):
            self.u_cmd = float(u)

    # -- the model ------------------------------------------------------------------------------
    def mode_of(self, y, u) -> int:
        return int(kernel.initial_mode(y, u, self.zeta, self.rho, self.nu, self.gamma,
                                       self.zkind, self.zpar))

    def fx_batch(self, sig, dt):
        out = np.empty_like(sig)
        nsub = max(1, math.ceil(dt / self.h - 1e-9))
        forecast_points(sig, dt, nsub, self.model, self.zeta, self.rho, self.nu, self.gamma,
                        self.zkind, self.zpar, out)
        return out

    def fx(self, x, dt):
        y = self.y
        y[0], y[1], y[2], y[3], y[4] = 0.0, x[IA], x[IAD], x[IB], x[IBD]
        u = x[IU]
        nsub = max(1, math.ceil(dt / self.h - 1e-9))
        mode = self.mode_of(y, u)
        kernel.advance(y, mode, 0.0, u, dt, nsub, self.model, self.zeta, self.rho, self.nu,
                       self.gamma, self.zkind, self.zpar, self.work, self.counts, self.elog)
        return np.array([y[1], y[2], u, y[3], y[4]])

    def state_accelerations(self, x):
        return state_accel(np.asarray(x, dtype=float), self.model, self.zeta, self.rho, self.nu,
                           self.gamma, self.zkind, self.zpar)

    def hx(self, x):
        if self._h_rows is not None:
            # filterpy passes its sigma points in order: the batch computed them.
            return next(self._h_rows)
        if self.measure == "inversion":
            return np.array([x[IA], x[IAD], x[IB], x[IU]])
        add, bdd, z = self.state_accelerations(x)
        zb = surface_dz(x[IB], self.zkind, self.zpar)
        a0, a1 = accel_reading(self.defn, x[IA], x[IAD], x[IBD], add, bdd, z, zb, self.rho,
                               self.gamma, self.d)
        if self.rate_channel:
            return np.array([x[IAD], a0, a1, x[IB], x[IBD]])
        return np.array([x[IAD], a0, a1, x[IB]])

    # -- measurements ---------------------------------------------------------------------------
    def raw_measurement(self, r: Reading):
        v = self.sensors.variances(r, dt=self.dt_ctrl)
        z = [r.gyro, r.accel[0], r.accel[1], r.encoder_angle - self.enc_offset]
        var = [v["gyro"], v["accel_0"], v["accel_1"], v["encoder_angle"]]
        if self.rate_channel:
            z.append(r.encoder_velocity)
            var.append(v["encoder_velocity"])
        return np.array(z), np.diag(np.maximum(var, VAR_FLOOR))

    def inversion_measurement(self, r: Reading):
        """(alpha, alpha', beta, u) and their covariance from the reading variances."""
        inv = self.inv
        out = inv.solve(r)
        if isinstance(out, str):
            return None
        alpha, u = out[0], out[1]
        v = self.sensors.variances(r, dt=self.dt_ctrl)
        z = np.array([alpha, r.gyro, r.encoder_angle - self.enc_offset, u])
        # d(alpha, u)/d(channel) by central differences of the same inversion.
        J = np.zeros((4, 5))
        J[1, 0] = 1.0
        J[2, 3] = 1.0
        base = inv.par.copy()
        for k, (idx, var) in enumerate(((A1, v["gyro"]), (ACC0, v["accel_0"]), (ACC1, v["accel_1"]),
                                        (None, v["encoder_angle"]), (B1, v["encoder_velocity"]))):
            if idx is None or var <= 0.0:
                continue
            h = max(1e-7, 1e-3 * math.sqrt(var))
            res = []
            for sgn in (1.0, -1.0):
                inv.par[:] = base
                inv.par[idx] += sgn * h
                st, a_ = nearest_root(0, out[2], alpha, inv.par)
                res.append((a_, torque_of(out[2], a_, inv.par)) if st == 0 else (alpha, u))
            J[0, k] = (res[0][0] - res[1][0]) / (2 * h)
            J[3, k] = (res[0][1] - res[1][1]) / (2 * h)
        inv.par[:] = base
        var = np.array([v["gyro"], v["accel_0"], v["accel_1"], v["encoder_angle"],
                        v["encoder_velocity"] if self.rate_channel else 0.0])
        R = J @ np.diag(var) @ J.T + np.eye(4) * VAR_FLOOR
        inv.t, inv.alpha, inv.alpha_dot = r.t, alpha, r.gyro
        return z, R

    # -- one sample -----------------------------------------------------------------------------
    def process_noise(self, dt: float) -> np.ndarray:
        # white alpha'' and beta'' of std q_acc held over the interval
        q = self.q_acc ** 2
        a, b, c = q * dt ** 4 / 4, q * dt ** 3 / 2, q * dt ** 2
        Q = np.zeros((5, 5))
        Q[IA, IA] = Q[IB, IB] = a
        Q[IA, IAD] = Q[IAD, IA] = Q[IB, IBD] = Q[IBD, IB] = b
        Q[IAD, IAD] = Q[IBD, IBD] = c
        Q[IU, IU] = VAR_FLOOR if self.u_cmd is not None else self.q_u ** 2 * dt / self.dt_ctrl
        return Q

    def _estimate(self, r: Reading, valid_note: str, contact: int, slip=None):
        f = self.f
        x = f.x
        add, bdd, _z = self.state_accelerations(x)
        est = self.accept(r, float(x[IA]), float(x[IU]), contact, valid_note, float(add),
                          float(bdd), covariance=f.P.copy(), alpha_dot=float(x[IAD]),
                          beta=float(x[IB]), beta_dot=float(x[IBD]))
        if slip is None:
            return est
        return dataclasses.replace(est, slip=slip.flag, slip_statistic=slip.statistic)

    # -- the filter-specific steps (the EKF overrides these) -----------------------------------
    def predict(self, dt: float) -> None:
        f = self.f
        f.Q = self.process_noise(dt)
        f.predict(dt=dt)

    def predicted_measurement(self, z, R):
        """(zp, S, aux): the prior's predicted measurement, its covariance with R, and what
        correct() reuses (here the measurement sigma points)."""
        f = self.f
        if self.measure == "raw":
            H = np.empty((f.sigmas_f.shape[0], self.nz))
            measure_points(f.sigmas_f, self.rate_channel, self.defn, self.d, self.model,
                           self.zeta, self.rho, self.nu, self.gamma, self.zkind, self.zpar, H)
        else:
            H = f.sigmas_f[:, [IA, IAD, IB, IU]]
        zp = f.Wm @ H
        dz = H - zp
        S = (dz * f.Wc[:, None]).T @ dz + R
        return zp, S, H

    def increment_prediction(self, R):
        """(mean, cov) of the forecast wheel increment over the last period (and of the
        measured rate when there is one), the two counted angles' noise included."""
        f = self.f
        prev = getattr(f, "sigmas_prev", None)
        if prev is None:
            return None
        d = f.sigmas_f[:, IB] - prev[:, IB]
        cols = [d] if len(self.enc_idx) == 1 else [d, f.sigmas_f[:, IBD]]
        Hd = np.column_stack(cols)
        mean = f.Wm @ Hd
        dd = Hd - mean
        cov = (dd * f.Wc[:, None]).T @ dd
        cov[0, 0] += f.Q[IB, IB] + 2.0 * R[self.angle_idx, self.angle_idx]
        if len(self.enc_idx) == 2:
            cov[1, 1] += f.Q[IBD, IBD] + R[self.enc_idx[1], self.enc_idx[1]]
            cov[0, 1] += f.Q[IB, IBD]
            cov[1, 0] += f.Q[IB, IBD]
        return mean[0], cov

    def correct(self, z, R, keep, aux) -> None:
        f = self.f
        self._h_rows = iter(aux[:, keep])
        try:
            f.update(z[keep], R=R[np.ix_(keep, keep)])
        finally:
            self._h_rows = None

    def slip_test(self, z, R):
        """Test the encoder innovation; returns (channels to correct with, decision, aux)."""
        zp, S, aux = self.predicted_measurement(z, R)
        keep = list(range(len(z)))
        if not self.slip.enabled:
            return keep, None, aux
        if self.t is None:
            return keep, self.slip.untested(), aux     # no previous sample: no increment
        if self.u_cmd is None:
            # With the torque a random walk the wheel forecast is over-confident (the start-up
            # transient, docs/observer.md): the test would flag the noise and lock the
            # encoder out. It needs the commanded torque (docs/slip.md).
            return keep, self.slip.untested(), aux
        ei = self.enc_idx
        inc = self.increment_prediction(R)
        if inc is None or self.prev_counted is None:
            return keep, self.slip.untested(), aux
        # The counted increment over this period against the forecast's wheel increment:
        # unlike the absolute angle its variance does not grow while the encoder is
        # distrusted (the test keeps its power through a long slip). The rate, if measured,
        # is tested beside it (the joint covariance from the same points).
        d_mean, cov = inc
        y = [self.counted - self.prev_counted - d_mean]
        if len(ei) == 2:
            y.append(z[ei[1]] - zp[ei[1]])
        dec = self.slip.test(np.array(y), cov)
        if dec.resync:
            # Take the count as it is now (offset) and let the next increments teach the
            # wheel rate again: its variance reopened, uncorrelated with alpha.
            self.enc_offset += float(z[self.angle_idx] - zp[self.angle_idx])
            self.resync_pending = True
            keep = [k for k in keep if k not in ei]
        elif dec.flag:
            # The encoder is not trusted: its angle innovation becomes counted, not rolled.
            self.enc_offset += float(z[self.angle_idx] - zp[self.angle_idx])
            keep = [k for k in keep if k not in ei]
        return keep, dec, aux

    def update(self, r: Reading):
        """One synchronous reading: fuse it at r.t, then the estimate at r.t."""
        why = self.check(r)
        if why in ("out of order",) or (why and self.t is None and why != "no encoder rate"):
            return self.reject(r, why)
        failed, note, dec = self.fuse(r, why)
        if failed:
            return self.reject(r, failed)
        return self.estimate_at(r.t, note, dec)

    # -- sequential use (wip_core.fusion): each measurement at its own stamp -------------------
    def predict_to(self, t: float) -> None:
        """Forecast the filter to t (the torque in force: the last command()'s)."""
        if self.t_filter is None:
            self.t_filter = t
            return
        if t <= self.t_filter:
            return
        f = self.f
        if self.u_cmd is not None:
            f.x[IU] = self.u_cmd
            f.P[IU, :] = 0.0
            f.P[:, IU] = 0.0
            f.P[IU, IU] = VAR_FLOOR
        try:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                self.predict(t - self.t_filter)
                if not (np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))):
                    raise np.linalg.LinAlgError("non-finite filter state")
        except (np.linalg.LinAlgError, ValueError) as e:
            self.failed = self.restart(e)
        self.t_filter = t

    def fuse(self, r: Reading, why: str = ""):
        """Predict to r.t and correct with the channels r measures (NaN: not measured).

        Returns (failure reason or '', note, slip decision). why: a reason the reading
        cannot correct (the filter only forecasts).
        """
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            try:
                out = self._fuse(r, why)
            except (np.linalg.LinAlgError, ValueError) as e:
                self.failed = self.restart(e)
            failed, self.failed = self.failed, ""
            return (failed, "", None) if failed else ("",) + out

    def restart(self, e) -> str:
        """A covariance beyond repair: restart from the last estimate; the reason."""
        self.failures += 1
        f = self.f
        f.x = np.array([self.alpha, self.alpha_dot, self.u,
                        self.beta if math.isfinite(self.beta) else 0.0,
                        self.beta_dot if math.isfinite(self.beta_dot) else 0.0])
        f.P = np.diag([self.s0 ** 2, self.s0 ** 2, self.q_u ** 2, self.s0 ** 2, self.s0 ** 2])
        self.t_filter = self.t       # the state is the last estimate's
        return f"filter restarted: {e}"

    def _fuse(self, r: Reading, why: str):
        f = self.f
        self.predict_to(r.t)
        note = ""
        dec = None
        if why and why != "no encoder rate":
            note = "forecast: " + why           # nothing usable to correct with
        else:
            meas = (self.raw_measurement(r) if self.measure == "raw"
                    else self.inversion_measurement(r))
            if meas is None:
                note = "forecast: no inversion"
            else:
                z, R = meas
                rows = [k for k in range(len(z)) if math.isfinite(z[k])]
                enc = all(k in rows for k in self.enc_idx)
                if not rows:
                    note = "forecast: non-finite"
                else:
                    if enc and self.rebase_pending:
                        self.rebase_pending = False
                        zp = self.predicted_measurement(z, R)[0]
                        self.enc_offset += float(z[self.angle_idx] - zp[self.angle_idx])
                        z[self.angle_idx] = zp[self.angle_idx]
                        self.resync_pending = True
                    if enc:
                        self.counted = float(r.encoder_angle)
                        keep, dec, aux = self.slip_test(z, R)
                        self.prev_counted = self.counted
                        if dec is not None and dec.flag:
                            note = dec.reason
                    else:
                        # The slip test needs the increment since the previous encoder
                        # correction in one forecast: not over other sensors' updates.
                        self.prev_counted = None
                        keep, aux = list(range(len(z))), self.predicted_measurement(z, R)[2]
                    keep = [k for k in keep if k in rows]
                    if keep:
                        self.correct(np.where(np.isfinite(z), z, 0.0), R, keep, aux)
                    if self.resync_pending:
                        self.resync_pending = False
                        P_ = f.P
                        P_[IBD, :] = 0.0
                        P_[:, IBD] = 0.0
                        P_[IBD, IBD] = self.s0 ** 2
        if dec is None:
            self.prev_counted = None     # no increment over a bridged sample
            if self.slip.enabled and self.t is not None:
                dec = self.slip.untested()
        if not (np.all(np.isfinite(f.x)) and np.all(np.isfinite(f.P))):
            raise np.linalg.LinAlgError("non-finite filter state")
        return note, dec

    def estimate_at(self, t: float, note: str = "", dec=None):
        """The estimate at t (the filter forecast to t); the integral A steps to t."""
        self.predict_to(t)
        nan = math.nan
        if self.failed:
            failed, self.failed = self.failed, ""
            return self.reject(Reading(t, nan, (nan, nan), nan, nan), failed)
        f = self.f
        bd = f.x[IBD]
        contact = 0 if self.nu <= 0.0 or bd == 0.0 else (1 if bd > 0.0 else -1)
        return self._estimate(Reading(t, nan, (nan, nan), nan, nan), note, contact, dec)
