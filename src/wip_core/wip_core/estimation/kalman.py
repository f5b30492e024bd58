"""What the two Kalman filters (ukf.UKFObserver, ekf.EKFObserver) share, written once.

State x = (alpha, alpha', u, beta, beta') = COVARIANCE_ORDER; u is the torque held since the
previous sample. Both forecast through the compiled stick-slip kernel (kernel.advance, located
stops and breakaways) and correct with the same measurements; they differ only in how the
uncertainty is carried (sigma points or a Jacobian), the filter-specific steps below.

Process noise over an interval dt: white alpha'' and beta'' of std q = observer.ukf.accel_noise
held over it, and the torque

    Q[a, a] = q^2 dt^4 / 4,  Q[a, a'] = q^2 dt^3 / 2,  Q[a', a'] = q^2 dt^2   (a = alpha, beta)
    Q[u, u] = VAR_FLOOR with the commanded torque known, else torque_noise^2 dt / dt_ctrl

When the loop says which torque it commands (``command(u)``; loop.closed_loop, the
fusion front end) the forecast holds that torque (x[u] = u, its variance VAR_FLOOR); otherwise
u is a random walk.

Corrections (observer.ukf.measure):
* 'raw': the readings themselves through the sensor model (sensors.accel_reading),
  z = (gyro, accel_0, accel_1, counted angle - encoder offset[, rate]), R = diag of the
  per-channel variances the sensor model declares. The differenced encoder rate of the
  datasheet model averages over the last period and is not a function of the state: only
  the counted angle is used then.
* 'inversion': z = (alpha, alpha', beta, u) from the inversion observer, R = J diag(var) J^T
  with J the inversion's central-difference Jacobian in the reading channels.

Encoder slip (slip.*, wip_core.sensing.slip): before each correction the encoder part of the
innovation is tested (normalized innovation squared, chi-square); while slip is flagged the
encoder channels are left out of the correction and the angle innovation is absorbed into
an encoder offset (Estimate.slip, status SLIP, counters in self.slip).

Sequential use (wip_core.estimation.fusion): predict_to(t), fuse(reading) at its own stamp (NaN: a
channel not measured), estimate_at(t). A covariance beyond repair restarts the filter from
the last estimate (restart(): status RESTARTED, counted in health()).
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from wip_core import params
from wip_core.dynamics import kernel
from ..params import substeps
from wip_core.dynamics.model import MODEL_CODES
from wip_core.sensing.sensors import Reading, SensorSuite, accel_reading, surface_dz
from wip_core.sensing.slip import Decision, SlipDetector
from .base import ReadingObserver
from .estimate import Estimate, Reason, Why
from .inversion import InversionObserver
from .inversion_algebra import A1, ACC0, ACC1, B1, nearest_root, torque_of

from wip_core.compiled.jit import njit

IA, IAD, IU, IB, IBD = range(5)
VAR_FLOOR = 1e-14   # keeps R positive definite for exact ('ideal') channels


@njit(cache=True)
def forecast_points(sig, dt, nsub, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """Each state (row) through one interval of the stick-slip kernel, torque held."""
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
    add, bdd = kernel.accelerations(mode, x[IA], x[IAD], x[IBD], x[IU], model, zeta, rho, nu,
                                    gamma, z)
    return add, bdd, z


@njit(cache=True)
def measure_points(sig, rate, defn, d, model, zeta, rho, nu, gamma, zkind, zpar, out):
    """Compute the raw readings each state (row) implies: gyro, accelerometer, angle (, rate)."""
    for i in range(sig.shape[0]):
        x = sig[i]
        add, bdd, z = state_accel(x, model, zeta, rho, nu, gamma, zkind, zpar)
        zb = surface_dz(x[IB], zkind, zpar)
        a0, a1 = accel_reading(defn, x[IA], x[IAD], x[IBD], add, bdd, z, zb, rho, gamma, d)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = x[IAD], a0, a1, x[IB]
        if rate:
            out[i, 4] = x[IBD]


@njit(cache=True)
def inversion_points(sig, out):
    """Write the inversion's measurement (alpha, alpha', beta, u) of each state (row)."""
    for i in range(sig.shape[0]):
        out[i, 0], out[i, 1] = sig[i, IA], sig[i, IAD]
        out[i, 2], out[i, 3] = sig[i, IB], sig[i, IU]


@dataclass(frozen=True)
class Fused:
    """What fuse() made of one reading.

    note: FORECAST (nothing usable to correct with) or SLIP (the encoder left out), None when
    it corrected normally; decision: the slip test's (None when it did not run); failure:
    RESTARTED, the filter was restarted (the estimate of this reading is refused).
    """

    note: Reason | None = None
    decision: Decision | None = None
    failure: Reason | None = None


class KalmanObserver(ReadingObserver, abc.ABC):
    """The shared filter of the Kalman observers.

    It does the command handling, measurement builders, slip gate, restart, and the sequential
    predict_to / fuse / estimate_at the fusion front end calls.

    One correction with measurement z, covariance R, its prediction zp and innovation
    covariance S (predicted_measurement), over the channels `keep` the slip gate lets through:

        x+ = x + K (z - zp),    K = P_xz S^-1

    with P+ as the filter carries it (correct()). The filter-specific steps are forecast(),
    predicted_measurement(), increment_prediction() and correct().
    """

    takes_command = True

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.model = MODEL_CODES[cfg.model]
        self.measure = cfg.observer.ukf.measure
        # Raw readings are fused one by one at their stamps; the inversion of a whole reading
        # needs the channels aligned at the instant.
        self.sequential = self.measure == "raw"
        self.use_command = cfg.observer.ukf.use_command
        self.q_acc = cfg.observer.ukf.accel_noise
        self.q_u = cfg.observer.ukf.torque_noise
        self.s0 = cfg.observer.ukf.initial_std
        self.h = cfg.h
        self.dt_ctrl = cfg.dt
        self.sensors = SensorSuite(cfg)          # its variances, never its readings
        self.defn = self.sensors.defn
        self.d = cfg.sensors.mount_distance
        self.rate_channel = cfg.sensors.model != "datasheet"
        self.inv = InversionObserver(cfg) if self.measure == "inversion" else None
        self.failures = 0
        if self.measure == "raw":
            self.angle_idx = 3
            self.enc_idx = [3, 4] if self.rate_channel else [3]
        else:
            self.angle_idx = 2
            self.enc_idx = [2]
        self.slip = SlipDetector(cfg, len(self.enc_idx))
        super().__init__(cfg)

    # -- the filter-specific steps ---------------------------------------------------------------
    @abc.abstractmethod
    def new_filter(self) -> None:
        """Set up the filter's own state after a reset (x and P are set by reset())."""

    @abc.abstractmethod
    def forecast(self, dt: float) -> None:
        """x, P to dt later with process noise self.Q."""

    @abc.abstractmethod
    def predicted_measurement(self, z, R):
        """Return (zp, S, aux) of the prior.

        The prior's predicted measurement, its covariance with R, and what correct() reuses.
        """

    @abc.abstractmethod
    def increment_prediction(self, R):
        """Return (mean, cov) of the forecast wheel increment over the last period.

        Also of the measured rate when there is one; the two counted angles' noise is included.
        None before the first forecast.
        """

    @abc.abstractmethod
    def correct(self, z, R, keep, aux) -> None:
        """Apply the correction with channels keep of (z, R)."""

    def covariance_repairs(self) -> int:
        """Covariances repaired (eigenvalues clipped) instead of a restart."""
        return 0

    # -- set-up ----------------------------------------------------------------------------------
    def reset(self) -> None:
        super().reset()
        cfg = self.cfg
        self.nz = 5 if self.measure == "raw" and self.rate_channel else 4
        self.new_filter()
        self.x = np.array([cfg.initial.alpha, cfg.initial.alpha_dot, 0.0, cfg.initial.beta,
                           cfg.initial.beta_dot])
        self.P = np.diag([self.s0 ** 2, self.s0 ** 2, self.q_u ** 2, self.s0 ** 2, self.s0 ** 2])
        self.u_cmd = None            # torque commanded at the last sample, if told
        self.u_spread = 0.0          # the std of the torque over the next forecast (command())
        self.t_filter = None         # the time the filter state is at
        self.failed = None           # a restart since the last fuse / estimate: its reason
        self.enc_offset = 0.0        # counted angle minus wheel angle, absorbed while slipping
        self.resync_pending = False
        self.rebase_pending = False  # rebase_encoder(): the next count re-bases the wheel
        self.counted = None          # the counted angle of this and of the last tested sample
        self.prev_counted = None
        self.slip.reset()
        if self.inv is not None:
            self.inv.reset()

    def health(self) -> dict:
        """Counters for diagnostics: filter restarts and repaired covariances."""
        return {"filter_restarts": self.failures, "covariance_repairs": self.covariance_repairs()}

    def rebase_encoder(self) -> None:
        """Re-base the wheel on the encoder's next count, after the encoder was silent.

        Take its next count as it is (an offset, as after a slip) and reopen the wheel rate's
        variance, rather than read the gap's drift as motion.
        """
        self.rebase_pending = True
        self.prev_counted = None

    def command(self, u: float, spread: float = 0.0) -> None:
        """Set the torque held from the last reading on (called by the loop after each update).

        spread: the std of the torque over the next forecast, when the robot may not have
        switched to u where the filter does (wip_core.estimation.fusion: realtime).
        """
        if self.use_command and math.isfinite(u):
            self.u_cmd = float(u)
            self.u_spread = spread if math.isfinite(spread) else 0.0

    # -- the model -------------------------------------------------------------------------------
    def nsub(self, dt: float) -> int:
        """Return the kernel's substeps over dt."""
        return substeps(dt, self.h)

    def propagate(self, states, dt: float):
        """Each state (row) through dt of the stick-slip kernel, its torque held."""
        out = np.empty_like(states)
        forecast_points(states, dt, self.nsub(dt), self.model, self.zeta, self.rho, self.nu,
                        self.gamma, self.zkind, self.zpar, out)
        return out

    def measure_raw(self, states, out) -> None:
        """Write the raw readings (out, rows) each state (row) implies."""
        measure_points(states, self.rate_channel, self.defn, self.d, self.model, self.zeta,
                       self.rho, self.nu, self.gamma, self.zkind, self.zpar, out)

    def process_noise(self, dt: float, known: bool) -> np.ndarray:
        # white alpha'' and beta'' of std q_acc held over the interval
        q = self.q_acc ** 2
        a, b, c = q * dt ** 4 / 4, q * dt ** 3 / 2, q * dt ** 2
        Q = np.zeros((5, 5))
        Q[IA, IA] = Q[IB, IB] = a
        Q[IA, IAD] = Q[IAD, IA] = Q[IB, IBD] = Q[IBD, IB] = b
        Q[IAD, IAD] = Q[IBD, IBD] = c
        Q[IU, IU] = VAR_FLOOR if known else self.q_u ** 2 * dt / self.dt_ctrl
        return Q

    def predict(self, dt: float, known: bool) -> None:
        self.Q = self.process_noise(dt, known)
        self.forecast(dt)

    # -- measurements ----------------------------------------------------------------------------
    def raw_measurement(self, r: Reading):
        v = self.sensors.variances(r, dt=self.dt_ctrl)
        z = [r.gyro, r.accel[0], r.accel[1], r.encoder_angle - self.enc_offset]
        var = [v["gyro"], v["accel_0"], v["accel_1"], v["encoder_angle"]]
        if self.rate_channel:
            z.append(r.encoder_velocity)
            var.append(v["encoder_velocity"])
        return np.array(z), np.diag(np.maximum(var, VAR_FLOOR))

    def inversion_measurement(self, r: Reading):
        """Return (alpha, alpha', beta, u) and their covariance from the reading variances.

        None when the reading has no inversion.
        """
        inv = self.inv
        sol = inv.solve(r)
        if isinstance(sol, Reason):
            return None
        alpha, u = sol.alpha, sol.u
        v = self.sensors.variances(r, dt=self.dt_ctrl)
        z = np.array([alpha, r.gyro, r.encoder_angle - self.enc_offset, u])
        # d(alpha, u)/d(channel) by central differences of the same inversion.
        J = np.zeros((4, 5))
        J[1, 0] = 1.0
        J[2, 3] = 1.0
        base = inv.par.copy()
        for k, (idx, var) in enumerate(((A1, v["gyro"]), (ACC0, v["accel_0"]),
                                        (ACC1, v["accel_1"]), (None, v["encoder_angle"]),
                                        (B1, v["encoder_velocity"]))):
            if idx is None or var <= 0.0:
                continue
            h = max(1e-7, 1e-3 * math.sqrt(var))
            res = []
            for sgn in (1.0, -1.0):
                inv.par[:] = base
                inv.par[idx] += sgn * h
                st, a_ = nearest_root(0, sol.contact, alpha, inv.par)
                res.append((a_, torque_of(sol.contact, a_, inv.par)) if st == 0 else (alpha, u))
            J[0, k] = (res[0][0] - res[1][0]) / (2 * h)
            J[3, k] = (res[0][1] - res[1][1]) / (2 * h)
        inv.par[:] = base
        var = np.array([v["gyro"], v["accel_0"], v["accel_1"], v["encoder_angle"],
                        v["encoder_velocity"] if self.rate_channel else 0.0])
        R = J @ np.diag(var) @ J.T + np.eye(4) * VAR_FLOOR
        inv.t, inv.alpha, inv.alpha_dot = r.t, alpha, r.gyro
        return z, R

    # -- the slip gate ---------------------------------------------------------------------------
    def increment_covariance(self, cov, R):
        """Add the process and measurement noise to cov of the forecast increment (and rate).

        The process noise is over the period; the measurement noise is the two counted angles'
        (and the rate's).
        """
        Q = self.Q
        cov[0, 0] += Q[IB, IB] + 2.0 * R[self.angle_idx, self.angle_idx]
        if len(self.enc_idx) == 2:
            cov[1, 1] += Q[IBD, IBD] + R[self.enc_idx[1], self.enc_idx[1]]
            cov[0, 1] += Q[IB, IBD]
            cov[1, 0] += Q[IB, IBD]
        return cov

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

    # -- one synchronous reading -----------------------------------------------------------------
    def update(self, r: Reading) -> Estimate:
        """Fuse one synchronous reading at r.t, then return the estimate at r.t.

        A reading that cannot correct (after the first) is bridged by the forecast.
        """
        why = self.check(r)
        if why is not None and (why.why is Why.OUT_OF_ORDER
                                or (self.t is None and why.why is not Why.NO_RATE)):
            return self.reject(r, why)
        step = self.fuse(r, why)
        if step.failure is not None:
            return self.reject(r, step.failure)
        return self.estimate_at(r.t, step)

    # -- sequential use (estimation.fusion): each measurement at its own stamp --------------------
    def predict_to(self, t: float, spread: float = 0.0, held: float | None = None) -> None:
        """Forecast the filter to t (the torque in force: the last command()'s).

        spread: the std of the held torque over this forecast (see command()); held: the
        torque the robot reports it held up to t (the wheel's effort), known exactly.
        """
        if self.t_filter is None:
            self.t_filter = t
            return
        if t <= self.t_filter:
            return
        u = self.u_cmd if held is None else held
        if u is not None:
            spread, self.u_spread = (max(spread, self.u_spread) if held is None else 0.0), 0.0
            self.x[IU] = u
            self.P[IU, :] = 0.0
            self.P[:, IU] = 0.0
            self.P[IU, IU] = max(spread * spread, VAR_FLOOR)
        try:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                self.predict(t - self.t_filter, known=u is not None)
                self.check_finite()
        except (np.linalg.LinAlgError, ValueError) as e:
            self.failed = self.restart(e)
        self.t_filter = t

    def fuse(self, r: Reading, why: Reason | None = None) -> Fused:
        """Predict to r.t and correct with the channels r measures (NaN: not measured).

        why: a reason the reading cannot correct (the filter only forecasts).
        """
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            try:
                note, dec = self._fuse(r, why)
            except (np.linalg.LinAlgError, ValueError) as e:
                self.failed = self.restart(e, at=r.t)
            failed, self.failed = self.failed, None
            return Fused(failure=failed) if failed is not None else Fused(note, dec)

    def restart(self, e, at: float | None = None) -> Reason:
        """Restart from the last estimate after a covariance beyond repair; return the reason.

        at: the time the filter restarts at (the failed measurement's stamp), else the last
        estimate's. Not the last estimate's after a failed correction: while estimates fail
        it does not advance, and every later forecast would start from it, over a longer gap
        each time (over DDS a restart then followed at every sample for 9 s).
        """
        self.failures += 1
        self.x = np.array([self.alpha, self.alpha_dot, self.u,
                           self.beta if math.isfinite(self.beta) else 0.0,
                           self.beta_dot if math.isfinite(self.beta_dot) else 0.0])
        self.P = np.diag([self.s0 ** 2, self.s0 ** 2, self.q_u ** 2, self.s0 ** 2, self.s0 ** 2])
        self.t_filter = self.t if at is None else at
        return Reason(Why.RESTARTED, f"filter restarted: {e}")

    def _fuse(self, r: Reading, why: Reason | None):
        self.predict_to(r.t)
        note = None
        dec = None
        if why is not None and why.why is not Why.NO_RATE:
            note = Reason(Why.FORECAST, "forecast: " + why.text)   # nothing usable to correct with
        else:
            meas = (self.raw_measurement(r) if self.measure == "raw"
                    else self.inversion_measurement(r))
            if meas is None:
                note = Reason(Why.FORECAST, "forecast: no inversion")
            else:
                z, R = meas
                rows = [k for k in range(len(z)) if math.isfinite(z[k])]
                enc = all(k in rows for k in self.enc_idx)
                if not rows:
                    note = Reason(Why.FORECAST, "forecast: non-finite")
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
                            note = Reason(Why.SLIP, dec.reason)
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
                        P_ = self.P
                        P_[IBD, :] = 0.0
                        P_[:, IBD] = 0.0
                        P_[IBD, IBD] = self.s0 ** 2
        if dec is None:
            self.prev_counted = None     # no increment over a bridged sample
            if self.slip.enabled and self.t is not None:
                dec = self.slip.untested()
        self.check_finite()
        return note, dec

    def check_finite(self) -> None:
        """Raise LinAlgError if the state or its covariance is not finite."""
        if not math.isfinite(self.x.sum() + self.P.sum()):     # one pass: any NaN or Inf
            raise np.linalg.LinAlgError("non-finite filter state")

    def estimate_at(self, t: float, fused: Fused | None = None) -> Estimate:
        """Return the estimate at t (the filter forecast to t), with what the last fuse() noted.

        The integral A steps to t.
        """
        self.predict_to(t)
        nan = math.nan
        at = Reading(t, nan, (nan, nan), nan, nan)
        if self.failed is not None:
            failed, self.failed = self.failed, None
            return self.reject(at, failed)
        bd = self.x[IBD]
        contact = 0 if self.nu <= 0.0 or bd == 0.0 else (1 if bd > 0.0 else -1)
        x = np.asarray(self.x, dtype=float)
        add, bdd, _z = state_accel(x, self.model, self.zeta, self.rho, self.nu, self.gamma,
                                   self.zkind, self.zpar)
        dec = None if fused is None else fused.decision
        return self.accept(at, float(x[IA]), float(x[IU]), contact,
                           None if fused is None else fused.note, float(add), float(bdd),
                           covariance=self.P.copy(), alpha_dot=float(x[IAD]), beta=float(x[IB]),
                           beta_dot=float(x[IBD]), slip=False if dec is None else dec.flag,
                           slip_statistic=nan if dec is None else dec.statistic)
