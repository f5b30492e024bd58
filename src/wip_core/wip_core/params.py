"""Every parameter of the core, declared once: type, default, description and bounds.

The ROS nodes build their ParameterDescriptors from SPECS and the headless tools read the
same ``config/wip.yaml`` (``ros__parameters`` form), so a name means the same everywhere.
The ROS layer's own ros.* parameters are declared in wip_ros.ros_params; here they are
foreign names, passed over.

Each name belongs to one group (GROUPS: model, control, initial, sensors, observer), and
``typed(values)`` gives a validated set as nested frozen dataclasses (a Config), ``cfg.observer
.ukf.accel_noise``, with the derived quantities (T, substeps, hard) computed once. The core
reads its parameters that way only; ``config(values)`` types a flat mapping on entry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, make_dataclass
from functools import cached_property
from typing import Any

import yaml

MODELS = ("paper", "no_beta_dot_sq", "hard_inclined", "hard_horizontal")
HARD_MODELS = ("hard_inclined", "hard_horizontal")   # the reduced equations: no friction
SURFACES = ("constant", "sinusoid", "piecewise")
SENSOR_MODELS = ("ideal", "paper_relative", "paper_relative_all", "paper_additive", "datasheet")
ACCEL_DEFINITIONS = ("paper", "body")
OBSERVER_METHODS = ("exact", "inversion", "small_angle", "ukf", "ekf")
INTEGRALS = ("trapezoid", "formula")
TIMINGS = ("synchronous", "drivers")


class ParameterError(ValueError):
    """A parameter value outside what is allowed; the message names both."""

    def __init__(self, name: str, value: Any, allowed: str):
        super().__init__(f"parameter '{name}' = {value!r} is invalid: allowed {allowed}")
        self.name = name
        self.value = value
        self.allowed = allowed


class UnknownParameter(ParameterError):
    """A name no table declares (a typo): the message names the nearest declared one."""

    def __init__(self, name: str, value: Any, names, where: str = ""):
        ValueError.__init__(self, unknown_message(name, names, where))
        self.name = name
        self.value = value
        self.allowed = "a declared parameter"


def nearest(name: str, names) -> str | None:
    """Return the declared name closest to name (difflib), or None if none is close."""
    import difflib
    close = difflib.get_close_matches(name, list(names), n=1, cutoff=0.6)
    return close[0] if close else None


def unknown_message(name: str, names, where: str = "") -> str:
    near = nearest(name, names)
    hint = (f"did you mean '{near}'?" if near else
            "allowed a declared parameter (config/wip.yaml lists every one)")
    return f"parameter '{name}'{where} is not a parameter of the suite: {hint}"


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


@dataclass(frozen=True)
class Spec:
    name: str
    type: type          # float, int, str, bool or list (list of float)
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False   # True: value must be > low (not >=)
    choices: tuple = field(default=())

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type is list:
            return "a list of finite floats"
        if self.low is None and self.high is None:
            return f"any finite {self.type.__name__}"
        lo = "(" if self.low_open else "["
        t = self.type.__name__
        return f"{_article(t)} {t} in {lo}{self.low}, {self.high}]"

    def check(self, value: Any) -> Any:
        """Return value coerced to the declared type, or raise ParameterError."""
        t = self.type
        if t is bool:
            if not isinstance(value, bool):
                raise ParameterError(self.name, value, "true or false")
            return value
        if t is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ParameterError(self.name, value, self.allowed())
            return value
        if t is list:
            if not isinstance(value, (list, tuple)) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                    for v in value):
                raise ParameterError(self.name, value, self.allowed())
            return [float(v) for v in value]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(self.name, value, self.allowed())
        if t is int:
            if isinstance(value, float) and not value.is_integer():
                raise ParameterError(self.name, value, self.allowed())
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(self.name, value, self.allowed())
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise ParameterError(self.name, value, self.allowed())
        if self.high is not None and value > self.high:
            raise ParameterError(self.name, value, self.allowed())
        return value


G = 1e6  # generous bound for gains and such: finite, but not limiting


def driver_timing(name: str, rate: float, what: str) -> list[Spec]:
    """sensors.<name>.*: when the driver of sensors.timing = 'drivers' samples and stamps."""
    k = f"sensors.{name}."
    return [
        Spec(k + "rate_hz", float, rate, f"drivers timing: {what} sample rate [Hz]", 0.0,
             100000.0, low_open=True),
        Spec(k + "phase_s", float, 0.0, f"drivers timing: {what} first sample instant [s]; "
             "samples at phase_s + n / rate_hz", 0.0, 10.0),
        Spec(k + "stamp_offset_s", float, 0.0, f"drivers timing: {what} stamp minus the true "
             "sample instant [s] (a driver's stamping latency or clock error)", -1.0, 1.0),
        Spec(k + "stamp_jitter_s", float, 0.0, f"drivers timing: {what} stamps carry a further "
             "error uniform in (-jitter, jitter) [s], below half a sample interval", 0.0, 1.0)]


SPECS: dict[str, Spec] = {s.name: s for s in [
    Spec("model", str, "paper", "equations of motion: 'paper' = section 2 as printed "
         "(with the rho sin(alpha-z) beta'^2 term), 'no_beta_dot_sq' = without it, "
         "'hard_inclined' / 'hard_horizontal' = the reduced equations (nu = 0)", choices=MODELS),
    Spec("zeta", float, 10.0, "pendulum mass / rim mass", 0.0, G, low_open=True),
    Spec("rho", float, 0.2, "wheel radius / pendulum length r/l", 0.0, 100.0, low_open=True),
    Spec("nu", float, 0.05, "rolling-resistance (friction) torque, dimensionless; "
         "the hard models ignore it (nu = 0)", 0.0, G),
    Spec("gamma", float, 1.0, "g/l in the chosen time unit (1 when time is in sqrt(l/g))",
         0.0, G, low_open=True),
    Spec("k1", float, 1.7, "PID gain on alpha", -G, G),
    Spec("k2", float, 0.2, "PID gain on alpha'", -G, G),
    Spec("k3", float, 0.02, "PID gain on the integral A", -G, G),
    Spec("allow_unstable_gains", bool, False, "accept gains whose linearised closed loop is "
         "unstable, for experiments (wip_core.control.stability, docs/model.md)"),
    Spec("dt", float, 0.1, "control period (dimensionless time)", 0.0, 100.0, low_open=True),
    Spec("h", float, 0.01, "RK4 step, at most dt (the step used is dt/ceil(dt/h))",
         0.0, 100.0, low_open=True),
    # 1.0: 25 times the largest torque of the default run (0.039), enough to catch 0.3 rad
    # (0.52); a diverging estimate then spins the wheel up at a bounded rate instead of blowing
    # the state up (test/test_torque_limit.py).
    Spec("torque_limit", float, 1.0, "|u| saturation of the PID output; 0 = no limit", 0.0, G),
    Spec("fall_limit", float, 1.2, "|alpha| [rad] beyond which the pendulum has fallen",
         0.0, math.pi, low_open=True),
    Spec("surface.kind", str, "constant", "surface inclination z(beta): 'constant' z0, "
         "'sinusoid' z0 + amplitude sin(wavenumber beta + phase), 'piecewise' values[k] "
         "between breaks[k-1] and breaks[k]", choices=SURFACES),
    Spec("surface.z0", float, 0.0, "constant inclination [rad]", -1.5, 1.5),
    Spec("surface.amplitude", float, 0.0, "sinusoid amplitude [rad]", -1.5, 1.5),
    Spec("surface.wavenumber", float, 1.0, "sinusoid wavenumber [1/rad of wheel turn]", -G, G),
    Spec("surface.phase", float, 0.0, "sinusoid phase [rad]", -G, G),
    Spec("surface.breaks", list, [], "piecewise: increasing wheel angles beta [rad]"),
    Spec("surface.values", list, [], "piecewise: len(breaks)+1 inclinations [rad]"),
    Spec("initial.A", float, 0.2385, "initial integral A (the paper's figures: ~A+)", -G, G),
    Spec("initial.alpha", float, 0.02, "initial pendulum angle [rad]", -math.pi, math.pi),
    Spec("initial.alpha_dot", float, 0.0, "initial alpha'", -G, G),
    Spec("initial.beta", float, 0.0, "initial wheel angle [rad]", -G, G),
    Spec("initial.beta_dot", float, 0.5, "initial beta'", -G, G),
    Spec("seed", int, 0, "random seed of the sensor noise", 0, 2**63 - 1),
    Spec("sensors.model", str, "paper_relative",
         "sensor noise model: 'ideal' (exact), 'paper_relative' (the paper's figure caption: "
         "uniform relative errors of bound sensors.error_bound on the measured alpha'' (a2), "
         "alpha' and beta' only), 'paper_relative_all' (the same draws on every channel: also "
         "b2 = x''/r and the counted angle), 'paper_additive' (uniform additive errors on "
         "every channel), 'datasheet' (MPU-6000 gyro, MMA7361L accelerometer with ADC, "
         "incremental encoder)", choices=SENSOR_MODELS),
    Spec("sensors.accel_definition", str, "paper",
         "what the accelerometer reports: 'paper' = (y''/l, x''/r) of the paper's section 3, "
         "'body' = specific force in the pendulum frame at sensors.mount_distance [g]",
         choices=ACCEL_DEFINITIONS),
    Spec("sensors.mount_distance", float, 0.5,
         "accelerometer distance from the axle along the pendulum, in units of l (1 = bob)",
         0.0, 2.0),
    Spec("sensors.error_bound", float, 0.003,
         "paper models: errors uniform in (-b, b), relative or additive "
         "(paper: 0.003, 0.02, 0.05)", 0.0, 1.0),
    Spec("sensors.gyro.full_scale_dps", float, 500.0,
         "datasheet gyro full-scale range [deg/s]: 250, 500, 1000 or 2000", 250.0, 2000.0),
    Spec("sensors.gyro.noise_density", float, 0.005,
         "datasheet gyro rate-noise density [deg/s/sqrt(Hz)] (MPU-6000: 0.005)", 0.0, 10.0),
    Spec("sensors.gyro.bandwidth_hz", float, 42.0,
         "datasheet gyro noise-equivalent bandwidth [Hz] (MPU-6000 DLPF_CFG=3: 42)", 0.0, 1e5,
         low_open=True),
    Spec("sensors.gyro.bias_dps", float, 0.0,
         "datasheet gyro zero-rate offset left after calibration [deg/s] (uncalibrated "
         "MPU-6000: up to +-20)", -100.0, 100.0),
    Spec("sensors.gyro.bits", int, 16, "datasheet gyro ADC word length", 4, 32),
    Spec("sensors.accel.range_g", float, 1.5,
         "datasheet accelerometer range [g]: 1.5 (800 mV/g) or 6 (206 mV/g)", 1.5, 6.0),
    Spec("sensors.accel.noise_density_ug", float, 350.0,
         "datasheet accelerometer noise density [ug/sqrt(Hz)] (MMA7361L: 350)", 0.0, 1e5),
    Spec("sensors.accel.bandwidth_hz", float, 400.0,
         "datasheet accelerometer noise-equivalent bandwidth [Hz] (MMA7361L XY: 400)",
         0.0, 1e5, low_open=True),
    Spec("sensors.accel.offset_g", float, 0.0,
         "datasheet accelerometer zero-g offset left after calibration [g]", -1.0, 1.0),
    Spec("sensors.accel.adc_bits", int, 12, "ADC word length reading the analog outputs", 4, 24),
    Spec("sensors.accel.adc_vref", float, 3.3,
         "ADC reference = accelerometer supply [V] (0 g at vref/2)", 2.2, 3.6),
    Spec("sensors.encoder.cpr", int, 4096,
         "datasheet encoder counts per wheel revolution (after quadrature)", 1, 2**31 - 1),
    Spec("sensors.encoder.slip_ratio", float, 0.0,
         "during slip intervals the counted rotation is (1 + slip_ratio) times the true one",
         -1.0, 100.0),
    Spec("sensors.encoder.slip_intervals", list, [],
         "times [t0, t1, t2, t3, ...]: the encoder slips on [t0, t1), [t2, t3), ..."),
    # --- sensor timing (docs/fusion.md): when each sensor is read and how it is stamped ---
    Spec("sensors.timing", str, "synchronous",
         "'synchronous' = every sensor read at once (at each control instant headless and in "
         "lockstep, at ros.sensor_rate_hz in realtime), the gyro and accelerometer in one "
         "wip/imu message (the paper's combined reading); 'drivers' = three drivers, each at "
         "its own sensors.<gyro|accel|encoder>.rate_hz and phase_s with its own stamp_offset_s "
         "and stamp_jitter_s, on wip/imu (gyro), wip/accel and wip/wheel/joint_states",
         choices=TIMINGS),
    *(spec for name, rate, what in (("gyro", 200.0, "gyro"), ("accel", 100.0, "accelerometer"),
                                    ("encoder", 50.0, "encoder"))
      for spec in driver_timing(name, rate, what)),
    # --- the observer's fusion front end (docs/fusion.md, wip_core.estimation.fusion) ---
    Spec("observer.fusion.max_age", float, 0.03, "inversion / small-angle: a gyro, "
         "accelerometer or encoder value older than this at the control instant [s] is stale "
         "(the estimate is invalid); UKF/EKF: an estimate with no measurement this recent is "
         "invalid", 0.0, 60.0, low_open=True),
    Spec("observer.fusion.max_wait", float, 0.002, "realtime: the estimate for a control "
         "instant is made once every live topic has a message stamped at or after it, or this "
         "long [s] after it, whichever comes first (the reorder window)", 0.0, 1.0),
    Spec("observer.fusion.restart_timeout", float, 0.5, "a topic whose stamps went back and "
         "stay behind for this long [s] is taken as a restarted driver: its stamps are re-based "
         "on their arrival times", 0.0, 3600.0, low_open=True),
    Spec("observer.fusion.stale_timeout", float, 0.25, "a sensor topic silent, or with no "
         "usable message, for this long [s] makes /diagnostics WARN", 0.0, 3600.0,
         low_open=True),
    Spec("observer.fusion.error_periods", int, 45, "/diagnostics is ERROR when no valid "
         "estimate was made for this many control periods (45: about 1 s at the default "
         "period; WARN comes first, after observer.fusion.stale_timeout)", 1, 10**6),
    Spec("observer.fusion.encoder_counts", int, 4, "an encoder rate computed from counted "
         "angles (a JointState without velocity) spans at least this many counts", 1, 10**6),
    Spec("observer.fusion.encoder_window", float, 0.1, "... or this long [s], whichever is "
         "reached first (a wheel at rest)", 0.0, 60.0, low_open=True),
    Spec("observer.method", str, "exact",
         "state estimate given to the controller: 'exact' (the true state, noise-free seam), "
         "'inversion' (the corrected trigonometric inversion of the readings), 'small_angle' "
         "(its corrected linearization; paper accelerometer only), 'ukf' (unscented Kalman "
         "filter over the stick-slip model), 'ekf' (extended Kalman filter, finite-difference "
         "Jacobians: the hard-surface baseline)", choices=OBSERVER_METHODS),
    Spec("observer.integral", str, "trapezoid",
         "the observer's A: 'trapezoid' = trapezoidal integral of the estimated alpha (the "
         "paper's figures), 'formula' = (u - k1 alpha - k2 alpha')/k3 at the previous sample "
         "plus one trapezoid step", choices=INTEGRALS),
    Spec("observer.stick_threshold", float, 0.0,
         "|encoder rate| <= this is read as a wheel at rest (the stick layer)", 0.0, G),
    Spec("observer.ukf.measure", str, "raw",
         "what corrects the UKF: 'raw' readings (gyro, accelerometer, encoder) or the "
         "'inversion' output (alpha, alpha', beta, u)", choices=("raw", "inversion")),
    Spec("observer.ukf.use_command", bool, True,
         "the UKF forecasts with the commanded torque when the loop tells it (command()); "
         "otherwise the torque is a random-walk state"),
    Spec("observer.ukf.accel_noise", float, 0.003,
         "UKF process noise: std of unmodelled alpha'' and beta'' [1/T^2]", 0.0, G, low_open=True),
    Spec("observer.ukf.torque_noise", float, 0.05,
         "UKF process noise: std of the torque change per control period (command unknown)",
         0.0, G, low_open=True),
    Spec("observer.ukf.initial_std", float, 0.01,
         "UKF prior std of alpha, alpha', beta, beta' around the initial.* values", 0.0, G,
         low_open=True),
    Spec("observer.ukf.merwe_alpha", float, 1.0,
         "spread of the Merwe scaled sigma points (beta = 2, kappa = 0)", 0.0, 1.0, low_open=True),
    # --- wheel slip detection (docs/slip.md): UKF and EKF only ---
    Spec("slip.detect", bool, True,
         "UKF/EKF: test the encoder innovation for wheel slip and, while flagged, leave the "
         "encoder out of the correction"),
    Spec("slip.false_alarm_rate", float, 1e-3,
         "probability that a no-slip sample raises a slip alarm (chi-square quantile of the "
         "encoder's normalized innovation squared)", 0.0, 0.5, low_open=True),
    Spec("slip.window", int, 1,
         "samples whose encoder NIS the test sums (1 = per-sample test)", 1, 1000),
    Spec("slip.hold", int, 2,
         "samples the encoder stays distrusted after the last alarm", 0, 100000),
    Spec("slip.max_flagged", int, 50,
         "after this many consecutive flagged samples the filter re-locks on the encoder "
         "(resync); 0 = never", 0, 10**9),
    Spec("observer.ekf.fd_step", float, 1e-6,
         "EKF: relative central-difference step of the Jacobians (step = fd_step (1 + |x_i|))",
         0.0, 1.0, low_open=True),
    Spec("wheel_radius", float, 0.1, "r [m], for SI topics (l = r/rho)", 0.0, 100.0,
         low_open=True),
    Spec("g", float, 9.80665, "gravity [m/s^2], for SI topics", 0.0, 1000.0, low_open=True),
]}


# -- quantities derived from the parameters, defined once ------------------------------------
def time_unit_s(wheel_radius: float, rho: float, gamma: float, g: float) -> float:
    """Return the model's time unit T in seconds: sqrt(l / (gamma g)), l = wheel_radius / rho."""
    return math.sqrt(wheel_radius / rho / (gamma * g))


def substeps(span: float, h: float) -> int:
    """Return the RK4 steps of at most h that cover span (the step used is span / steps)."""
    return max(1, math.ceil(span / h - 1e-9))


def is_hard(model: str) -> bool:
    """Return whether model is one of the hard-ground (frictionless) reduced models."""
    return model in HARD_MODELS


def defaults(specs: dict | None = None) -> dict[str, Any]:
    return {n: (list(s.default) if s.type is list else s.default)
            for n, s in (SPECS if specs is None else specs).items()}


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def read_yaml(path: str, option: str):
    """Return the YAML document in path.

    A file that cannot be read or parsed is a ParameterError of option naming the file and, for
    bad YAML, the problem and where (one line).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            return yaml.safe_load(fh)
    except OSError as e:
        raise ParameterError(option, path, f"a readable file ({e.strerror})") from e
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where else ""
        raise ParameterError(option, path, "valid YAML (a '/**: ros__parameters:' mapping); "
                             f"{getattr(e, 'problem', e)}{at}") from e


def load_yaml(path: str) -> dict[str, Any]:
    """Flattened ros__parameters of a parameter file: the '/**' section, then each node's."""
    doc = read_yaml(path, "--config") or {}
    if not isinstance(doc, dict):
        raise ParameterError(path, type(doc).__name__, "a ros__parameters mapping")
    merged: dict[str, Any] = {}
    sections = sorted(doc.items(), key=lambda kv: kv[0] != "/**")
    for node, body in sections:
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ParameterError(f"{path}:{node}", body, "a mapping with 'ros__parameters'")
        merged.update(flatten(body["ros__parameters"] or {}))
    return merged


def parse_override(text: str) -> tuple[str, Any]:
    """'name=value' from the command line, value parsed as YAML (numbers, lists, true)."""
    if "=" not in text:
        raise ParameterError(text, text, "name=value")
    name, raw = text.split("=", 1)
    return name.strip(), yaml.safe_load(raw)


FOREIGN = ("ros.",)    # the ROS layer's names (wip_ros.ros_params): passed over here


def validate(values: dict[str, Any], strict: bool = True, specs: dict | None = None,
             foreign: tuple = FOREIGN) -> dict[str, Any]:
    """Complete values with defaults, check each and their relations; raise on the first error.

    strict: unknown names are an error (a typo must not be silently ignored), except those
    under a foreign prefix (another layer's, checked there). specs: the table (SPECS).
    """
    specs = SPECS if specs is None else specs
    out = defaults(specs)
    for name, v in values.items():
        spec = specs.get(name)
        if spec is None:
            if strict and not name.startswith(foreign):
                raise UnknownParameter(name, v, specs)
            continue
        out[name] = spec.check(v)
    if out["h"] > out["dt"]:
        raise ParameterError("h", out["h"], f"0 < h <= dt = {out['dt']}")
    if out["surface.kind"] == "piecewise":
        b, z = out["surface.breaks"], out["surface.values"]
        if len(z) != len(b) + 1:
            raise ParameterError("surface.values", z,
                                 f"len(surface.breaks)+1 = {len(b) + 1} values")
        if any(b2 <= b1 for b1, b2 in zip(b, b[1:])):
            raise ParameterError("surface.breaks", b, "strictly increasing values")
        if any(abs(v) > 1.5 for v in z):
            raise ParameterError("surface.values", z, "inclinations in [-1.5, 1.5] rad")
    if out["model"] in HARD_MODELS and out["surface.kind"] != "constant":
        raise ParameterError("surface.kind", out["surface.kind"],
                             f"'constant' for model '{out['model']}'")
    if out["model"] == "hard_horizontal" and out["surface.z0"] != 0.0:
        raise ParameterError("surface.z0", out["surface.z0"], "0 for model 'hard_horizontal'")
    for name in ("gyro", "accel", "encoder"):
        # Larger jitter could reorder a driver's own stamps.
        half = 0.5 / out[f"sensors.{name}.rate_hz"]
        if out[f"sensors.{name}.stamp_jitter_s"] >= half:
            raise ParameterError(f"sensors.{name}.stamp_jitter_s",
                                 out[f"sensors.{name}.stamp_jitter_s"],
                                 f"below half a sample interval ({half:g} s)")
    return out


def load(path: str | None = None, overrides: list[str] | tuple = (), strict: bool = True,
         specs: dict | None = None, foreign: tuple = FOREIGN) -> dict[str, Any]:
    values = load_yaml(path) if path else {}
    for text in overrides:
        name, v = parse_override(text)
        values[name] = v
    return validate(values, strict, specs, foreign)


# -- groups and typed access -------------------------------------------------------------------
_MODEL = ("model", "zeta", "rho", "nu", "gamma", "fall_limit", "wheel_radius", "g")
_CONTROL = ("k1", "k2", "k3", "allow_unstable_gains", "dt", "h", "torque_limit")


def group_of(name: str) -> str:
    """Return the group of a parameter name: what a node declares together.

    model (the equations, the surface, the SI scales), control (the PID and its period),
    initial, sensors (with the noise seed), observer (with slip detection), or a foreign
    layer's first name part (ros).
    """
    head = name.split(".", 1)[0]
    if name in _MODEL or head == "surface":
        return "model"
    if name in _CONTROL:
        return "control"
    if name == "seed":
        return "sensors"
    if head == "slip":
        return "observer"
    return head


GROUPS: dict[str, tuple] = {}
for _n in SPECS:
    GROUPS.setdefault(group_of(_n), ())
    GROUPS[group_of(_n)] += (_n,)


class _Group:
    """What every generated group class has: dotted-name lookup and the flat dict back."""

    def __getitem__(self, dotted: str):
        v = self
        for part in dotted.split("."):
            if not isinstance(v, _Group):
                raise KeyError(dotted)
            try:
                v = getattr(v, part)
            except AttributeError:
                raise KeyError(dotted) from None
        if isinstance(v, _Group):
            raise KeyError(dotted)
        return v

    def get(self, dotted: str, default: Any = None) -> Any:
        """Return the value of a dotted name, or default where this set does not hold it."""
        try:
            return self[dotted]
        except KeyError:
            return default

    def flat(self, prefix: str = "") -> dict[str, Any]:
        out = {}
        for k, v in vars(self).items():
            if k in _DERIVED:
                continue
            if isinstance(v, _Group):
                out.update(v.flat(f"{prefix}{k}."))
            else:
                out[prefix + k] = list(v) if isinstance(v, tuple) else v
        return out


class Config(_Group):
    """A set of parameters as nested typed groups (built by typed or config).

    The derived quantities T, substeps and hard are computed once, at first use, from the
    groups that hold them.
    """

    @cached_property
    def T(self) -> float:                       # noqa: N802 (the paper's symbol)
        return time_unit_s(self.wheel_radius, self.rho, self.gamma, self.g)

    @cached_property
    def substeps(self) -> int:
        return substeps(self.dt, self.h)

    @cached_property
    def hard(self) -> bool:
        return is_hard(self.model)

    def __reduce__(self):
        # The classes are made at run time (make_dataclass): a copy is typed anew on the other
        # side (a dask worker's chunk).
        return config, (self.flat(),)

    def updated(self, changes: dict[str, Any], specs: dict | None = None) -> "Config":
        """Return a copy with changes (dotted names), each checked against its Spec."""
        specs = SPECS if specs is None else specs
        values = self.flat()
        for name, v in changes.items():
            values[name] = specs[name].check(v) if name in specs else v
        return typed(values, specs)


_DERIVED = ("T", "substeps", "hard")
_CLASSES: dict[tuple, type] = {}


def _tree(names) -> dict:
    tree: dict = {}
    for n in names:
        *path, leaf = n.split(".")
        d = tree
        for part in path:
            d = d.setdefault(part, {})
        d[leaf] = n
    return tree


def _build(cls_name: str, tree: dict, values: dict, specs: dict, root: bool):
    key = (cls_name, tuple(sorted(_leaves(tree))))
    cls = _CLASSES.get(key)
    if cls is None:
        fields = [(k, specs[v].type if isinstance(v, str) and v in specs else object)
                  for k, v in tree.items()]
        cls = make_dataclass(cls_name, fields, bases=(Config if root else _Group,), frozen=True)
        _CLASSES[key] = cls
    args = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            args[k] = _build(cls_name + k.title().replace("_", ""), v, values, specs, False)
        else:
            x = values[v]
            args[k] = tuple(x) if isinstance(x, list) else x    # frozen all the way down
    return cls(**args)


def _leaves(tree: dict):
    for v in tree.values():
        if isinstance(v, dict):
            yield from _leaves(v)
        else:
            yield v


def typed(values: dict[str, Any], specs: dict | None = None, name: str = "Params"):
    """Return validated values (dotted names) as nested frozen dataclasses.

    Only the names given are there (a node's declared groups): cfg.sensors.gyro.rate_hz,
    cfg.k1, and cfg["observer.ukf.accel_noise"] for the dotted name; lists become tuples.
    cfg.flat() gives the dict back. The derived T (time unit [s]), substeps (RK4 steps per
    control period) and hard (a reduced model) are computed at first use, once.
    """
    specs = SPECS if specs is None else specs
    return _build(name, _tree(values), values, specs, True)


def config(values) -> Config:
    """Return values as a Config: itself if it is one, else typed(values).

    The core's constructors and functions take a Config (a node's or a tool's, built once);
    a flat mapping of validated values (params.load, a test's dict) is typed here, on entry.
    """
    return values if isinstance(values, Config) else typed(values)
