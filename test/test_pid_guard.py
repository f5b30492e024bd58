"""The PID's estimate guard (wip_pid_node.guard), without DDS."""
import math

import pytest

from wip_ros.wire import Rejected
from wip_pid_node.guard import EstimateGuard

MS = 1_000_000
PERIOD = 22 * MS


def guard(timeout_s=0.1):
    return EstimateGuard(PERIOD, 500 * MS, 10.0, timeout_s)


def est(alpha=0.01, alpha_dot=0.0, valid=1.0):
    return {"alpha": alpha, "alpha_dot": alpha_dot, "valid": valid}


@pytest.mark.parametrize("values, kind", [
    ({"alpha": 0.0, "alpha_dot": 0.0}, "bad_length"),                 # no 'valid'
    ({"valid": 1.0, "alpha": 0.0}, "bad_length"),                     # no alpha'
    (est(alpha=4.0), "out_of_range"),
    (est(alpha_dot=11.0), "out_of_range"),
])
def test_malformed_or_out_of_range_estimates_are_rejected_by_kind(values, kind):
    with pytest.raises(Rejected) as e:
        guard().take(100 * MS, values, 100 * MS)
    assert e.value.kind == kind


def test_order_future_and_one_per_period():
    g = guard()
    assert g.take(100 * MS, est(), 100 * MS) is True
    with pytest.raises(Rejected) as e:
        g.take(100 * MS, est(), 101 * MS)
    assert e.value.kind == "out_of_order"
    with pytest.raises(Rejected) as e:
        g.take(700 * MS, est(), 101 * MS)
    assert e.value.kind == "future_stamp"
    assert g.take(105 * MS, est(), 105 * MS) is None and g.skipped == 1   # within half a period
    assert g.take(122 * MS, est(valid=0.0), 122 * MS) is False           # used, invalid


def test_watchdog_zeroes_a_stale_estimate_and_counts_one_trip_until_estimates_return():
    g = guard(0.1)
    assert g.watchdog(0) == (False, False)                  # sim time not running yet
    assert g.watchdog(50 * MS) == (False, False)            # start-up: clock starts here
    assert g.watchdog(200 * MS) == (True, False)            # no estimate yet: zero, no trip
    g.take(300 * MS, est(), 300 * MS)
    assert g.watchdog(390 * MS) == (False, False)
    assert g.watchdog(410 * MS) == (True, True) and g.stale
    assert g.watchdog(460 * MS) == (True, False)            # still stale: one trip
    g.take(470 * MS, est(), 470 * MS)
    assert not g.stale and g.watchdog(480 * MS) == (False, False)
    assert g.watchdog_trips == 1


def test_restart_forgets_the_last_estimate():
    g = guard()
    g.take(100 * MS, est(), 100 * MS)
    g.restart()
    assert g.take(90 * MS, est(), 90 * MS) is True          # an earlier stamp after a restart
    assert math.isclose(g.timeout_ns, 0.1e9)


def test_the_control_status_warns_on_staleness_rejections_and_allowed_unstable_gains():
    from types import SimpleNamespace
    from wip_ros.wire import OK, WARN
    from wip_pid_node.guard import control_status
    stable = SimpleNamespace(stable=True, margin=0.0036, reason="")
    unstable = SimpleNamespace(stable=False, margin=-0.2, reason="spectral radius 1.2 > 1")
    st = {"commands": 7, "stale": False, "rejected": 0}
    assert control_status(st, stable, "active") == (OK, "7 commands, stability margin 0.0036")
    assert control_status({**st, "rejected": 1}, stable, "active")[0] == WARN
    assert control_status({**st, "stale": True}, stable, "active") == (
        WARN, "estimate stale: zero torque, stability margin 0.0036")
    assert control_status({**st, "stale": True}, stable, "inactive") == (
        OK, "inactive (lifecycle): no commands, stability margin 0.0036")
    level, msg = control_status(st, unstable, "inactive")
    assert level == WARN and msg.endswith("spectral radius 1.2 > 1 (allow_unstable_gains)")


def test_unstable_gains_are_refused_unless_allowed_then_warned():
    from wip_core import params
    from wip_pid_node.guard import allowed_gains
    p = params.defaults()
    warned = []
    assert allowed_gains(p, warned.append).stable and warned == []
    unstable = {**p, "k1": -p["k1"]}
    with pytest.raises(params.ParameterError, match="allow_unstable_gains"):
        allowed_gains(unstable, warned.append)
    g = allowed_gains({**unstable, "allow_unstable_gains": True}, warned.append)
    assert not g.stable and len(warned) == 1 and g.reason in warned[0]


def test_the_latency_percentiles_are_numpys():
    import numpy as np
    from wip_pid_node.guard import latency_summary
    assert latency_summary([]) == {}
    lat = [0.001 * (1 + (7 * i) % 13) + 1e-6 * i for i in range(257)]
    got = latency_summary(lat)
    assert got["latency_p50_ms"] == pytest.approx(np.percentile(lat, 50) * 1e3, rel=1e-12)
    assert got["latency_p99_ms"] == pytest.approx(np.percentile(lat, 99) * 1e3, rel=1e-12)
    assert got["latency_max_ms"] == max(lat) * 1e3
    assert latency_summary([0.002])["latency_p99_ms"] == pytest.approx(2.0)
