"""wip_ros.rcl_raw: a subscription taken outside the executor, and its fallback through the
executor where rclpy's implementation module lacks what it needs."""
import time
from types import SimpleNamespace

import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from ros_util import needs_netns, probe, ros_env, spin_until  # noqa: F401 (probe: a fixture)
from wip_observer_node import inputs
from wip_ros import rcl_raw

QOS = QoSProfile(depth=10)


def sent(node, ex, sub, n=3):
    pub = node.create_publisher(Float64MultiArray, "raw_probe", QOS)
    spin_until(ex, lambda: sub.publisher_count() == 1 and pub.get_subscription_count() == 1,
               10.0, "the subscription to match")
    msgs = [Float64MultiArray(data=[float(k), 0.5]) for k in range(n)]
    t0 = time.time_ns()
    for m in msgs:
        pub.publish(m)
    return msgs, t0


@needs_netns
@pytest.mark.parametrize("fallback", [False, True])
def test_a_raw_subscription_takes_each_message_as_its_bytes_with_a_reception_stamp(
        probe, fallback):   # noqa: F811
    node, ex = probe(ros_env())
    sub = rcl_raw.RawSubscription(node, Float64MultiArray, "raw_probe", QOS, fallback=fallback)
    assert sub.fallback is fallback
    msgs, t0 = sent(node, ex, sub)
    got = []

    def arrived():
        if fallback:
            ex.spin_once(timeout_sec=0.02)      # the fallback's messages come from the executor
        else:
            rcl_raw.RawWaitSet(node, [sub]).wait(20_000_000)
        while (taken := sub.take()) is not None:
            got.append(taken)
        return len(got) == len(msgs)

    spin_until(ex, arrived, 10.0, "the messages")
    assert [deserialize_message(raw, Float64MultiArray) for raw, _ in got] == msgs
    assert all(t0 <= stamp <= time.time_ns() for _, stamp in got)
    assert sub.take() is None
    sub.destroy()


@needs_netns
def test_a_wait_set_takes_no_fallback_subscription(probe):   # noqa: F811
    node, _ex = probe(ros_env())
    sub = rcl_raw.RawSubscription(node, Float64MultiArray, "raw_probe", QOS, fallback=True)
    with pytest.raises(ValueError, match="outside the executor only"):
        rcl_raw.RawWaitSet(node, [sub])
    sub.destroy()


def test_without_rclpy_s_implementation_module_the_observer_reads_each_message(monkeypatch):
    warned = []
    node = SimpleNamespace(
        cfg=SimpleNamespace(ros=SimpleNamespace(sensor_read="period")), mode="realtime",
        get_parameter=lambda name: SimpleNamespace(value=False),
        get_logger=lambda: SimpleNamespace(warning=warned.append))
    assert rcl_raw.available() and inputs.read_per_period(node) and not warned
    monkeypatch.setattr(rcl_raw, "_IMPL", False)
    assert not inputs.read_per_period(node)
    assert "each sensor message is taken as it arrives" in warned[0]
    assert rcl_raw.take_queued(None, Float64MultiArray) is None   # the recorder's drain
    node.mode = "lockstep"
    assert not inputs.read_per_period(node) and len(warned) == 1  # not asked: nothing said
