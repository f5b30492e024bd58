"""Sensor models: what each channel reports, and that the noise each model draws has the bias
and variance it declares (within 5 standard errors of the sample mean: a false alarm has
probability < 1e-6 per check; the seeds are fixed, so the outcome is reproducible)."""
import math

import numpy as np
import pytest

from wip_core import params
from wip_core.dynamics.model import TrueSample

from wip_core.sensing.sensors import CHANNELS, make_sensors
from conftest import CONFIG

N = 20000
Z = 5.0            # bound in standard errors


def load_params(*overrides):
    return params.load(CONFIG, list(overrides))


def random_samples(n, seed=7, dt=0.1, rate_scale=1.0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        a = rng.uniform(-0.3, 0.3, size=7)
        out.append(TrueSample(k * dt, 0.0, a[0], rate_scale * a[1], 50 * a[2], a[3], a[4], a[5],
                              a[6], 1, 0.0))
    return out


def channel_values(r):
    return (r.gyro, r.accel[0], r.accel[1], r.encoder_angle, r.encoder_velocity,
            *r.specific_force)


def errors(p, samples):
    """Per-channel (reading - exact reading) and the declared variance of each reading."""
    noisy = make_sensors(p)
    exact = make_sensors(params.validate({**p, "sensors.model": "ideal"}))
    e, var = [], []
    for s in samples:
        r, x = noisy.read(s), exact.read(s)
        v = noisy.variances(r)
        e.append(np.subtract(channel_values(r), channel_values(x)))
        var.append([v[c] for c in CHANNELS])
    return np.array(e), np.array(var)


def assert_declared(e, var):
    """mean(e/sd) within Z/sqrt(n) of 0; mean((e/sd)^2) within Z standard errors of 1."""
    z = e / np.sqrt(var)
    n = len(z)
    assert abs(z.mean()) < Z / math.sqrt(n), f"bias {z.mean():.4f} sd units"
    z2 = z * z
    assert abs(z2.mean() - 1.0) < Z * z2.std() / math.sqrt(n), f"variance ratio {z2.mean():.4f}"


@pytest.mark.parametrize("definition", ["paper", "body"])
@pytest.mark.parametrize("model, bound", [("paper_relative", 0.02), ("paper_relative_all", 0.02),
                                          ("paper_additive", 0.05)])
def test_paper_noise_models_have_the_declared_bias_and_variance(model, bound, definition):
    p = load_params(f"sensors.model={model}", f"sensors.error_bound={bound}",
                    f"sensors.accel_definition={definition}")
    e, var = errors(p, random_samples(N))
    exact = set()
    for k, ch in enumerate(CHANNELS):
        if np.all(var[:, k] == 0.0):
            exact.add(ch)              # a channel the model leaves alone: declared and exact
            assert np.all(e[:, k] == 0.0), ch
        else:
            assert_declared(e[:, k], var[:, k])
    # the caption's model leaves b2 = x''/r (paper definition) and the counted angle exact
    want = {"encoder_angle"} | ({"accel_1"} if definition == "paper" else set())
    assert exact == (want if model == "paper_relative" else set())
    if model == "paper_additive":
        # uniform in (-b, b): the extremes approach the bound and never pass it
        assert np.all(np.abs(e) < bound) and np.abs(e).max() > 0.99 * bound


@pytest.mark.parametrize("definition", ["paper", "body"])
def test_datasheet_gyro_and_accelerometer_match_their_declared_variance(definition):
    p = load_params("sensors.model=datasheet", f"sensors.accel_definition={definition}")
    e, var = errors(p, random_samples(N))
    for k in (0, 1, 2):               # gyro, accel_0, accel_1
        assert_declared(e[:, k], var[:, k])
    # the encoder angle: rounding to counts, uniform within half a count
    lsb = 2 * math.pi / p["sensors.encoder.cpr"]
    assert np.all(np.abs(e[:, 3]) <= lsb / 2 + 1e-12)
    assert_declared(e[:, 3], var[:, 3])


def test_datasheet_figures_from_the_datasheets():
    p = load_params("sensors.model=datasheet")
    v = make_sensors(p).variances()
    T = params.config(p).T
    # MPU-6000: 0.005 deg/s/sqrt(Hz) over 42 Hz and a 16-bit word over +-500 deg/s
    g_sd = math.sqrt(0.005 ** 2 * 42 + (1000 / 65536) ** 2 / 12)
    assert math.sqrt(v["gyro"]) == pytest.approx(math.radians(g_sd) * T, rel=1e-12)
    # MMA7361L: 350 ug/sqrt(Hz) over 400 Hz, 800 mV/g, 12-bit ADC of 3.3 V; paper axes y''/l, x''/r
    a_sd = math.sqrt((350e-6) ** 2 * 400 + (3.3 / 4096 / 0.8) ** 2 / 12)
    assert math.sqrt(v["accel_0"]) == pytest.approx(a_sd * p["gamma"], rel=1e-12)
    assert math.sqrt(v["accel_1"]) == pytest.approx(a_sd * p["gamma"] / p["rho"], rel=1e-12)
    assert v["encoder_angle"] == pytest.approx((2 * math.pi / 4096) ** 2 / 12)


def test_gyro_offset_shows_up_as_the_bias():
    p = load_params("sensors.model=datasheet", "sensors.gyro.bias_dps=2.0")
    e, var = errors(p, random_samples(4000))
    bias = math.radians(2.0) * params.config(p).T
    sd = math.sqrt(var[0, 0])
    assert abs(e[:, 0].mean() - bias) < Z * sd / math.sqrt(len(e))


def test_datasheet_readings_are_quantized():
    p = load_params("sensors.model=datasheet", "sensors.accel_definition=body")
    sens = make_sensors(p)
    T = params.config(p).T
    for s in random_samples(500):
        r = sens.read(s)
        code = math.degrees(r.gyro / T) / sens.g_lsb
        assert abs(code - round(code)) < 1e-6
        for a in r.accel:
            vcode = (sens.v0 + sens.a_sens * a) / sens.v_lsb
            assert abs(vcode - round(vcode)) < 1e-6
        q = r.encoder_angle / sens.enc_lsb
        assert abs(q - round(q)) < 1e-9


def sample(alpha_dot=0.0, alpha=0.0, add=0.0, bdd=0.0, beta=0.0, beta_dot=0.0, t=0.0):
    return TrueSample(t, 0.0, alpha, alpha_dot, beta, beta_dot, add, bdd, 0.0, 1, 0.0)


def test_gyro_saturates_at_full_scale_with_a_flag():
    p = load_params("sensors.model=datasheet", "sensors.gyro.noise_density=0.0")
    sens = make_sensors(p)
    T = params.config(p).T
    fs = math.radians(500.0) * T                # full scale in rad per time unit
    top = (2 ** 15 - 1) * sens.g_lsb
    r = sens.read(sample(alpha_dot=1.2 * fs))
    assert "gyro" in r.saturated and math.degrees(r.gyro / T) == pytest.approx(top)
    r = sens.read(sample(alpha_dot=-1.2 * fs, t=0.1))
    assert "gyro" in r.saturated and math.degrees(r.gyro / T) == pytest.approx(
        -2 ** 15 * sens.g_lsb)
    r = sens.read(sample(alpha_dot=0.99 * fs, t=0.2))
    assert not r.saturated and abs(r.gyro - 0.99 * fs) <= math.radians(sens.g_lsb) * T / 2 + 1e-15


@pytest.mark.parametrize("rng_g", [1.5, 6.0])
def test_accelerometer_clips_at_its_range_with_a_flag(rng_g):
    p = load_params("sensors.model=datasheet", "sensors.accel_definition=body",
                    "sensors.accel.noise_density_ug=0.0", f"sensors.accel.range_g={rng_g}")
    sens = make_sensors(p)
    lsb_g = sens.v_lsb / sens.a_sens
    # body frame, mount 0.5 l: normal component = 0.5 alpha'' (g units at gamma = 1)
    r = sens.read(sample(add=2 * (rng_g + 1.0)))
    assert "accel_1" in r.saturated and abs(r.accel[1] - rng_g) <= lsb_g
    r = sens.read(sample(add=-2 * (rng_g + 1.0), t=0.1))
    assert "accel_1" in r.saturated and abs(r.accel[1] + rng_g) <= lsb_g
    r = sens.read(sample(add=2 * (rng_g - 0.1), t=0.2))
    assert not r.saturated and abs(r.accel[1] - (rng_g - 0.1)) <= lsb_g / 2 + 1e-12


def test_body_accelerometer_at_rest_reads_gravity_in_the_body_frame():
    p = load_params("sensors.model=ideal", "sensors.accel_definition=body")
    sens = make_sensors(p)
    for a in (0.0, 0.3, -0.5):
        r = sens.read(sample(alpha=a))
        assert r.accel == pytest.approx((math.cos(a), -math.sin(a)), abs=1e-15)


def test_encoder_differences_counts_and_slips_where_told():
    p = load_params("sensors.model=datasheet", "sensors.encoder.slip_ratio=0.5",
                    "sensors.encoder.slip_intervals=[1.0, 2.0]")
    sens = make_sensors(p)
    lsb = sens.enc_lsb
    rate, dt = 0.3, 0.1
    counted = []
    for k in range(40):
        t = k * dt
        r = sens.read(sample(beta=rate * t, beta_dot=rate, t=t))
        counted.append(r.encoder_angle)
        if k == 0:
            assert math.isnan(r.encoder_velocity)        # nothing to difference yet
        else:
            assert r.encoder_velocity == pytest.approx((counted[-1] - counted[-2]) / dt, abs=1e-12)
    c = np.array(counted)
    t = np.arange(40) * dt
    slipping = (t >= 1.0) & (t < 2.0)
    # the increment up to a sample taken while slipping counts 1.5 times the true rotation
    want = np.cumsum(np.r_[0.0, rate * dt * np.where(slipping[1:], 1.5, 1.0)])
    assert np.all(np.abs(c - want) <= lsb / 2 + 1e-12)
    assert slipping.sum() == 10
    # the slip leaves a lasting offset between counted and true rotation
    assert c[-1] - rate * t[-1] == pytest.approx(0.5 * rate * 1.0, abs=lsb)


def test_same_seed_same_readings_and_reset_restarts():
    p = load_params("sensors.model=datasheet", "seed=11")
    samples = random_samples(50)
    a = [make_sensors(p).read(s) for s in samples[:1]]
    s1 = make_sensors(p)
    r1 = [s1.read(s) for s in samples]
    s1.reset()
    r2 = [s1.read(s) for s in samples]
    r3 = [make_sensors(params.validate({**p, "seed": 12})).read(s) for s in samples]
    assert r1 == r2 and r1[0] == a[0]
    assert r1 != r3


def test_ideal_sensors_declare_zero_variance():
    v = make_sensors(load_params("sensors.model=ideal")).variances()
    assert set(v) == set(CHANNELS) and all(x == 0.0 for x in v.values())


@pytest.mark.parametrize("override, name", [
    ("sensors.gyro.full_scale_dps=300", "sensors.gyro.full_scale_dps"),
    ("sensors.accel.range_g=3", "sensors.accel.range_g"),
    ("sensors.encoder.slip_intervals=[1.0]", "sensors.encoder.slip_intervals"),
    ("sensors.encoder.slip_intervals=[2.0, 1.0]", "sensors.encoder.slip_intervals"),
])
def test_bad_sensor_parameters_name_themselves(override, name):
    with pytest.raises(params.ParameterError) as e:
        make_sensors(load_params("sensors.model=datasheet", override))
    assert e.value.name == name


def test_bad_sensor_parameters_are_refused_by_wip_simulate(tmp_path):
    import subprocess
    import sys
    import os
    exe = os.path.join(os.path.dirname(sys.executable), "wip-simulate")
    r = subprocess.run([exe, "--config", CONFIG, "--set", "sensors.model=datasheet", "--set",
                        "sensors.gyro.full_scale_dps=300", "--out", str(tmp_path / "x.csv")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "sensors.gyro.full_scale_dps" in r.stderr


def test_a_diverged_state_gives_a_nan_reading_not_an_exception():
    sens = make_sensors(load_params("sensors.model=datasheet"))
    r = sens.read(sample(alpha_dot=math.nan, beta=math.nan))
    assert math.isnan(r.gyro) and math.isnan(r.encoder_angle)


@pytest.mark.parametrize("model", ["ideal", "datasheet", "paper_relative"])
def test_the_specific_force_is_what_an_imu_reads_whatever_the_definition(model):
    """With the paper's accelerometer definition the reading still carries the body-frame
    specific force at the mount point (what wip/imu publishes): exactly the 'body' reading
    for ideal sensors, within the declared error otherwise."""
    paper = make_sensors(load_params(f"sensors.model={model}", "sensors.accel_definition=paper"))
    body = make_sensors(load_params("sensors.model=ideal", "sensors.accel_definition=body"))
    z = []
    for s in random_samples(2000):
        r, b = paper.read(s), body.read(s)
        assert r.accel != b.accel or model != "ideal"
        v = paper.variances(r)
        for k in range(2):
            if model == "ideal":
                assert r.specific_force[k] == b.accel[k]
            else:
                z.append((r.specific_force[k] - b.accel[k]) / math.sqrt(v[f"specific_force_{k}"]))
    if z:
        z = np.array(z)
        assert abs(z.mean()) < 0.15 and 0.5 < np.mean(z * z) < 1.5


@pytest.mark.parametrize("model", ["datasheet", "paper_additive", "paper_relative"])
def test_each_driver_draws_from_its_own_stream(model):
    """drivers timing: the accelerometer's noise does not depend on how often the gyro was
    read in between; a driver's read leaves the other channels NaN."""
    p = load_params(f"sensors.model={model}")
    a, b = make_sensors(p), make_sensors(p)
    for i, s in enumerate(random_samples(300)):
        for _ in range(i % 4):
            g = b.read(s, "gyro")
            assert math.isfinite(g.gyro) and math.isnan(g.accel[0]) and math.isnan(g.encoder_angle)
        ra, rb = a.read(s, "accel"), b.read(s, "accel")
        assert ra.accel == rb.accel and math.isnan(ra.gyro) and math.isnan(ra.encoder_angle)


READING_COLUMNS = ("gyro", "accel_0", "accel_1", "encoder_angle", "encoder_velocity")


def loop_columns(*sets, duration=60.0):
    """closed_loop's rows as named columns (exact observer: the sensors do not steer the loop)."""
    from wip_core.harness import loop
    rows = np.array(loop.closed_loop(load_params("observer.method=exact", *sets), duration).rows)
    return {c: rows[:, k] for k, c in enumerate(loop.COLUMNS)}


@pytest.mark.parametrize("seed", [0, 5])
def test_paper_relative_perturbs_exactly_the_captions_channels(seed):
    """The paper's caption perturbs the measured alpha'', alpha' and beta' only.

    Same seed, exact observer: an ideal and a paper_relative run differ in exactly the gyro,
    a2 = accel_0 (its motion part a2 - gamma) and the encoder rate, each by a relative error
    in (-b, b); b2 = x''/r (accel_1) and the counted angle stay exact. paper_relative_all
    perturbs every channel, with the same draws on the caption's channels (bit for bit).
    """
    b = 0.02
    common = (f"seed={seed}", f"sensors.error_bound={b}", "sensors.accel_definition=paper")
    ideal = loop_columns("sensors.model=ideal", *common)
    cap = loop_columns("sensors.model=paper_relative", *common)
    every = loop_columns("sensors.model=paper_relative_all", *common)
    gamma = load_params()["gamma"]
    for c in ideal:
        if c not in READING_COLUMNS:        # the trajectory and the estimates: identical
            np.testing.assert_array_equal(cap[c], ideal[c], err_msg=c)
            np.testing.assert_array_equal(every[c], ideal[c], err_msg=c)
    for c in ("accel_1", "encoder_angle"):  # not in the caption: exact
        np.testing.assert_array_equal(cap[c], ideal[c], err_msg=c)
        nz = ideal[c] != 0.0                # (beta = 0 at t = 0: no relative error there)
        assert nz.sum() > 0.9 * nz.size and np.all(every[c][nz] != ideal[c][nz]), c
    for c in ("gyro", "accel_0", "encoder_velocity"):
        x = ideal[c] - (gamma if c == "accel_0" else 0.0)       # the value the error scales
        y = cap[c] - (gamma if c == "accel_0" else 0.0)
        nz = x != 0.0
        assert nz.sum() > 0.9 * x.size, c
        np.testing.assert_array_equal(y[~nz], x[~nz], err_msg=c)    # relative: 0 stays 0
        rel = y[nz] / x[nz] - 1.0
        assert np.all(rel != 0.0) and np.all(np.abs(rel) < b * (1 + 1e-9)), c
        assert np.abs(rel).max() > 0.9 * b, c
        np.testing.assert_array_equal(every[c], cap[c], err_msg=c)  # the same draws


def test_relative_models_share_their_draws_with_driver_timing():
    """drivers timing: each driver's stream draws the same errors for both relative models."""
    a = make_sensors(load_params("sensors.model=paper_relative", "sensors.error_bound=0.05"))
    b = make_sensors(load_params("sensors.model=paper_relative_all", "sensors.error_bound=0.05"))
    exact = make_sensors(load_params("sensors.model=ideal"))
    for s in random_samples(200):
        for sensor in ("gyro", "accel", "encoder"):
            ra, rb, rx = a.read(s, sensor), b.read(s, sensor), exact.read(s, sensor)
            if sensor == "gyro":
                assert ra.gyro == rb.gyro != rx.gyro
            elif sensor == "accel":
                assert ra.accel[0] == rb.accel[0] and ra.accel[1] == rx.accel[1] != rb.accel[1]
            else:
                assert ra.encoder_velocity == rb.encoder_velocity != rx.encoder_velocity
                assert ra.encoder_angle == rx.encoder_angle != rb.encoder_angle
