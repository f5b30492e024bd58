"""Monte Carlo engine (wip_tools.mc_engine, wip-montecarlo): same trajectories as closed_loop."""
import csv
import math

import numba
import numpy as np
import pytest

from wip_core import dwell as D
from wip_core import kernel
from wip_core import params as P
from wip_core.simulate import closed_loop
from wip_tools import mc_engine as E
from wip_tools import montecarlo as MC

from conftest import CONFIG

# beta' = 0.05 reaches the layer near t = 50 (the paper's 0.5 needs t ~ 520).
NEAR = ["initial.beta_dot=0.05"]


def test_observer_inverts_the_alpha_equation():
    rng = np.random.default_rng(2)
    for model in (kernel.PAPER, kernel.NO_BETA_DOT_SQ):
        for _ in range(200):
            alpha, b1, b2, u = rng.uniform(-0.6, 0.6), rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)
            zeta, rho, gamma = 10.0, 0.2, 1.0
            s, c = math.sin(alpha), math.cos(alpha)
            # First row of the equations of motion at z = 0 (model notes, section 1).
            a2 = gamma * s - rho * c * b2 - 2 * rho * u / zeta - (rho * s * b1 * b1 if model == kernel.PAPER else 0.0)
            got = E.observe_alpha(a2, b1, b2, u, model, zeta, rho, gamma)
            assert abs(got - alpha) < 1e-12
    assert math.isnan(E.observe_alpha(5.0, 0.0, 0.0, 0.0, kernel.PAPER, 10.0, 0.2, 1.0))


def test_noise_free_engine_is_closed_loop():
    p = P.load(CONFIG)
    ref = closed_loop(p, 700.0)
    r = E.simulate_batch(p, 7000, "relative", 0.0, [1, 2], [0.01, 0.05])
    np.testing.assert_allclose(r.final[0], ref.plant.y, rtol=0, atol=1e-10)
    assert r.info[0, 0] == 7000 and r.info[0, 1] == 0
    rows = np.array(ref.rows)
    for k, w in enumerate([0.01, 0.05]):
        L = D.visit_lengths(D.in_layer(rows[:, 5], w))
        assert (r.sums_true[0, k], r.counts_true[0, k]) == (L.sum(), L.size)
        assert L.size == 1       # the deterministic run crosses beta' = 0 once


@pytest.mark.parametrize("noise, level", [("relative", 0.05), ("additive", 0.003),
                                          ("gaussian", 0.005), ("additive", 0.01)])
def test_engine_matches_closed_loop_draw_for_draw(noise, level):
    p = P.load(CONFIG, NEAR)
    seed, widths = 7, [0.005, 0.02, 0.1]
    r = E.simulate_batch(p, 1500, noise, level, [seed, seed + 1], widths)
    ob = E.PythonNoisyObserver(p, noise, level, seed)
    res = closed_loop(p, 150.0, observer=ob)
    np.testing.assert_allclose(r.final[0], res.plant.y, rtol=0, atol=1e-9)
    assert r.info[0, 2] == ob.rejected
    assert bool(r.info[0, 1]) == res.fallen
    rows = np.array(res.rows)
    got_any = 0
    for k, w in enumerate(widths):
        L = D.visit_lengths(D.in_layer(rows[:, 5], w))
        Lo = D.visit_lengths(D.in_layer(np.array(ob.b1), w))
        assert (r.sums_true[0, k], r.counts_true[0, k]) == (L.sum(), L.size)
        assert (r.sums_obs[0, k], r.counts_obs[0, k]) == (Lo.sum(), Lo.size)
        np.testing.assert_array_equal(r.hist_true[0, k, 1:50], np.bincount(L, minlength=201)[1:50])
        got_any += L.size
    assert got_any > 0
    # The second seed is another trajectory.
    assert not np.array_equal(r.final[0], r.final[1]) or level == 0


def test_results_do_not_depend_on_thread_count():
    p = P.load(CONFIG, NEAR)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = E.simulate_batch(p, 800, "additive", 0.01, np.arange(6), [0.01])
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = E.simulate_batch(p, 800, "additive", 0.01, np.arange(6), [0.01])
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(a.final, b.final)
    np.testing.assert_array_equal(a.hist_true, b.hist_true)


def test_bad_settings_are_refused():
    p = P.load(CONFIG)
    with pytest.raises(ValueError, match="noise model"):
        E.simulate_batch(p, 10, "pink", 0.1, [1], [0.1])
    with pytest.raises(ValueError, match="relative noise"):
        E.simulate_batch(p, 10, "relative", 1.5, [1], [0.1])
    with pytest.raises(ValueError, match="widths"):
        E.simulate_batch(p, 10, "relative", 0.1, [1], [0.0])
    with pytest.raises(ValueError, match="soft-surface"):
        E.simulate_batch(P.load(CONFIG, ["model=hard_horizontal"]), 10, "relative", 0.1, [1], [0.1])


def test_cli_writes_table_with_a_verdict_per_setting(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = MC.main(["--config", CONFIG, "--set", "initial.beta_dot=0.05", "--noise",
                  "relative,additive", "--levels", "0.003,0.02", "--dt", "0.1,0.05",
                  "--widths", "0.01,0.05", "--trajectories", "6", "--chunk", "4",
                  "--duration", "120", "--out-dir", str(out)])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "montecarlo.csv")))
    # 2 noise models x 2 levels x 2 dt x 2 widths x (true, observed)
    assert len(rows) == 32
    assert set(rows[0]) == set(MC.CSV_COLUMNS)
    for r in rows:
        assert r["agrees"] in ("yes", "no", "untestable")
        assert r["verdict"].startswith({"yes": "AGREES", "no": "DISAGREES",
                                        "untestable": "cannot"}[r["agrees"]])
        assert int(r["trajectories"]) == 6
        assert math.isclose(float(r["paper_2dt"]), 2 * float(r["dt"]))
    # Relative errors vanish at beta' = 0: the true crossing is the deterministic one, long.
    rel = [r for r in rows if r["noise"] == "relative" and r["source"] == "true"
           and r["dt"] == "0.1" and r["width"] == "0.05"]
    assert all(float(r["ratio_to_2dt"]) > 10 and r["agrees"] == "no" for r in rel)
    for f in ("dwell_ratio_true.png", "dwell_ratio_observed.png", "dwell_pmf.png"):
        assert (out / f).stat().st_size > 1000
    assert "| noise |" in capsys.readouterr().out


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert MC.main(["--config", CONFIG, "--noise", "pink", "--out-dir", str(tmp_path)]) == 2
    assert "--noise" in capsys.readouterr().err
    assert MC.main(["--config", CONFIG, "--trajectories", "1", "--out-dir", str(tmp_path)]) == 2
    assert MC.main(["--config", CONFIG, "--widths", "0,1", "--out-dir", str(tmp_path)]) == 2


def test_grid_chunks_reassemble_in_order():
    p = P.load(CONFIG, NEAR)
    cells, res, _, _ = MC.run_grid(p, ["additive"], [0.01], [0.1], [0.02], 7, 60.0, chunk=3,
                                   stream=open("/dev/null", "w"))
    seeds = MC.seeds_for(0, cells[0], 7)
    whole = E.simulate_batch(P.validate(dict(p)), 600, "additive", 0.01, seeds, [0.02])
    np.testing.assert_array_equal(res[0].final, whole.final)
