"""The fusion front end without DDS: any rates and phases, late messages, a silent sensor, a
driver restart, the encoder rate from counts, the control clock, the lockstep gate."""
import math

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from wip_core.harness import loop
from wip_core import params
from wip_core.estimation import Estimate, Fused, Why
from wip_core.estimation.fusion import (ERROR, OK, WARN, ControlClock, FusionFrontEnd,
                                        Measurement, measurements)

from wip_core.sensing.sensors import make_sensors
from wip_core.sensing.timing import Schedule

from conftest import CONFIG

IMU, ACC, WHEEL = "wip/imu", "wip/accel", "wip/wheel/joint_states"


def load_params(*over):
    return params.load(CONFIG, list(over))


class Aligned:
    """Records what an instant-inverting observer is given."""

    needs_truth = False
    takes_command = False
    sequential = False
    slip = None

    def __init__(self):
        self.readings = []

    def update(self, r):
        self.readings.append(r)
        return Estimate(r.gyro, r.gyro, 0.0, 0.0, True)

    def command(self, u):
        pass

    def reset(self):
        pass

    def reject(self, r, reason):
        self.readings.append(None)
        return Estimate(math.nan, math.nan, math.nan, None, False, reason=reason.text,
                        status=reason.why)


class Kalman(Aligned):
    """Records the calls a sequential (Kalman) observer gets, in order."""

    takes_command = True
    sequential = True       # the front end fuses each sample at its stamp

    def __init__(self):
        super().__init__()
        self.log = []
        self.t_filter = None

    u_cmd = None

    def predict_to(self, t, spread=0.0):
        if self.t_filter is None or t > self.t_filter:
            self.t_filter = t
            self.log.append(("predict", t) if not spread else ("predict", t, spread))

    def command(self, u, spread=0.0):
        self.log.append(("command", u) if not spread else ("command", u, spread))
        self.u_cmd = u

    def fuse(self, r):
        self.predict_to(r.t)
        got = tuple(n for n, v in (("gyro", r.gyro), ("accel", r.accel[0]),
                                   ("encoder", r.encoder_angle)) if math.isfinite(v))
        self.log.append(("fuse", r.t, got))
        return Fused()

    def estimate_at(self, t, fused):
        self.predict_to(t)
        self.log.append(("estimate", t))
        return Estimate(0.0, 0.0, 0.0, 0.0, True)


def kalman_front_end(*over):
    return FusionFrontEnd(load_params("observer.method=ukf", *over), Kalman())


# -- instant-inverting methods: the newest values, each within its age ---------------------------
@settings(max_examples=40, deadline=None)
@example(rates=(23.0, 23.0, 698.77), phases=(0.0, 0.0, 0.2266), latency=0.0)
@given(rates=st.tuples(*[st.floats(20.0, 1000.0)] * 3),
       phases=st.tuples(*[st.floats(0.0, 1.0)] * 3),
       latency=st.floats(0.0, 0.0015))
def test_aligned_values_are_the_newest_stamped_up_to_the_instant(rates, phases, latency):
    """Three drivers at any rates and phases (values = their own stamps, the wheel turning at
    rate 1): at each instant the observer gets the newest gyro, accelerometer and encoder
    values stamped up to it, the angle carried to the instant, or 'stale' when one is older
    than max_age."""
    p = load_params("observer.method=inversion")
    T = params.config(p).T
    obs = Aligned()
    fe = FusionFrontEnd(p, obs)
    dt = p["dt"]
    msgs = []
    for topic, rate, ph in zip((IMU, ACC, WHEEL), rates, phases):
        step = 1.0 / (rate * T)
        n = np.arange(int(12 * dt / step) + 2)
        for s in ph * step + n * step:
            if topic == IMU:
                m = Measurement(topic, s, gyro=s)
            elif topic == ACC:
                m = Measurement(topic, s, accel=(s, -s))
            else:
                m = Measurement(topic, s, angle=s, rate=1.0)
            msgs.append((s + latency / T, m))
    msgs.sort(key=lambda x: x[0])
    age = p["observer.fusion.max_age"] / T
    i = 0
    for k in range(1, 10):
        t_k = k * dt
        while i < len(msgs) and msgs[i][0] <= t_k:
            fe.add(msgs[i][1], msgs[i][0])
            i += 1
        est = fe.estimate(t_k)
        newest = {}
        for arr, m in msgs:
            if arr <= t_k and m.stamp <= t_k:
                newest[m.topic] = m.stamp
        if any(t_k - newest.get(tp, -1e9) > age for tp in (IMU, ACC, WHEEL)):
            assert not est.valid and est.status is Why.STALE and est.reason.startswith("stale")
            continue
        r = obs.readings[-1]
        assert r.t == t_k and r.gyro == newest[IMU] and r.accel == (newest[ACC], -newest[ACC])
        # A stamp within the front end's tolerance of the instant is taken as at it (ns
        # rounding of a synchronous reading), not carried: the angle is then off by that much.
        assert r.encoder_angle == pytest.approx(t_k, abs=fe.tol + 1e-12)
        assert r.encoder_velocity == 1.0


def test_a_synchronous_reading_reaches_the_observer_unchanged(paper):
    """Stamps at the instant (within ns rounding) are at it: the Reading the inversion gets is
    the plant's, bit for bit, as in the headless loop before the front end existed."""
    p = params.validate({**paper, "observer.method": "inversion"})
    obs = Aligned()
    fe = FusionFrontEnd(p, obs)
    r = make_sensors(p)
    from wip_core.dynamics.model import Plant
    s = Plant(p).sample()
    x = r.read(s)
    for m in measurements(x, None, s.t + 1e-12):
        fe.add(m, s.t)
    fe.estimate(s.t)
    got = obs.readings[-1]
    assert (got.gyro, got.accel, got.encoder_angle, got.encoder_velocity) == (
        x.gyro, x.accel, x.encoder_angle, x.encoder_velocity)


# -- Kalman methods: each measurement at its own stamp --------------------------------------------
def test_kalman_fuses_in_stamp_order_whatever_the_arrival_order():
    """A 50 Hz encoder message arriving after newer IMU messages is normal: at the instant all
    are fused in stamp order, each after a forecast to its stamp, sharing stamps in one
    correction; a message older than one already fused is late (dropped, counted)."""
    fe = kalman_front_end()
    obs = fe.obs
    arrivals = [Measurement(IMU, 0.010, gyro=1.0), Measurement(IMU, 0.030, gyro=1.0),
                Measurement(WHEEL, 0.015, angle=0.0), Measurement(ACC, 0.030, accel=(1.0, 0.0)),
                Measurement(IMU, 0.12, gyro=1.0)]          # after the instant: waits
    for m in arrivals:
        assert fe.add(m, 0.05) == ""
    fe.estimate(0.1)
    assert obs.log == [("predict", 0.010), ("fuse", 0.010, ("gyro",)),
                       ("predict", 0.015), ("fuse", 0.015, ("encoder",)),
                       ("predict", 0.030), ("fuse", 0.030, ("gyro", "accel")),
                       ("predict", 0.1), ("estimate", 0.1)]
    assert fe.add(Measurement(WHEEL, 0.02, angle=0.0), 0.11) == "late"
    assert fe.topics[WHEEL].late == 1
    st = fe.status(0.11)[2]
    assert st[f"{IMU}.used"] == 2 and st[f"{WHEEL}.late"] == 1


def test_the_command_switches_in_after_the_first_sample_to_arrive_after_it():
    """Arrived at 0.105 (realtime): the sample stamped 0.104 arrived after the command, at
    0.106, so the robot took it under the old torque (it sent it after the command came, or
    it was on its way) and the torque switches after it; the sample stamped 0.11 was sent
    after 0.105, so the robot had switched by then. Over the forecasts from the sample before
    0.104 to 0.11 the torque is uncertain by its step (0.2). A lockstep command at the
    filter's own instant switches there, exact."""
    fe = kalman_front_end()
    obs = fe.obs
    fe.add(Measurement(IMU, 0.05, gyro=1.0), 0.05)
    fe.estimate(0.1)
    fe.command(0.5, 0.1)                       # at the filter's time: at once, exact
    assert obs.log[-1] == ("command", 0.5)
    fe.add(Measurement(IMU, 0.102, gyro=1.0), 0.104)
    fe.command(0.3, 0.105)
    fe.add(Measurement(IMU, 0.104, gyro=1.0), 0.106)
    fe.add(Measurement(IMU, 0.11, gyro=1.0), 0.111)
    obs.log.clear()
    fe.estimate(0.2)
    step = pytest.approx(0.2)
    assert obs.log == [("predict", 0.102), ("fuse", 0.102, ("gyro",)),
                       ("predict", 0.104, step), ("fuse", 0.104, ("gyro",)),
                       ("command", 0.3, step), ("predict", 0.11, step),
                       ("fuse", 0.11, ("gyro",)),
                       ("predict", 0.2), ("estimate", 0.2)]


def test_order_is_checked_per_topic():
    fe = kalman_front_end()
    assert fe.add(Measurement(IMU, 0.05, gyro=1.0), 0.05) == ""
    assert fe.add(Measurement(WHEEL, 0.01, angle=0.0), 0.05) == ""   # older, other topic: fine
    assert fe.add(Measurement(IMU, 0.05, gyro=1.0), 0.06) == "out_of_order"
    assert fe.add(Measurement(IMU, 0.04, gyro=1.0), 0.06) == "out_of_order"
    assert fe.topics[IMU].out_of_order == 2


# -- starvation, restart --------------------------------------------------------------------------
def feed(fe, t0, t1, step, topics=(IMU, WHEEL), shift=0.0):
    """Messages every step on topics from t0 to t1 (the encoder's stamps shift behind its
    arrival), estimates at each control instant; returns the estimates."""
    ests = []
    t = t0
    next_k = math.floor(t0 / fe.dt) + 1
    while t <= t1 + 1e-12:
        for tp in topics:
            if tp == IMU:
                fe.add(Measurement(IMU, t, gyro=0.0, accel=(1.0, 0.0)), t)
            else:
                fe.add(Measurement(WHEEL, t - shift, angle=0.0, rate=0.0), t)
        if t >= next_k * fe.dt - 1e-12:
            ests.append(fe.estimate(next_k * fe.dt))
            next_k += 1
        t += step
    return ests


def test_a_silent_sensor_warns_then_errors_and_recovers():
    p = load_params("observer.method=inversion", "observer.fusion.error_periods=5")
    T = params.config(p).T
    fe = FusionFrontEnd(p, Aligned())
    step = 0.005 / T                                      # 200 Hz
    feed(fe, 0.0, 1.0 / T, step)
    assert fe.status(1.0 / T)[0] == OK
    # the encoder stops at 1 s
    ests = feed(fe, 1.0 / T + step, 1.2 / T, step, topics=(IMU,))
    level, msg, _ = fe.status(1.2 / T)
    assert level == WARN or level == ERROR
    assert not ests[-1].valid and "stale: encoder" in ests[-1].reason
    ests = feed(fe, 1.2 / T + step, 1.4 / T, step, topics=(IMU,))
    level, msg, _ = fe.status(1.4 / T)
    assert level == ERROR and "no usable encoder" in msg and f"{WHEEL} silent" in msg
    # WARN: starved for more than stale_timeout, ERROR after error_periods without a valid one
    ests = feed(fe, 1.4 / T + step, 1.6 / T, step)
    assert ests[-1].valid and fe.status(1.6 / T)[0] == OK


def test_the_silent_topic_warns_after_stale_timeout_not_before():
    p = load_params("observer.method=inversion", "observer.fusion.error_periods=1000")
    T = params.config(p).T
    fe = FusionFrontEnd(p, Aligned())
    step = 0.005 / T
    feed(fe, 0.0, 0.5 / T, step)
    stale = p["observer.fusion.stale_timeout"] / T
    feed(fe, 0.5 / T + step, 0.5 / T + 0.9 * stale, step, topics=(IMU,))
    assert fe.status(0.5 / T + 0.9 * stale)[0] == OK
    feed(fe, 0.5 / T + 0.9 * stale + step, 0.5 / T + 1.1 * stale, step, topics=(IMU,))
    assert fe.status(0.5 / T + 1.1 * stale)[0] == WARN


def test_no_estimate_at_all_warns_after_stale_timeout_and_errors_later():
    """Readings arrive but no instant is ever estimated (the node's case of 0 updates with
    hundreds of readings): the clock starts at the first message."""
    p = load_params("observer.method=inversion")
    T = params.config(p).T
    stale = p["observer.fusion.stale_timeout"] / T
    error = p["observer.fusion.error_periods"] * p["dt"]
    assert error > 2 * stale
    fe = FusionFrontEnd(p, Aligned())
    assert fe.status(0.0)[0] == WARN                # nothing yet: no usable quantity
    t0 = 5.0
    for k in range(400):
        t = t0 + k * 1.5 * error / 400
        fe.add(Measurement(IMU, t, gyro=0.0, accel=(1.0, 0.0)), t)
        fe.add(Measurement(WHEEL, t, angle=0.0, rate=0.0), t)
        level, msg, _ = fe.status(t)
        if t - t0 < 0.99 * stale:
            assert level == OK, (t - t0, msg)
        elif t - t0 > 1.01 * stale and t - t0 < 0.99 * error:
            assert level == WARN and msg.startswith("no valid estimate for"), (t - t0, msg)
        elif t - t0 > 1.01 * error:
            assert level == ERROR and "no valid estimate" in msg, (t - t0, msg)
    fe.estimate(t)
    assert fe.status(t)[0] == OK


def test_most_messages_unusable_warns():
    p = load_params("observer.method=inversion")
    T = params.config(p).T
    stale = p["observer.fusion.stale_timeout"] / T
    fe = FusionFrontEnd(p, Aligned())
    step = 0.005 / T
    feed(fe, 0.0, 3 * stale, step)
    assert fe.status(3 * stale)[0] == OK
    t = 3 * stale
    while t < 5.5 * stale:                          # 3 of 5 messages refused
        t += step
        for _ in range(3):
            fe.refused(IMU, t)
        fe.add(Measurement(IMU, t, gyro=0.0, accel=(1.0, 0.0)), t)
        fe.add(Measurement(WHEEL, t, angle=0.0, rate=0.0), t)
        fe.estimate(t)
        fe.status(t)
    level, msg, _ = fe.status(t)
    assert level == WARN and "most messages unusable" in msg, msg


def test_a_restarted_driver_is_used_again_after_restart_timeout():
    """The encoder driver restarts with its stamps 0.8 s behind: rejected as out of order
    until restart_timeout, then re-based on its arrival lag and fused again."""
    p = load_params("observer.method=inversion")
    T = params.config(p).T
    fe = FusionFrontEnd(p, Aligned())
    step = 0.005 / T
    feed(fe, 0.0, 1.0 / T, step)
    ests = feed(fe, 1.0 / T + step, 1.4 / T, step, topics=(IMU, WHEEL), shift=0.8 / T)
    ts = fe.topics[WHEEL]
    assert ts.out_of_order > 0 and ts.restarts == 0
    assert not ests[-1].valid                        # 0.4 s without an in-order encoder
    ests = feed(fe, 1.4 / T + step, 1.8 / T, step, topics=(IMU, WHEEL), shift=0.8 / T)
    assert ts.restarts == 1 and ests[-1].valid and fe.status(1.8 / T)[0] == OK
    assert ts.out_of_order == pytest.approx(p["observer.fusion.restart_timeout"] / 0.005, abs=2)


# -- the encoder rate from counts -----------------------------------------------------------------
@pytest.mark.parametrize("w", [0.5, -2.0, 0.0])
def test_encoder_rate_from_counts_spans_enough_counts(w):
    """A driver giving counts only (no velocity): the rate is differenced over the newest
    window spanning encoder_counts counts (or encoder_window at rest)."""
    p = load_params("observer.method=inversion")
    obs = Aligned()
    fe = FusionFrontEnd(p, obs)
    lsb = 2 * math.pi / p["sensors.encoder.cpr"]
    step = p["dt"] / 23                                  # about 1 kHz
    for i in range(200):
        t = i * step
        fe.add(Measurement(IMU, t, gyro=0.0, accel=(1.0, 0.0)), t)
        fe.add(Measurement(WHEEL, t, angle=math.floor(w * t / lsb + 0.5) * lsb), t)
    fe.estimate(199 * step)
    r = obs.readings[-1]
    need = p["observer.fusion.encoder_counts"]
    if w == 0.0:
        assert r.encoder_velocity == 0.0
    else:
        # the window spans at least need counts: the error is at most one count over it
        span = need * lsb / abs(w)
        assert abs(r.encoder_velocity - w) <= lsb / span * 1.5 + 1e-12


# -- the control clock and the lockstep gate ------------------------------------------------------
def test_control_clock_waits_for_live_topics_or_max_wait():
    fe = kalman_front_end()
    clock = ControlClock(0.1, 0.01)
    clock.start(0.0)
    fe.add(Measurement(IMU, 0.0, gyro=0.0), 0.0)
    fe.add(Measurement(WHEEL, 0.0, angle=0.0), 0.0)
    assert clock.due(fe, 0.0) == 0.0 and clock.due(fe, 0.0) is None
    fe.add(Measurement(IMU, 0.1, gyro=0.0), 0.1005)
    assert clock.due(fe, 0.1005) is None               # the encoder is not past 0.1 yet
    fe.add(Measurement(WHEEL, 0.1, angle=0.0), 0.101)
    assert clock.due(fe, 0.101) == pytest.approx(0.1)
    fe.add(Measurement(IMU, 0.2, gyro=0.0), 0.2005)
    assert clock.due(fe, 0.205) is None
    assert clock.due(fe, 0.2101) == pytest.approx(0.2)  # max_wait passed: estimate anyway
    # a gap: the clock skips to the newest instant instead of catching up
    assert clock.due(fe, 0.75) == pytest.approx(0.7) and clock.skipped >= 3


def test_lockstep_gate_counts_each_topics_messages_of_the_period():
    """Lockstep, drivers at 200 / 100 / 50 Hz: instant k is estimated only when every input
    topic delivered its messages of periods 0..k (a refused one counts too)."""
    from wip_observer_node.core_bridge import Bridge
    from wip_ros import ros_params
    p = ros_params.load(CONFIG, ["observer.method=inversion", "ros.mode=lockstep",
                                 "sensors.timing=drivers", "sensors.accel_definition=body"])
    topics = {"imu": IMU, "accel": ACC, "paper_accel": "wip/paper_accel", "wheel": WHEEL}
    b = Bridge(p, topics)
    sched = Schedule(p)
    T = b.T
    due = []
    for k in range(0, 6):
        for smp in sched.period(k):
            ns = int(round(smp.stamp * T * 1e9))
            role = {"gyro": "imu", "accel": "accel", "encoder": "wheel"}[smp.sensor]
            assert b.due(ns) == []                     # this period is not complete yet
            if smp.sensor == "encoder" and k == 3:
                b.refused(role, ns)
            else:
                b.sensor(role, ns, ns, gyro=0.0 if role == "imu" else None,
                         accel=(9.8, 0.0) if role == "accel" else None,
                         angle=0.0 if role == "wheel" else None, rate=0.0)
        due += b.due(0)
    assert due == [k * p["dt"] for k in range(6)]


# -- the headless loop with drivers ------------------------------------------------------------
def test_headless_drivers_run_is_deterministic_and_stays_up():
    over = ["observer.method=ukf", "sensors.model=datasheet", "sensors.accel_definition=body",
            "sensors.timing=drivers", "sensors.gyro.stamp_offset_s=0.0004",
            "sensors.accel.stamp_offset_s=0.0007", "sensors.encoder.stamp_offset_s=0.0011",
            "sensors.gyro.stamp_jitter_s=0.0001", "sensors.encoder.stamp_jitter_s=0.0002"]
    a = loop.closed_loop(load_params(*over), 60.0)
    b = loop.closed_loop(load_params(*over), 60.0)
    c = loop.closed_loop(load_params(*over, "seed=1"), 60.0)
    assert repr(a.rows) == repr(b.rows) and repr(a.rows) != repr(c.rows)
    r = np.array(a.rows)
    # t = 0: every first sample is stamped after the instant, so there is no estimate yet
    assert not a.fallen and r[0, 15] == 0 and np.all(r[1:, 15] == 1)
    assert np.sqrt(np.mean((r[1:, 8] - r[1:, 2]) ** 2)) < 2e-4


def test_the_robot_parameter_file_runs_the_ukf_on_three_drivers():
    """config/robot.yaml: body accelerometer, datasheet figures, the UKF, driver timing; the
    headless loop emulating its drivers stays upright."""
    import os
    p = params.load(os.path.join(os.path.dirname(CONFIG), "robot.yaml"))
    assert (p["observer.method"], p["sensors.accel_definition"], p["sensors.timing"]) == (
        "ukf", "body", "drivers")
    res = loop.closed_loop(p, 50.0)
    r = np.array(res.rows)
    assert not res.fallen and np.mean(r[:, 15]) > 0.99
    assert np.sqrt(np.mean((r[1:, 8] - r[1:, 2]) ** 2)) < 2e-4


def test_the_exact_seam_runs_with_driver_timing():
    """observer.method = exact reads the true state; the drivers are still read (the CSV's
    reading columns) and the plant integrates to their instants, as the plant node does."""
    p = load_params("sensors.timing=drivers", "sensors.model=datasheet")
    res = loop.closed_loop(p, 20.0)
    r = np.array(res.rows)
    assert not res.fallen and len(r) == 201 and np.all(r[:, 15] == 1)
    assert np.all(np.isfinite(r[1:, loop.COLUMNS.index("gyro")]))


class Diverged(Kalman):
    """A filter whose estimate has left the physical range: alpha at 4 rad."""

    def estimate_at(self, t, fused):
        super().estimate_at(t, fused)
        return Estimate(4.0, 0.0, 0.0, 0.0, True)


def test_estimates_out_of_range_warn_at_once_then_error_as_no_valid_estimate():
    """The PID refuses |alpha| > pi: the observer says so (WARN from the first), and as they
    go on it has made no valid estimate: ERROR after error_periods (the issue's run said OK)."""
    p = load_params("observer.method=ukf")
    fe = FusionFrontEnd(p, Diverged())
    dt = p["dt"]
    levels = []
    for k in range(p["observer.fusion.error_periods"] + 5):
        t = k * dt
        fe.add(Measurement(IMU, t, gyro=0.0, accel=(1.0, 0.0)), t)
        fe.add(Measurement(WHEEL, t, angle=0.0, rate=0.0), t)
        fe.estimate(t)
        levels.append(fe.status(t))
    assert levels[0][0] == WARN and "1 estimates out of range" in levels[0][1]
    assert levels[-1][0] == ERROR and "no valid estimate" in levels[-1][1]
    assert levels[-1][2]["estimates_out_of_range"] == len(levels)


def test_an_observer_behind_warns_with_its_backlog_and_skips_messages_older_than_a_period():
    """Estimated more than a period late, the front end says so with the messages pending, and
    fuses only those stamped within a period of the instant (the rest are forecast over)."""
    p = load_params("observer.method=ukf")
    dt = p["dt"]
    fe = kalman_front_end()
    obs = fe.obs
    stamps = [0.01 * i for i in range(1, 31)]             # 0.01 .. 0.30
    for s in stamps:
        fe.add(Measurement(IMU, s, gyro=0.0), s)
    t_k = 0.3
    fe.late(t_k, t_k + 0.5 * dt)                          # on time: nothing to say
    assert fe.behind == 0
    fe.late(t_k, t_k + 2.5 * dt)
    fe.estimate(t_k)
    fused = [e[1] for e in obs.log if e[0] == "fuse"]
    assert fused == [s for s in stamps if s >= t_k - dt - 1e-9]
    assert fe.skipped_behind == len(stamps) - len(fused)
    level, msg, values = fe.status(t_k + 2.5 * dt)
    assert level == WARN and "behind" in msg and "30 messages pending" in msg
    assert values["instants_behind"] == 1
