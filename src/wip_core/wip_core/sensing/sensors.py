"""Sensor models: what the gyro, the accelerometer and the wheel encoder report at a sample.

Units (all dimensionless, like the kernel; see docs/observer.md):

* time t in the model's unit T (T = sqrt(l/g) when gamma = 1);
* gyro: the pendulum rate alpha' in rad/T (positive about +y, REP 103);
* accelerometer, two definitions (parameter ``sensors.accel_definition``):

  - ``paper``: (a2, b2) = (y''/l, x''/r) with the paper's (section 3) kinematics
    x'' = r beta'' cos z + l alpha'' sin alpha,  y'' = r beta'' sin z + l alpha'' cos alpha + g,
    so a2 = rho beta'' sin z + alpha'' cos alpha + gamma,
    b2 = beta'' cos z + alpha'' sin alpha / rho (in units of 1/T^2). This is the paper's
    definition, kept to reproduce the paper; it is not what a real accelerometer measures.
  - ``body``: the specific force (acceleration of the mount point minus gravity) in the
    pendulum's body frame, in units of g: component 0 along the pendulum axis (towards the
    bob; +1 when upright at rest), component 1 normal to it, towards +x when upright
    (-sin alpha at rest). The mount point is at distance d = ``sensors.mount_distance`` * l
    from the axle on the pendulum axis. The wheel centre moves along the surface,
    dC/dbeta = r (cos z, sin z) (x forward, vertical up), so
    C'' = r beta'' (cos z, sin z) + r beta'^2 z_beta (-sin z, cos z) and the mount point
    P = C + d (sin alpha, cos alpha).

* encoder: the counted wheel angle beta in rad (quantized for the datasheet model) and a
  wheel rate in rad/T: measured directly by the paper's models, differenced from the
  counted angle by the datasheet model (the first reading then has no rate: NaN).

Sensor models (parameter ``sensors.model``): ``ideal`` (exact values), ``paper_relative``
(uniform relative errors in (-b, b), b = ``sensors.error_bound``, on the channels the
paper's figure caption names: the measured alpha'' (through a2), alpha' (gyro) and beta'
(encoder rate); b2 = x''/r and the counted angle stay exact), ``paper_relative_all`` (the
same errors on every channel: b2 and the counted angle too; kept for comparison),
``paper_additive`` (uniform additive errors in (-b, b) on every channel), ``datasheet`` (an
MPU-6000-like rate gyro, an MMA7361L-like analog accelerometer behind an ADC, and an
incremental encoder). Every model draws from numpy's PCG64 seeded with ``seed``.

The paper models draw one error per channel read, in the order gyro, accel_0, accel_1,
encoder angle, encoder rate, whether the model uses it or not: ``paper_relative`` draws the
errors of b2 and of the counted angle and discards them, so for one seed its gyro, a2 and
encoder-rate errors are those of ``paper_relative_all`` draw for draw (a clean comparison of
the two). With the body-frame accelerometer (not the paper's definition, the caption names
none of its channels) both relative models scale the whole specific force (a scale-factor
error on both components); they differ there only in the counted angle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wip_core.dynamics import kernel
from wip_core import params
from wip_core.dynamics.model import TrueSample, surface_arrays

from wip_core.compiled.jit import njit
from .noise_codes import SENSOR_ADDITIVE, SENSOR_CODES, SENSOR_RELATIVE_ALL

ACCEL_DEFINITIONS = params.ACCEL_DEFINITIONS
GYRO_FULL_SCALES_DPS = (250.0, 500.0, 1000.0, 2000.0)   # MPU-6000 FS_SEL 0..3
ACCEL_RANGES_G = {1.5: 0.800, 6.0: 0.206}               # MMA7361L range -> sensitivity [V/g]
CHANNELS = ("gyro", "accel_0", "accel_1", "encoder_angle", "encoder_velocity",
            "specific_force_0", "specific_force_1")
# The sensors.* parameters are declared in params.py (a parameter file must validate
# without importing this module).


@dataclass(frozen=True)
class Reading:
    """One sample of the sensors (units in the module docstring).

    A channel a sensor did not read on this sample (drivers timing) is NaN.
    """

    t: float
    gyro: float
    accel: tuple                     # the two channels of sensors.accel_definition
    encoder_angle: float
    encoder_velocity: float          # NaN when not available (first differenced sample)
    saturated: tuple = ()            # names of channels that hit their range this sample
    # What an IMU reads whatever the definition: the body-frame specific force at the mount
    # point in g (along, normal), with the errors the model gives the 'body' reading (accel
    # itself for 'body').
    specific_force: tuple = (math.nan, math.nan)


SENSORS = ("gyro", "accel", "encoder")   # the drivers of sensors.timing = 'drivers'
NAN2 = (math.nan, math.nan)
RELATIVE_MODELS = ("paper_relative", "paper_relative_all")


def encoder_count(first: bool, counted: float, beta_prev: float, beta: float,
                  k: float) -> float:
    """Return the counted wheel angle at beta.

    beta at the first sample, then the count so far plus k times the turn since beta_prev
    (k = 1 + slip_ratio while the encoder slips). Plain arithmetic: SensorSuite.read calls it,
    and harness.fastloop compiles it.
    """
    return beta if first else counted + k * (beta - beta_prev)


def paper_errors(code: int, defn: int, gamma: float, gyro: float, acc0: float, acc1: float,
                 angle: float, rate: float, e0: float, e1: float, e2: float, e3: float,
                 e4: float) -> tuple[float, float, float, float, float]:
    """Return (gyro, acc0, acc1, angle, rate) read with the errors e0..e4 of a paper model.

    code: SENSOR_ADDITIVE (each error added), SENSOR_RELATIVE (the caption: the motion part of
    a2 scaled, gravity (a known constant) not, alpha' and beta' scaled; the body-frame force
    is scaled whole, a scale-factor error) or SENSOR_RELATIVE_ALL (also b2 = x''/r and the
    counted angle). Plain arithmetic on floats: SensorSuite.read calls it, and the compiled
    loop (harness.fastloop) compiles this same function. A channel not read is NaN and stays.
    """
    if code == SENSOR_ADDITIVE:
        return gyro + e0, acc0 + e1, acc1 + e2, angle + e3, rate + e4
    every = code == SENSOR_RELATIVE_ALL
    if defn == 0:
        a0 = gamma + (acc0 - gamma) * (1.0 + e1)
    else:
        a0 = acc0 * (1.0 + e1)
    a1 = acc1 * (1.0 + e2) if every or defn != 0 else acc1
    return gyro * (1.0 + e0), a0, a1, angle * (1.0 + e3) if every else angle, rate * (1.0 + e4)


@njit(cache=True)
def surface_dz(beta, zkind, zpar):
    """dz/dbeta of the surface profile (0 on a constant or piecewise-constant surface)."""
    if zkind == kernel.Z_SINUSOID:
        return zpar[1] * zpar[2] * math.cos(zpar[2] * beta + zpar[3])
    return 0.0


@njit(cache=True)
def accel_affine(defn, alpha, a, b, z, zb, rho, gamma, d):
    """Return K0, K1, M00, M01, M10, M11 of the accelerometer reading K + M (alpha'', beta'').

    defn 0 = 'paper', 1 = 'body' (see the module docstring).
    """
    if defn == 0:
        return (gamma, 0.0, math.cos(alpha), rho * math.sin(z), math.sin(alpha) / rho, math.cos(z))
    sp = math.sin(alpha + z)
    cp = math.cos(alpha + z)
    k0 = (rho * b * b * zb * cp - d * a * a + gamma * math.cos(alpha)) / gamma
    k1 = (-rho * b * b * zb * sp - gamma * math.sin(alpha)) / gamma
    return (k0, k1, 0.0, rho * sp / gamma, d / gamma, rho * cp / gamma)


@njit(cache=True)
def accel_reading(defn, alpha, a, b, add, bdd, z, zb, rho, gamma, d):
    k0, k1, m00, m01, m10, m11 = accel_affine(defn, alpha, a, b, z, zb, rho, gamma, d)
    return k0 + m00 * add + m01 * bdd, k1 + m10 * add + m11 * bdd


def accel_code(cfg: params.Config) -> int:
    cfg = params.config(cfg)
    return ACCEL_DEFINITIONS.index(cfg.sensors.accel_definition)


def _slip_intervals(cfg: params.Config) -> list[tuple[float, float]]:
    v = cfg.sensors.encoder.slip_intervals
    if len(v) % 2 or any(b <= a for a, b in zip(v[::2], v[1::2])):
        raise params.ParameterError("sensors.encoder.slip_intervals", v,
                                    "an even-length list [t0, t1, ...] with t0 < t1, t2 < t3, ...")
    return list(zip(v[::2], v[1::2]))


def quantize(value: float, lsb: float, lo_code: int, hi_code: int) -> tuple[float, bool]:
    """Round to the nearest code in [lo_code, hi_code]; the flag says it was clamped.

    A non-finite value (a diverged plant) stays NaN, which every observer rejects.
    """
    if not math.isfinite(value):
        return math.nan, False
    code = round(value / lsb)
    if code < lo_code:
        return lo_code * lsb, True
    if code > hi_code:
        return hi_code * lsb, True
    return code * lsb, False


class SensorSuite:
    """The three sensors of ``cfg``; ``read`` is called once per sample, in time order."""

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.cfg = cfg
        self.model = cfg.sensors.model
        self.code = SENSOR_CODES.get(self.model)     # a paper model's (paper_errors); else None
        self.defn = accel_code(cfg)
        self.rho, self.gamma = cfg.rho, cfg.gamma
        self.d = cfg.sensors.mount_distance
        self.zkind, self.zpar = surface_arrays(cfg)
        self.bound = cfg.sensors.error_bound
        self.T = cfg.T
        self.slips = _slip_intervals(cfg)
        self.slip_ratio = cfg.sensors.encoder.slip_ratio
        if self.model == "datasheet":
            fs = cfg.sensors.gyro.full_scale_dps
            if fs not in GYRO_FULL_SCALES_DPS:
                raise params.ParameterError("sensors.gyro.full_scale_dps", fs,
                                            "one of "
                                            + ", ".join(f"{v:g}" for v in GYRO_FULL_SCALES_DPS))
            rg = cfg.sensors.accel.range_g
            if rg not in ACCEL_RANGES_G:
                raise params.ParameterError("sensors.accel.range_g", rg, "1.5 or 6")
            bits = cfg.sensors.gyro.bits
            self.g_lsb = 2.0 * fs / 2 ** bits                       # deg/s per code
            self.g_codes = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
            self.g_sigma = (cfg.sensors.gyro.noise_density
                            * math.sqrt(cfg.sensors.gyro.bandwidth_hz))
            self.g_bias = cfg.sensors.gyro.bias_dps
            self.a_range = rg
            self.a_sens = ACCEL_RANGES_G[rg]                         # V/g
            self.a_sigma = cfg.sensors.accel.noise_density_ug * 1e-6 * math.sqrt(
                cfg.sensors.accel.bandwidth_hz)                     # g
            self.a_offset = cfg.sensors.accel.offset_g
            vref = cfg.sensors.accel.adc_vref
            self.v0 = 0.5 * vref
            self.v_lsb = vref / 2 ** cfg.sensors.accel.adc_bits
            self.v_codes = (0, 2 ** cfg.sensors.accel.adc_bits - 1)
            self.enc_lsb = 2.0 * math.pi / cfg.sensors.encoder.cpr
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.cfg.seed)
        self._counted = None      # counted wheel angle (true rotation with slip added)
        self._beta_prev = None
        self._q_prev = None       # previous quantized angle and its time (differencing)
        self._t_prev = None
        self._last = None
        # drivers timing: each sensor draws from its own stream, so one driver's rate does not
        # change another's noise
        self._driver_rng = {k: np.random.default_rng([self.cfg.seed, 0xD81, i])
                            for i, k in enumerate(SENSORS)}

    # -- the noise-free channel values ------------------------------------------------------
    def true_accel(self, s: TrueSample) -> tuple[float, float]:
        zb = surface_dz(s.beta, self.zkind, self.zpar)
        return accel_reading(self.defn, s.alpha, s.alpha_dot, s.beta_dot, s.alpha_ddot,
                             s.beta_ddot, s.z, zb, self.rho, self.gamma, self.d)

    def slipping(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.slips)

    def _count(self, s: TrueSample) -> tuple[float, float]:
        """Count (angle, rate): the encoder follows the wheel, except while slipping."""
        k = 1.0 + self.slip_ratio if self.slip_ratio and self.slipping(s.t) else 1.0
        self._counted = encoder_count(self._counted is None, self._counted, self._beta_prev,
                                      s.beta, k)
        self._beta_prev = s.beta
        return self._counted, k * s.beta_dot

    # -- one sample ---------------------------------------------------------------------------
    def read(self, s: TrueSample, sensor: str | None = None) -> Reading:
        """Read all sensors at once (sensor None), or one driver of SENSORS.

        A driver reads with its own noise stream (drivers timing: the other channels are NaN).
        """
        if sensor is None:
            rng, chans = self.rng, SENSORS
        else:
            rng, chans = self._driver_rng[sensor], (sensor,)
        gyro_on, accel_on, enc_on = (c in chans for c in SENSORS)
        acc = self.true_accel(s) if accel_on else NAN2
        sf = (self.true_specific_force(s) if self.defn == 0 else acc) if accel_on else NAN2
        angle, rate = self._count(s) if enc_on else (math.nan, math.nan)
        sat: list[str] = []
        m = self.model
        if m == "ideal":
            r = Reading(s.t, s.alpha_dot if gyro_on else math.nan, acc, angle, rate,
                        specific_force=sf)
        elif m in RELATIVE_MODELS or m == "paper_additive":
            # One draw per channel read (all five at once for a synchronous reading), used
            # or not: the two relative models share their draws (module docstring).
            # Python floats: their arithmetic below costs a third of numpy scalars'.
            if sensor is None:
                e = rng.uniform(-self.bound, self.bound, size=5).tolist()
            else:
                e = [0.0] * 5
                idx = [k for k, c in enumerate((gyro_on, accel_on, accel_on, enc_on, enc_on))
                       if c]
                for k, v in zip(idx, rng.uniform(-self.bound, self.bound, size=len(idx))):
                    e[k] = float(v)
            gyro, a0, a1, angle, rate = paper_errors(
                self.code, self.defn, self.gamma, s.alpha_dot if gyro_on else math.nan,
                acc[0], acc[1], angle, rate, *e)
            if m in RELATIVE_MODELS:
                sf = (sf[0] * (1.0 + e[1]), sf[1] * (1.0 + e[2]))
            else:
                sf = (sf[0] + e[1], sf[1] + e[2])
            r = Reading(s.t, gyro, (a0, a1), angle, rate, specific_force=sf)
        else:
            n = np.zeros(3)
            idx = [k for k, c in enumerate((gyro_on, accel_on, accel_on)) if c]
            n[idx] = rng.standard_normal(len(idx))
            r = self._datasheet(s, n, acc, sf, angle, sat, gyro_on, enc_on)
        self._last = r
        return r

    def true_specific_force(self, s: TrueSample) -> tuple[float, float]:
        """Return the body-frame specific force at the mount point [g] (what an IMU reads)."""
        zb = surface_dz(s.beta, self.zkind, self.zpar)
        return accel_reading(1, s.alpha, s.alpha_dot, s.beta_dot, s.alpha_ddot, s.beta_ddot,
                             s.z, zb, self.rho, self.gamma, self.d)

    def _axes_g(self, acc) -> tuple[float, float]:
        """Return the two sensitive axes in g: paper (y'', x''), body (along, normal)."""
        if self.defn == 0:
            return acc[0] / self.gamma, self.rho * acc[1] / self.gamma
        return acc[0], acc[1]

    def _from_axes_g(self, ax) -> tuple[float, float]:
        if self.defn == 0:
            return ax[0] * self.gamma, ax[1] * self.gamma / self.rho
        return ax[0], ax[1]

    def _adc(self, axes_g, n, sat: list, mark: bool) -> list:
        """Sample the analog accelerometer (clipped at its range) by the ADC, in g."""
        out = []
        for k, a_g in enumerate(axes_g):
            a = a_g + self.a_offset + self.a_sigma * n[1 + k]
            if abs(a) > self.a_range:
                a = math.copysign(self.a_range, a)
                if mark:
                    sat.append(f"accel_{k}")
            vq, clamped = quantize(self.v0 + self.a_sens * a, self.v_lsb, *self.v_codes)
            if clamped and mark and f"accel_{k}" not in sat:
                sat.append(f"accel_{k}")
            out.append((vq - self.v0) / self.a_sens)
        return out

    def _datasheet(self, s: TrueSample, n, acc, sf, angle: float, sat: list, gyro_on: bool,
                   enc_on: bool) -> Reading:
        T = self.T
        gyro = math.nan
        if gyro_on:
            # Gyro: rate in deg/s, offset and white noise, then the 16-bit converter clamps.
            w = math.degrees(s.alpha_dot / T) + self.g_bias + self.g_sigma * n[0]
            wq, clamped = quantize(w, self.g_lsb, *self.g_codes)
            if clamped:
                sat.append("gyro")
            gyro = math.radians(wq) * T
        accel = self._from_axes_g(self._adc(self._axes_g(acc), n, sat, True))
        force = self._adc(sf, n, [], False) if self.defn == 0 else accel
        q = vel = math.nan
        if enc_on:
            # Encoder: counts of the counted angle; rate by differencing.
            q = (math.floor(angle / self.enc_lsb + 0.5) * self.enc_lsb if math.isfinite(angle)
                 else math.nan)
            if self._q_prev is None or s.t <= self._t_prev:
                vel = math.nan
            else:
                vel = (q - self._q_prev) / (s.t - self._t_prev)
            self._q_prev, self._t_prev = q, s.t
        return Reading(s.t, gyro, accel, q, vel, tuple(sat), specific_force=tuple(force))

    # -- what the model implies ---------------------------------------------------------------
    def variances(self, reading: Reading | None = None, dt: float | None = None) -> dict:
        """Per-channel error variances in the Reading's units (CHANNELS are the keys).

        Relative errors scale with the value: they are evaluated at ``reading`` (default:
        the last one read). The differenced encoder rate uses ``dt`` (default cfg.dt).
        """
        m = self.model
        if m == "ideal":
            return {c: 0.0 for c in CHANNELS}
        b2 = self.bound ** 2 / 3.0                      # variance of U(-b, b)
        if m == "paper_additive":
            return {c: b2 for c in CHANNELS}
        if m in RELATIVE_MODELS:
            r = reading or self._last
            if r is None:
                raise ValueError("relative errors: variances() needs a reading")
            every = m == "paper_relative_all"
            a0 = r.accel[0] - self.gamma if self.defn == 0 else r.accel[0]
            a1 = r.accel[1] if every or self.defn != 0 else 0.0     # b2 exact: no error
            vals = (r.gyro, a0, a1, r.encoder_angle if every else 0.0, r.encoder_velocity,
                    *r.specific_force)
            # v = x (1 + e): var = x^2 b^2/3, with x ~ v to first order in b.
            return {c: (0.0 if not math.isfinite(v) else v * v * b2)
                    for c, v in zip(CHANNELS, vals)}
        T = self.T
        g_var = (self.g_sigma ** 2 + self.g_lsb ** 2 / 12.0) * (math.radians(1.0) * T) ** 2
        a_var_g = self.a_sigma ** 2 + (self.v_lsb / self.a_sens) ** 2 / 12.0
        scale = (self.gamma, self.gamma / self.rho) if self.defn == 0 else (1.0, 1.0)
        q_var = self.enc_lsb ** 2 / 12.0
        dt = dt or self.cfg.dt
        return {"gyro": g_var, "accel_0": a_var_g * scale[0] ** 2,
                "accel_1": a_var_g * scale[1] ** 2,
                "encoder_angle": q_var, "encoder_velocity": 2.0 * q_var / dt ** 2,
                "specific_force_0": a_var_g, "specific_force_1": a_var_g}


def make_sensors(cfg: params.Config) -> SensorSuite:
    return SensorSuite(cfg)
