"""A saturated reading is rejected over ROS too: the plant's sample carries the sensor
model's flags, the topics carry the value at full scale, and the observer side marks the
channel saturated again (wip_ros.wire.saturated_channels), so the core's check fires."""
import dataclasses
import math

import pytest

from wip_ros import wire
from wip_ros import ros_params
from wip_core.estimation import Why
from wip_core.dynamics.model import Plant
from wip_observer_node.core_bridge import Bridge
from wip_sim_node.sensing import SensorPath

from conftest import ROOT

ROBOT = f"{ROOT}/config/robot.yaml"
TOPICS = {"imu": "wip/imu", "accel": "wip/accel", "wheel": "wip/wheel/joint_states"}


def test_full_scale_values_are_the_saturated_channels():
    assert wire.saturated_channels(8.73, (0.0, -14.7), 8.73, 14.7) == ("gyro", "accel_1")
    assert wire.saturated_channels(8.0, (1.0, 2.0), 8.73, 14.7) == ()
    assert wire.saturated_channels(None, None, 8.73, 14.7) == ()


def test_a_gyro_at_its_rail_is_flagged_by_the_plant_and_again_by_the_observer():
    p = ros_params.load(ROBOT, ["ros.mode=lockstep", "sensors.timing=synchronous"])
    plant = Plant(p)
    s = dataclasses.replace(plant.sample(), alpha_dot=20.0 * wire.Units.from_params(p).T)
    sample = SensorPath(p, p["dt"]).read(s)                 # 20 rad/s: beyond 500 deg/s
    assert "gyro" in sample.saturated
    assert sample.gyro == pytest.approx(math.radians(500.0), rel=1e-3)
    seen = wire.saturated_channels(sample.gyro, sample.force, p["ros.max_rate"],
                                   p["ros.max_accel"])
    assert "gyro" in seen


def test_the_observer_rejects_a_reading_saturated_on_the_wire():
    p = ros_params.load(ROBOT, ["ros.mode=lockstep", "observer.method=inversion",
                        "sensors.timing=synchronous", "sensors.accel_definition=body"])
    b = Bridge(p, TOPICS)
    units = b.units
    g = 9.80665
    ok = b.sensor("imu", 0, 0, gyro=0.0, accel=(g, 0.0), saturated=())
    assert ok == ""
    b.sensor("wheel", 0, 0, angle=0.0, rate=0.0)
    est = b.estimate(b.due(0)[0])
    assert est.status is not Why.SATURATED
    t1 = int(round(p["dt"] * units.T * 1e9))
    rail = p["ros.max_rate"]
    b.sensor("imu", t1, t1, gyro=rail, accel=(g, 0.0),
             saturated=wire.saturated_channels(rail, (g, 0.0), rail, p["ros.max_accel"]))
    b.sensor("wheel", t1, t1, angle=0.0, rate=0.0)
    b.command(0.0, t1)
    est = b.estimate(b.due(t1)[-1])
    assert not est.valid and est.status is Why.SATURATED, (est.status, est.reason)
