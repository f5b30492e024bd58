"""The period read (wip_ros.period_read, wip_observer_node.reader) without ROS: its schedule,
and that the node's reader, reading the sensor topics and the command once per control
instant, gives the observer exactly the estimates that taking each message on arrival gives,
for drivers of their own rates, stamp offsets, lags beyond max_wait and messages out of
order."""
import heapq
import math
import os
import random

import pytest
from hypothesis import given, strategies as st

from wip_ros.period_read import MARGIN_NS, PeriodRead, delay_to_phase
from wip_observer_node.reader import PeriodReader
from wip_ros import ros_params
from wip_observer_node.core_bridge import Bridge

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                      "config", "wip.yaml")
TOPICS = {"imu": "/robot/imu", "accel": "/robot/accel", "wheel": "/robot/joint_states"}
P_NS = 22_580_000


def test_wait_only_near_the_instant_until_max_wait_after_it():
    pr = PeriodRead(P_NS, 2_000_000, 10)
    t_k = 10 * P_NS
    assert pr.wait_ns(None, t_k) == 0                         # no anchor yet: nothing to wait for
    assert pr.wait_ns(t_k, t_k - P_NS // 2 - 1) == 0          # woken early: the next wake-up waits
    assert pr.wait_ns(t_k, t_k - 1000) == 2_000_000 + MARGIN_NS + 1000
    assert pr.wait_ns(t_k, t_k + 2_000_000) == MARGIN_NS
    assert pr.wait_ns(t_k, t_k + 2_000_000 + MARGIN_NS) == 0  # past max_wait: estimate as is
    with pytest.raises(ValueError):
        PeriodRead(0, 0, 1)
    with pytest.raises(ValueError):
        PeriodRead(P_NS, 0, 0)


@given(st.integers(-10**12, 10**12), st.integers(-10**12, 10**12), st.integers(1, 10**9))
def test_delay_to_phase_lands_on_the_phase(at, now, period):
    d = delay_to_phase(at, now, period)
    assert 0 < d <= period and (now + d - at) % period == 0


def test_merged_is_in_arrival_order_and_counts_full_queues():
    pr = PeriodRead(P_NS, 0, 3)
    got = pr.merged({"imu": [(5, "i5"), (9, "i9"), (12, "i12")], "wheel": [(5, "w5"), (7, "w7")]})
    assert [m for _, _, m in got] == ["i5", "w5", "w7", "i9", "i12"]
    assert [r for _, r, _ in got] == ["imu", "wheel", "wheel", "imu", "imu"]
    assert pr.last_full == ["imu"] and pr.full == {"imu": 1}
    pr.merged({"wheel": [(20, "w20")]})
    assert pr.last_full == [] and pr.reads == 2 and pr.messages == 6
    assert pr.diagnostics({"imu": "/robot/imu"}) == {
        "sensor_reads": 2, "sensor_messages_read": 6, "/robot/imu.queue_full": 1}


def driver_stream(seed: int, seconds: float):
    """Return [(arrival ns, role, stamp ns, gyro, accel, angle, rate)] of three drivers.

    Gyro 200 Hz, accelerometer 100 Hz, encoder 50 Hz (no rate: counted angles), each with its
    own phase and stamp offset; arrival lags of 0.1-1.5 ms, one in 10 of 3-12 ms (beyond
    max_wait), and one in 50 gyro messages sent twice, the copy after a later one (out of
    order).
    """
    rng = random.Random(seed)
    t0 = 1_800_000_000 * 10**9
    out = []
    for role, rate, phase, offset in (("imu", 200, 0.0013, 0.0004), ("accel", 100, 0.0041, 0.0007),
                                      ("wheel", 50, 0.0077, 0.0011)):
        n = int(seconds * rate)
        for i in range(n):
            t = phase + i / rate
            stamp = t0 + int(round((t + offset + rng.uniform(-1e-4, 1e-4)) * 1e9))
            lag = rng.uniform(1e-4, 1.5e-3) if rng.random() > 0.1 else rng.uniform(3e-3, 12e-3)
            arrival = stamp + int(lag * 1e9)
            gyro = accel = angle = None
            rate_v = math.nan
            if role == "imu":
                gyro = 0.05 * math.sin(2.0 * t)
            elif role == "accel":
                accel = (9.8 + 0.1 * math.cos(t), 0.2 * math.sin(t))
            else:
                angle = round(3.0 * t / (2 * math.pi / 4096)) * (2 * math.pi / 4096)
            out.append((arrival, role, stamp, gyro, accel, angle, rate_v))
            if role == "imu" and rng.random() < 0.02:
                out.append((arrival + 6_000_000, role, stamp, gyro, accel, angle, rate_v))
    out.sort(key=lambda e: e[0])
    return out


def bridge(method: str) -> Bridge:
    p = ros_params.load(CONFIG, [f"observer.method={method}", "sensors.accel_definition=body",
                                 "sensors.model=datasheet", "ros.mode=realtime"])
    return Bridge(p, TOPICS)


def values(est) -> tuple:
    return (est.alpha, est.alpha_dot, est.u, est.A, est.valid, est.status, est.beta,
            est.beta_dot)


def on_arrival(b: Bridge, stream, commands) -> list:
    """Each message taken as it arrives; a check max_wait + margin after each instant."""
    out = []
    wait = int(b.cfg.observer.fusion.max_wait * 1e9) + MARGIN_NS
    events = [(a, 0, i) for i, (a, *_rest) in enumerate(stream)]
    events += [(t, 1, u) for t, u in commands]
    heapq.heapify(events)
    checks = False
    while events:
        now, kind, x = heapq.heappop(events)
        if kind == 0:
            _a, role, stamp, g, acc, ang, rate = stream[x]
            b.sensor(role, stamp, now, g, acc, ang, rate)
        elif kind == 1:
            b.command(x, now)
        out += [(t, values(b.estimate(t))) for t in b.due(now)]
        if not checks and b.first_ns is not None:
            checks = True
            end = stream[-1][0]
            for k in range(0, (end - b.first_ns) // b.period_ns + 2):
                heapq.heappush(events, (b.first_ns + k * b.period_ns + wait, 2, None))
    return out


class Queues:
    """DDS's queues of the node's topics on a simulated clock: what has arrived by now."""

    def __init__(self, clock, events):
        self.clock, self.events, self.pos = clock, events, 0

    def take(self) -> dict:
        out = {}
        while self.pos < len(self.events) and self.events[self.pos][0] <= self.clock[0]:
            e = self.events[self.pos]
            out.setdefault(e[1], []).append((e[0], e))
            self.pos += 1
        return out

    def next_ns(self) -> float:
        return self.events[self.pos][0] if self.pos < len(self.events) else math.inf


class NoRejects:
    def reject(self, kind, detail):
        raise AssertionError(f"{kind}: {detail}")


def node_reader(b: Bridge, stream, commands) -> list:
    """The observer node's PeriodReader on its own timers' phases, on a simulated clock.

    The sensor topics and the command are queues, read at arrival as the node reads them; a
    wait or a sleep moves the clock to the next arrival or its end, whichever comes first.
    """
    out, clock = [], [stream[0][0] - 1000]
    sensors = Queues(clock, stream)
    command_queue = Queues(clock, [(t, "command", u) for t, u in commands])

    def wait(ns):
        clock[0] = min(clock[0] + ns, max(clock[0], min(sensors.next_ns(),
                                                        command_queue.next_ns())))

    def sleep(s):
        clock[0] += int(round(s * 1e9))

    sensors.wait = wait
    pr = PeriodRead(b.period_ns, int(b.cfg.observer.fusion.max_wait * 1e9), 10**6)
    reader = PeriodReader(
        b, pr, sensors, command_queue,
        take_sensor=lambda role, e, now: b.sensor(role, e[2], now, *e[3:]),
        take_command=lambda e, now: b.command(e[2], now),
        estimate_due=lambda now: out.extend((t, values(b.estimate(t)))
                                            for t in b.due(now, clock[0])),
        now_ns=lambda: clock[0], rejects=NoRejects(), names=TOPICS, sleep=sleep)
    # Unphased until the first message anchors the instants, then the reader's own timers.
    while b.first_ns is None:
        clock[0] += b.period_ns
        reader.read_sensors()
    phases = reader.phases()
    assert [cb for _, cb in phases] == ([reader.read_period, reader.read_ahead]
                                        if b.fuses_ahead else [reader.read_period])
    k = (clock[0] - b.first_ns) // b.period_ns + 1
    while sensors.pos < len(stream):
        for at_ns, callback in sorted(phases, key=lambda ph: ph[0]):
            clock[0] = max(clock[0], at_ns + k * b.period_ns)
            callback()
        k += 1
    reader.stop()
    assert reader.read_ahead() is False         # a timer after deactivation reads nothing
    return out


@pytest.mark.parametrize("method", ["inversion", "ukf"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_node_s_reader_gives_the_estimates_of_reading_on_arrival(method, seed):
    stream = driver_stream(seed, 3.0)
    rng = random.Random(seed)
    t0 = stream[0][2]
    commands = [(t0 + k * P_NS + 1_500_000 + rng.randrange(500_000), 0.01 * k)
                for k in range(1, 130)]
    a, b = bridge(method), bridge(method)
    ref = on_arrival(a, stream, commands)
    got = node_reader(b, stream, commands)
    assert len(ref) > 120
    assert got == ref
    # The stream exercised the front end's policies, the same way on both paths.
    fa, fb = a.fe.status(a.now(stream[-1][0])), b.fe.status(b.now(stream[-1][0]))
    # Behind: an instant estimated more than a period after it, by the wall clock, which the
    # reference does not read. The read that anchors the instants is unphased.
    assert fb[2].pop("instants_behind") <= 1 and fa[2].pop("instants_behind") == 0
    assert fa[2] == fb[2]
    assert sum(v for k, v in fa[2].items() if k.endswith(".out_of_order")) > 0
    if method == "ukf":
        assert sum(v for k, v in fa[2].items() if k.endswith(".late")) > 0
    assert a.clock.skipped == b.clock.skipped


def test_the_plant_s_sample_at_an_instant_stays_at_it_over_an_hour():
    """The realtime plant stamps its samples on its own period, in whole ns; the bridge's model
    time must put the sample of instant k at k dt, within the front end's tolerance, however
    long the run. Dividing by the period rounded to whole ns (0.21 ns short here) put it
    1 us off after 106 s and 34 us off after an hour."""
    from wip_core.estimation.fusion import TOL_S
    b = bridge("ukf")
    first = 1_797_940_000_123_456_789
    b.model_time(first)
    period_s = b.dt * b.T
    for k in (1, 4_700, 20_000, 160_000):
        ns = first + int(round(k * period_s * 1e9))
        assert abs(b.model_time(ns) - k * b.dt) * b.T < 0.01 * TOL_S
        assert abs(b.stamp_ns(k * b.dt) - ns) <= 1
