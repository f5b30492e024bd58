"""Monte Carlo engine (wip_tools.mc_engine, wip-montecarlo): same trajectories as closed_loop."""
import csv
import math

import numba
import numpy as np
import pytest

from wip_core.analysis import dwell
from wip_core import params
from wip_core.harness import loop
from wip_core.sensing.sensors import SensorSuite
from wip_tools import mc_engine
from wip_tools import montecarlo
from wip_tools import montecarlo_cli

from conftest import CONFIG

# beta' = 0.05 reaches the layer near t = 50 (the paper's 0.5 needs t ~ 520).
NEAR = ["initial.beta_dot=0.05"]


def reference_loop(monkeypatch, p, duration, seed):
    """closed_loop with the core sensors drawing from RandomState(seed), the engine's stream."""
    def make(pp):
        suite = SensorSuite(pp)
        suite.rng = np.random.RandomState(seed)
        return suite
    monkeypatch.setattr(loop, "make_sensors", make)
    return loop.closed_loop(p, duration)


def test_noise_free_engine_is_closed_loop():
    p = params.load(CONFIG, ["observer.method=exact"])
    ref = loop.closed_loop(p, 700.0)
    r = mc_engine.simulate_batch(p, 7000, [1, 2], [0.01, 0.05])
    np.testing.assert_array_equal(r.final[0], ref.plant.y)
    assert r.info[0, 0] == 7000 and r.info[0, 1] == 0
    rows = np.array(ref.rows)
    for k, w in enumerate([0.01, 0.05]):
        L = dwell.visit_lengths(np.abs(rows[:, 5]) < w)
        assert (r.sums_true[0, k], r.counts_true[0, k]) == (L.sum(), L.size)
        assert L.size == 1       # the deterministic run crosses beta' = 0 once


@pytest.mark.parametrize("sets", [
    ["sensors.model=paper_relative", "sensors.error_bound=0.05"],
    ["sensors.model=paper_relative_all", "sensors.error_bound=0.05"],
    ["sensors.model=paper_additive", "sensors.error_bound=0.003"],
    ["sensors.model=paper_additive", "sensors.error_bound=0.02"],   # with rejections
    ["sensors.model=ideal"],
    ["sensors.model=paper_relative", "sensors.error_bound=0.02", "sensors.accel_definition=body",
     "model=no_beta_dot_sq"],
    ["sensors.model=paper_relative_all", "sensors.error_bound=0.02",
     "sensors.accel_definition=body", "model=no_beta_dot_sq"],
])
def test_engine_is_closed_loop_with_core_sensors_and_observer_draw_for_draw(monkeypatch, sets):
    p = params.load(CONFIG, NEAR + ["observer.method=inversion"] + sets)
    seed, widths = 7, [0.005, 0.02, 0.1]
    r = mc_engine.simulate_batch(p, 1500, [seed, seed + 1], widths)
    res = reference_loop(monkeypatch, p, 150.0, seed)
    rows = np.array(res.rows)
    # Bit for bit: the same compiled core functions in the same order.
    np.testing.assert_array_equal(r.final[0], res.plant.y)
    assert r.info[0, 2] == int(np.sum(rows[:, loop.COLUMNS.index("obs_valid")] == 0))
    assert bool(r.info[0, 1]) == res.fallen
    got_any = 0
    for k, w in enumerate(widths):
        L = dwell.visit_lengths(np.abs(rows[:, loop.COLUMNS.index("beta_dot")]) < w)
        rate = rows[:, loop.COLUMNS.index("encoder_velocity")]
        Lo = dwell.visit_lengths(np.abs(rate) < w)
        assert (r.sums_true[0, k], r.counts_true[0, k]) == (L.sum(), L.size)
        assert (r.sums_obs[0, k], r.counts_obs[0, k]) == (Lo.sum(), Lo.size)
        np.testing.assert_array_equal(r.hist_true[0, k, 1:50], np.bincount(L, minlength=201)[1:50])
        got_any += L.size
    assert got_any > 0
    if p["sensors.model"] != "ideal":
        assert not np.array_equal(r.final[0], r.final[1])   # another seed, another trajectory


def test_results_do_not_depend_on_thread_count():
    p = params.load(CONFIG, NEAR + ["observer.method=inversion", "sensors.model=paper_additive",
                                    "sensors.error_bound=0.01"])
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = mc_engine.simulate_batch(p, 800, np.arange(6), [0.01])
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = mc_engine.simulate_batch(p, 800, np.arange(6), [0.01])
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(a.final, b.final)
    np.testing.assert_array_equal(a.hist_true, b.hist_true)


@pytest.mark.parametrize("sets, name", [
    (["model=hard_horizontal"], "model"),
    (["sensors.model=datasheet"], "sensors.model"),
    (["observer.method=ukf"], "observer.method"),
    (["sensors.encoder.slip_ratio=0.1", "sensors.encoder.slip_intervals=[1.0, 2.0]"],
     "sensors.encoder.slip_intervals"),
])
def test_what_the_engine_does_not_compile_is_refused(sets, name):
    with pytest.raises(params.ParameterError) as e:
        mc_engine.simulate_batch(params.load(CONFIG, sets), 10, [1], [0.1])
    assert e.value.name == name


def test_bad_widths_and_seeds_are_refused():
    p = params.load(CONFIG)
    with pytest.raises(ValueError, match="widths"):
        mc_engine.simulate_batch(p, 10, [1], [0.0])
    with pytest.raises(ValueError, match="seeds"):
        mc_engine.simulate_batch(p, 10, [-1], [0.1])


def test_cli_writes_table_with_a_verdict_per_setting(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = montecarlo_cli.main(["--config", CONFIG, "--set", "initial.beta_dot=0.05", "--noise",
                              "relative,paper_additive", "--levels", "0.003,0.02", "--dt",
                              "0.1,0.05", "--widths", "0.01,0.05", "--trajectories", "6",
                              "--chunk", "4", "--duration", "120", "--out-dir", str(out)])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "montecarlo.csv")))
    # 2 noise models x 2 levels x 2 dt x 2 widths x (true, observed)
    assert len(rows) == 32
    assert set(rows[0]) == set(montecarlo.CSV_COLUMNS)
    for r in rows:
        assert r["agrees"] in ("yes", "no", "untestable")
        assert r["verdict"].startswith({"yes": "AGREES", "no": "DISAGREES",
                                        "untestable": "cannot"}[r["agrees"]])
        assert int(r["trajectories"]) == 6
        assert math.isclose(float(r["paper_2dt"]), 2 * float(r["dt"]))
    # Relative errors vanish at beta' = 0: the true crossing is the deterministic one, long.
    assert {r["noise"] for r in rows} == {"paper_relative", "paper_additive"}
    assert {r["observer"] for r in rows} == {"inversion"}
    rel = [r for r in rows if r["noise"] == "paper_relative" and r["source"] == "true"
           and r["dt"] == "0.1" and r["width"] == "0.05"]
    assert all(float(r["ratio_to_2dt"]) > 10 and r["agrees"] == "no" for r in rel)
    for f in ("dwell_ratio_true.png", "dwell_ratio_observed.png", "dwell_pmf.png"):
        assert (out / f).stat().st_size > 1000
    assert "| noise |" in capsys.readouterr().out


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert montecarlo_cli.main(["--config", CONFIG, "--noise", "pink",
                                "--out-dir", str(tmp_path)]) == 2
    assert "--noise" in capsys.readouterr().err
    assert montecarlo_cli.main(["--config", CONFIG, "--trajectories", "1",
                                "--out-dir", str(tmp_path)]) == 2
    assert montecarlo_cli.main(["--config", CONFIG, "--widths", "0,1",
                                "--out-dir", str(tmp_path)]) == 2


def test_grid_chunks_reassemble_in_order():
    p = params.load(CONFIG, NEAR + ["observer.method=inversion"])
    cells, res, _, _ = montecarlo.run_grid(p, ["paper_additive"], [0.01], [0.1], [0.02], 7, 60.0,
                                           chunk=3, stream=open("/dev/null", "w"))
    seeds = montecarlo.seeds_for(0, cells[0], 7)
    q = params.validate({**p, "sensors.model": "paper_additive", "sensors.error_bound": 0.01})
    whole = mc_engine.simulate_batch(q, 600, seeds, [0.02])
    np.testing.assert_array_equal(res[0].final, whole.final)


def test_dask_backend_gives_the_local_results():
    pytest.importorskip("dask.distributed")
    p = params.load(CONFIG, NEAR + ["observer.method=inversion"])
    args = (p, ["paper_additive"], [0.01], [0.1], [0.02], 5, 40.0)
    null = open("/dev/null", "w")
    _c, local, _s, _n = montecarlo.run_grid(*args, chunk=2, stream=null)
    _c, dist, _s, _n = montecarlo.run_grid(*args, chunk=2, backend="dask", stream=null)
    np.testing.assert_array_equal(local[0].final, dist[0].final)
    np.testing.assert_array_equal(local[0].hist_obs, dist[0].hist_obs)
