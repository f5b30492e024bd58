"""A diverging observer must not reach the plant as a torque that blows the state up: the
default torque_limit is finite, and the loop with an estimate running away stays finite."""
import math

import pytest

from wip_core.harness import loop
from wip_core import params
from wip_core.estimation import Estimate

from conftest import CONFIG


class Diverging:
    """The true state plus an error growing as e^(2t): a filter that has lost the state."""

    needs_truth = True
    takes_command = sequential = False
    slip = None

    def reset(self):
        pass

    def command(self, u):
        pass

    def update(self, s):
        e = 1e-3 * math.exp(2.0 * s.t)
        return Estimate(s.alpha + e, s.alpha_dot + e, 0.0, None, True)


def test_the_default_torque_limit_is_finite_and_above_what_the_default_run_commands():
    p = params.load(CONFIG)
    assert p["torque_limit"] == params.defaults()["torque_limit"] == 1.0
    r = loop.closed_loop(dict(p, torque_limit=0.0), 20.0)
    assert 0.0 < max(abs(row[6]) for row in r.rows) < p["torque_limit"]


def test_a_diverging_observer_spins_the_wheel_up_at_a_bounded_rate_not_blowing_up():
    p = params.load(CONFIG)
    r = loop.closed_loop(p, 30.0, Diverging())
    assert all(math.isfinite(v) for row in r.rows for v in row[:8])
    assert max(abs(row[6]) for row in r.rows) == pytest.approx(p["torque_limit"])
    # The wheel is driven with at most the limit: its rate grows no faster than linearly.
    assert max(abs(row[5]) for row in r.rows) < 10.0 * p["torque_limit"] * 30.0
    # Without a limit the same observer's torque grows with its error until the state blows up.
    r = loop.closed_loop(dict(p, torque_limit=0.0), 30.0, Diverging())
    assert r.fallen and not max(abs(row[6]) for row in r.rows) < 100.0
