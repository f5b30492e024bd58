"""PhaseKeeper: when the observer's read timer has fallen out of its control instants' phase."""
import pytest

from wip_ros.phase_keeper import WINDOW, PhaseKeeper

P = 22_570_000
AT = 1_797_000_000_123_456_789


def test_lateness_is_against_the_nearest_phase_point():
    k = PhaseKeeper(AT, P, 800_000)
    assert k.late_ns(AT + 5 * P + 300_000) == 300_000
    assert k.late_ns(AT + 5 * P - 300_000) == -300_000
    assert k.delay_ns(AT + 5 * P - 300_000) == 300_000
    assert k.delay_ns(AT + 5 * P) == P


def test_a_timer_late_at_every_call_of_a_window_is_rephased_once_per_window():
    """The run this pins: a periodic timer made 2 ms late stays 2 ms late at every call."""
    k = PhaseKeeper(AT, P, 800_000)
    calls = [AT + i * P + 2_000_000 for i in range(1, 3 * WINDOW + 1)]
    out = [k.called(t) for t in calls]
    assert out == ([False] * (WINDOW - 1) + [True]) * 3
    assert k.rephased == 3


def test_scheduling_jitter_is_not_a_phase_error():
    """Most calls late, but one call of each window on time: the timer is in phase."""
    k = PhaseKeeper(AT, P, 800_000)
    for i in range(1, 10 * WINDOW + 1):
        late = 150_000 if i % WINDOW == 3 else 2_500_000
        assert not k.called(AT + i * P + late)
    assert k.rephased == 0


@pytest.mark.parametrize("tolerance", [-1, P // 2])
def test_a_tolerance_outside_half_a_period_is_refused(tolerance):
    with pytest.raises(ValueError):
        PhaseKeeper(AT, P, tolerance)
