"""The observer node's message intake and estimate counts (wip_observer_node.intake,
.estimates), without DDS: what is refused and counted, and what reaches the bridge."""
import math
from collections import Counter

import pytest

from wip_core.estimation import Why
from wip_ros.wire import Units
from wip_observer_node.estimates import Estimates
from wip_observer_node.intake import Intake
from wip_ros import convert
from wip_ros import ros_params

from conftest import CONFIG

NOW = 1_800_000_000 * 10**9
NAMES = {"imu": "/wip/imu", "accel": "/wip/accel", "wheel": "/wip/wheel/joint_states"}


class Rejects:
    def __init__(self):
        self.counts = Counter()

    def reject(self, kind, detail):
        self.counts[kind] += 1


class Bridge:
    """Records what the intake hands over; answers sensor() with why."""

    def __init__(self, why=""):
        self.why, self.taken, self.refused_roles, self.dropping = why, [], [], False
        self.topics = NAMES

    def sensor(self, role, ns, now, *values):
        self.taken.append((role, ns, now, values))
        return self.why

    def refused(self, role, now):
        self.refused_roles.append(role)

    def drop(self, role):
        return self.dropping


def intake(mode="realtime"):
    p = ros_params.load(CONFIG, [f"ros.mode={mode}"])
    errors = []
    return Intake(ros_params.typed(p), Units.from_params(p), NAMES, Rejects(), errors.append), \
        errors, p


def imu(t_ns, gyro=0.01, frame=None, p=None):
    return convert.imu_msg(t_ns, frame or p["ros.imu_frame"], gyro, (9.8, 0.1), 1e-6,
                           (1e-4, 1e-4))


def test_a_good_imu_message_reaches_the_bridge_with_its_stamp_and_values():
    it, _, p = intake()
    b = Bridge()
    it.sensor(b, "imu", imu(NOW - 1000, p=p), NOW)
    (role, ns, now, values), = b.taken
    assert (role, ns, now) == ("imu", NOW - 1000, NOW) and values[0] == 0.01
    assert values[1] == pytest.approx((9.8, 0.1)) and math.isnan(values[5])
    assert not it.rejects.counts and not b.refused_roles


@pytest.mark.parametrize("change, kind", [
    (lambda m, p: setattr(m.angular_velocity, "y", math.nan), "not_finite"),
    (lambda m, p: setattr(m, "header", type(m.header)(frame_id="elsewhere",
                                                      stamp=m.header.stamp)), "wrong_frame"),
    (lambda m, p: setattr(m.angular_velocity, "y", 10 * p["ros.max_rate"]), "out_of_range"),
])
def test_a_bad_imu_message_is_refused_by_kind_and_never_reaches_the_bridge(change, kind):
    it, _, p = intake()
    b, m = Bridge(), imu(NOW - 1000, p=p)
    change(m, p)
    it.sensor(b, "imu", m, NOW)
    assert not b.taken and b.refused_roles == ["imu"]
    assert list(it.rejects.counts) == [kind]


def test_future_stamps_malformed_messages_drops_and_going_back_are_counted():
    it, _, p = intake()
    b = Bridge()
    it.sensor(b, "imu", imu(NOW + 10**9, p=p), NOW)               # 1 s in the future
    it.sensor(b, "imu", ValueError("truncated CDR"), NOW)         # the period read's
    b.dropping = True
    it.sensor(b, "imu", imu(NOW, p=p), NOW)                        # injected loss: no count
    assert not b.taken and b.refused_roles == ["imu"] * 3
    assert it.rejects.counts == {"future_stamp": 1, "malformed": 1}
    b = Bridge(why="out_of_order")
    it.sensor(b, "imu", imu(NOW, p=p), NOW)
    assert len(b.taken) == 1 and it.rejects.counts["out_of_order"] == 1
    b = Bridge(why="late")                                         # normal on a robot
    it.sensor(b, "imu", imu(NOW, p=p), NOW)
    assert "late" not in it.rejects.counts


def test_a_stamp_on_another_clock_is_said_once_per_topic_in_realtime_only():
    it, errors, p = intake()
    b = Bridge()
    for _ in range(3):
        it.sensor(b, "imu", imu(5 * 10**9, p=p), NOW)           # plant time from 0
    assert len(errors) == 1 and "lockstep" in errors[0] and len(b.taken) == 3
    it, errors, p = intake("lockstep")
    it.sensor(Bridge(), "imu", imu(5 * 10**9, p=p), NOW)
    assert errors == []


def test_a_wheel_message_and_commands():
    it, _, p = intake()
    b = Bridge()
    it.sensor(b, "wheel", convert.wheel_msg(NOW, p["ros.wheel_joint"], 1.5, 0.25,
                                            effort=0.125), NOW)
    (_, _, _, values), = b.taken
    assert values[2:4] == (1.5, 0.25) and values[5] == 0.125
    units = Units.from_params(p)
    assert it.command(convert.command_msg(0.5)) == units.torque_from_si(0.5)
    assert it.command(convert.command_msg(math.nan)) is None
    assert sum(it.rejects.counts.values()) == 1


class Est:
    def __init__(self, status=Why.OK, valid=True, slip=False):
        self.status, self.valid, self.slip, self.reason = status, valid, slip, "why"


class DueBridge:
    def __init__(self, estimates):
        self.estimates = estimates

    def due(self, now, wall_now):
        return list(range(len(self.estimates)))

    def estimate(self, t):
        e = self.estimates[t]
        if isinstance(e, Exception):
            raise e
        return e

    def stamp_ns(self, t):
        return 1000 * t


@pytest.mark.parametrize("realtime", [True, False])
def test_estimates_stale_ones_go_out_only_in_lockstep_refused_ones_never(realtime):
    sent, rejects = [], Rejects()
    e = Estimates(realtime, rejects, lambda ns, est: sent.append((ns, est.status)))
    b = DueBridge([Est(), Est(Why.STALE, valid=False), ValueError("no root"),
                   Est(valid=False), Est(slip=True)])
    e.due(b, 0, 0)
    stale_out = [] if realtime else [(1000, Why.STALE)]
    assert sent == [(0, Why.OK), *stale_out, (3000, Why.OK), (4000, Why.OK)]
    assert e.counts() == {"updates": len(sent), "invalid_estimates": 1 + (not realtime),
                          "instants_without_estimate": 1 + realtime, "slip_flagged_now": 1}
    assert rejects.counts["observer_error"] == 1
