"""The observer node's status rules (wip_observer_node.status), without DDS."""
from wip_ros.wire import ERROR, OK, WARN
from wip_observer_node.status import ObserverStatus


def summary(rejected=0, level=None, status="fused", updates=5):
    out = {"rejected": rejected, "updates": updates}
    if level is not None:
        out.update(level=level, status=status, fusion={})
    return out


def test_the_front_end_s_level_is_raised_to_warn_by_rejections_in_the_window_only():
    s = ObserverStatus()
    assert s.judge(summary(0, OK), "active", False) == (OK, "fused")
    assert s.judge(summary(3, OK), "active", False) == (WARN, "fused, 3 rejected")
    s.published(WARN, periodic=True, rejected_total=3)       # the next window starts
    assert s.judge(summary(3, OK), "active", False) == (OK, "fused")
    s.published(OK, periodic=False, rejected_total=7)        # a change of level: same window
    assert s.judge(summary(7, OK), "active", False) == (WARN, "fused, 4 rejected")


def test_slip_warns_and_a_front_end_error_stays_an_error():
    s = ObserverStatus()
    assert s.judge(summary(0, OK), "active", True) == (WARN, "fused, encoder slipping")
    assert s.judge(summary(9, ERROR, "starved"), "active", True) == (ERROR, "starved")


def test_the_exact_seam_reports_its_updates():
    s = ObserverStatus()
    assert s.judge(summary(0, updates=12), "active", False) == (OK, "12 updates")
    assert s.front_end(lambda: None) is None


def test_inactive_is_ok_with_the_status_it_had_when_deactivated():
    s = ObserverStatus()
    assert s.judge(summary(0, OK), "inactive", False) == (OK, "inactive (lifecycle)")
    live = [(ERROR, "starved", {})]
    s.deactivated(live[0])
    live[0] = (OK, "later", {})
    assert s.front_end(lambda: live[0]) == (ERROR, "starved", {})   # frozen while inactive
    assert s.judge(summary(0, ERROR, "starved"), "inactive", False) == (
        OK, "inactive (lifecycle); when deactivated: starved")
    s.activated()
    assert s.front_end(lambda: live[0]) == (OK, "later", {})


def test_a_change_of_level_is_told_apart_from_the_level_published():
    s = ObserverStatus()
    assert s.changed(OK)                    # nothing published yet
    s.published(OK, periodic=True, rejected_total=0)
    assert not s.changed(OK) and s.changed(WARN)
