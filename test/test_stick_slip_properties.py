"""Invariants of the stick-slip integrator under arbitrary torque sequences (hypothesis)."""
import math

import numpy as np
from hypothesis import given, settings, strategies as st

from wip_core import params
from wip_core.dynamics.model import Plant

torques = st.lists(st.floats(-0.2, 0.2, allow_nan=False), min_size=5, max_size=60)


@settings(max_examples=60, deadline=None)
@given(us=torques, beta_dot=st.floats(-0.05, 0.05), nu=st.floats(0.0, 0.3),
       model=st.sampled_from(["paper", "no_beta_dot_sq"]))
def test_mode_and_beta_dot_agree_whatever_the_torque(us, beta_dot, nu, model):
    p = params.validate({"model": model, "nu": nu, "initial.beta_dot": beta_dot,
                         "initial.alpha": 0.01, "fall_limit": math.pi})
    pl = Plant(p)
    for u in us:
        pl.advance(u)
        y = pl.y
        assert np.all(np.isfinite(y))
        if nu > 0.0:
            if pl.mode == 0:
                assert y[4] == 0.0                       # stuck means exactly at rest
            else:
                assert y[4] * pl.mode >= 0.0            # slipping along the mode's sign
        assert pl.counts[2] == 0                         # the chattering guard never fired
    times = [t for t, _ in pl.events]
    assert times == sorted(times) and all(0.0 <= t <= pl.t + 1e-12 for t in times)
    for (t1, m1), (t2, m2) in zip(pl.events, pl.events[1:]):
        assert m1 != m2 or t1 == t2                       # each event changes the mode
