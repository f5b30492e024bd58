"""The Kalman filters fed as in realtime, without DDS: many samples per control period, the
command reaching the robot after the instant it answers, the robot running late.

The realtime plant (wip_sim_node.runner) steps at the sensor rate, publishes each sample on
the grid of its stamps (late when it is behind) and holds the newest command from the step
after the first sample it publishes once the command came. The observer sees the samples and
the command in order of arrival. Lockstep (one sample per period, the command at its instant)
never showed this: the filters diverged in realtime within a second (issue 22).
"""
import math

import numpy as np
import pytest

from wip_core import params
from wip_core.estimation import make_observer
from wip_core.estimation.fusion import FusionFrontEnd, measurements
from wip_core.dynamics.model import Plant
from wip_core.control.pid import DiscretePID
from wip_core.sensing.sensors import make_sensors

from conftest import CONFIG


def realtime_feed(over, rate_hz, seconds, plant_lag_s=0.0, jitter_s=0.0, seed=0,
                  sensor_lag_s=0.0, effort=False, ahead=False):
    """Run the loop as the realtime nodes do; return (fell, worst |alpha error|, estimates).

    Wall clock in seconds from the first stamp. Sample i (stamp i * sample period) is sent
    up to plant_lag_s late (uniform, in order) and arrives 0.1 ms later, and up to
    sensor_lag_s more (uniform, in order: a driver process between robot and observer, or a
    busy machine's DDS), while the commands take no such detour; an instant is
    estimated on its sample's arrival, and its command reaches the plant and the observer
    1.5 ms after that, each with its own uniform jitter up to jitter_s. effort: the encoder's
    measurement reports the torque the plant held over the step ending at its stamp, as the
    plant node's JointState does; ahead: fuse_ready after every sample, as the node does twice
    a period.
    """
    p = params.load(CONFIG, list(over))
    T = params.config(p).T
    n_sub = max(1, round(p["dt"] * T * rate_hz))
    sub = p["dt"] / n_sub
    plant = Plant(dict(p, dt=sub, h=min(p["h"], sub)))
    sensors = make_sensors(p)
    fe = FusionFrontEnd(p, make_observer(p))
    pid = DiscretePID.from_params(p)
    rng = np.random.default_rng(seed)
    u_plant = u_step = 0.0
    to_plant = to_observer = None          # (wall arrival s, torque)
    sent = arrival_prev = -math.inf
    worst, valid = 0.0, 0
    for i in range(int(round(seconds / T / p["dt"])) * n_sub + 1):
        s = plant.sample()
        t = i * sub
        sent = max(sent + 1e-5, t * T + rng.uniform(0.0, plant_lag_s))
        arrival = sent + 1e-4
        if sensor_lag_s:
            arrival = max(arrival_prev + 1e-6, arrival + rng.uniform(0.0, sensor_lag_s))
        arrival_prev = arrival
        if to_observer is not None and to_observer[0] < arrival:
            fe.command(to_observer[1], to_observer[0] / T)
            to_observer = None
        for m in measurements(sensors.read(s), None, t):
            if effort and math.isfinite(m.angle):
                m = m._replace(effort=u_step)
            fe.add(m, arrival / T)
        if ahead:
            fe.fuse_ready((i // n_sub + (i % n_sub > 0)) * p["dt"], arrival / T)
        if i % n_sub == 0:
            est = fe.estimate(t)
            u = u_plant
            if est.valid:
                valid += 1
                worst = max(worst, abs(est.alpha - s.alpha))
                u = pid.update(est.alpha, est.alpha_dot)
            to_observer = (arrival + 0.0015 + rng.uniform(0.0, jitter_s), u)
            to_plant = (arrival + 0.0015 + rng.uniform(0.0, jitter_s), u)
        if to_plant is not None and to_plant[0] <= sent:     # the plant's check after a send
            u_plant, to_plant = to_plant[1], None
        if plant.fallen():
            return True, worst, valid
        plant.advance(u_plant)
        u_step = u_plant
    return False, worst, valid


@pytest.mark.parametrize("method,rate_hz,plant_lag_s,jitter_s,sensor_lag_s", [
    ("ukf", 1000.0, 0.0, 0.0, 0.0),       # on time, the same arrival
    ("ukf", 1000.0, 0.0, 0.0009, 0.0),    # the two arrivals up to a sample apart
    ("ukf", 1000.0, 0.003, 0.0, 0.0),     # the plant up to 3 samples late
    ("ukf", 200.0, 0.0, 0.004, 0.0),
    ("ekf", 1000.0, 0.003, 0.0009, 0.0),
    ("ukf", 1000.0, 0.0, 0.0, 0.002),    # the samples up to 2 ms behind the command
    ("ukf", 1000.0, 0.0, 0.0, 0.02),
    ("ekf", 1000.0, 0.002, 0.0005, 0.01),
])
def test_a_command_arriving_between_samples_keeps_the_filter_on_the_state(
        method, rate_hz, plant_lag_s, jitter_s, sensor_lag_s):
    """The torque switches in after the first sample to arrive after the command, and no
    later than the first sample stamped after the command's arrival; between the two, and a
    sample either side, the torque is uncertain by the step: the estimate stays on the state
    (it went beyond 2 rad of it, and with the samples 2 ms behind the command the loop fell)."""
    fell, worst, valid = realtime_feed([f"observer.method={method}"], rate_hz, 2.0,
                                       plant_lag_s, jitter_s, sensor_lag_s=sensor_lag_s)
    assert not fell
    assert valid > 80 and math.isfinite(worst)
    assert worst < 1e-3


@pytest.mark.parametrize("method,jitter_s,sensor_lag_s,plant_lag_s", [
    ("ukf", 0.01, 0.0, 0.0),
    ("ukf", 0.015, 0.005, 0.003),
    ("ekf", 0.01, 0.005, 0.0),
    ("ekf", 0.015, 0.005, 0.003),
])
def test_the_wheel_s_effort_keeps_the_filter_on_the_state_whatever_the_command_s_delays(
        method, jitter_s, sensor_lag_s, plant_lag_s):
    """The plant and the observer receive each command up to 10-15 ms apart (two processes on a
    busy machine), so the plant may switch after any sample the observer could name. Without
    the wheel's effort the filters lost the state (|alpha error| 1.1-2.4 rad, or a fall);
    with it the forecast to each sample holds the torque the plant held, and the error is the
    on-time one."""
    fell, worst, valid = realtime_feed([f"observer.method={method}"], 1000.0, 2.0,
                                       plant_lag_s, jitter_s, sensor_lag_s=sensor_lag_s,
                                       effort=True)
    assert not fell and valid > 80
    assert worst < (1e-6 if method == "ukf" else 5e-4)
    fell, worst, _ = realtime_feed([f"observer.method={method}"], 1000.0, 2.0, plant_lag_s,
                                   jitter_s, sensor_lag_s=sensor_lag_s)
    assert fell or not worst < 1e-2      # the command's arrival alone cannot tell


@pytest.mark.parametrize("method", ["ukf", "ekf"])
def test_fusing_ahead_of_the_instant_gives_the_same_estimates(method):
    """The node fuses the backlog mid-period (fuse_ready) so that the instant has only its last
    samples left: the same groups in the same order, so the same loop to the last bit."""
    args = ([f"observer.method={method}"], 1000.0, 1.0, 0.002, 0.0009)
    assert realtime_feed(*args, sensor_lag_s=0.002, effort=True, ahead=True) \
        == realtime_feed(*args, sensor_lag_s=0.002, effort=True)
    assert realtime_feed(*args, ahead=True) == realtime_feed(*args)


class _Stream:
    """The realtime plant's outputs as the observer node takes them: SI values, ns stamps."""

    def __init__(self, units, pid):
        self.units, self.pid, self.runner, self.events = units, pid, None, []

    def reading(self, r, stamp, effort):
        arrival = stamp + 100_000
        self.events += [(arrival, "imu", stamp, {"gyro": r.gyro}),
                        (arrival, "paper_accel", stamp, {"accel": tuple(r.paper)}),
                        (arrival, "wheel", stamp, {"angle": r.encoder_angle,
                                                   "rate": r.encoder_velocity,
                                                   "effort": self.units.torque_to_si(effort)})]

    def true_state(self, s, stamp):
        u = self.pid.update(s.alpha, s.alpha_dot)
        self.runner.command(u)
        self.events.append((stamp + 1_500_000, "command", None, u))

    def clock_tick(self, t_s):
        pass

    def end(self):
        pass

    def warn(self, message):
        pass


def test_the_plant_s_stream_through_the_observer_s_bridge_raises_no_slip_alarm():
    """The realtime plant (wip_sim_node.runner, on today's wall clock) to the observer node's
    bridge, without DDS. With stamps built as float seconds since 1970 (0.24 us steps), the
    exact encoder's increments disagreed with the stamps' by many of their sigmas: the slip
    test fired on 23 % of the samples (15 % over DDS) and the filters lost the encoder."""
    import threading
    from test_plant_runner import FakeClock
    from wip_ros.wire import Units
    from wip_observer_node.core_bridge import Bridge
    from wip_ros import ros_params
    from wip_sim_node.runner import PlantRunner
    p = ros_params.load(CONFIG, ["observer.method=ukf", "ros.mode=realtime", "ros.duration=10"])
    clock = FakeClock()
    out = _Stream(Units.from_params(p), DiscretePID.from_params(p))
    out.runner = PlantRunner(p, "realtime", out, clock=clock,
                             wall_ns=lambda: 1_797_940_000_123_456_789, sleep=clock.sleep)
    out.runner.realtime_loop(threading.Event())
    b = Bridge(p, {"imu": "/wip/imu", "paper_accel": "/wip/paper_accel",
                   "wheel": "/wip/wheel/joint_states"})
    estimates = 0
    for now, role, stamp, v in sorted(out.events, key=lambda e: e[0]):
        if role == "command":
            b.command(v, now)
        else:
            assert b.sensor(role, stamp, now, **v) == ""
        for t in b.due(now):
            estimates += b.estimate(t).valid
    slip = b.fe.obs.slip
    assert estimates == 101 and slip.tested > 2000
    assert slip.alarms <= 0.005 * slip.tested, (slip.alarms, slip.tested)
