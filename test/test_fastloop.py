"""The compiled closed loop (harness.fastloop) is closed_loop bit for bit where it runs."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from wip_core.harness import fastloop
from wip_core.harness import loop
from wip_core import params
from wip_core.harness import simulate

from conftest import CONFIG, ROOT

NEAR = ["initial.beta_dot=0.05"]      # the wheel reaches rest near t = 50
CASES = [
    ([], 150.0),                                                   # exact, paper_relative
    (["sensors.model=ideal"], 100.0),
    (["observer.method=inversion"], 150.0),
    (["observer.method=small_angle", "seed=4"], 150.0),
    # the stick layer: breakaways, clipped estimates, rejections (no root)
    (["observer.method=inversion", "sensors.model=paper_additive", "sensors.error_bound=0.01",
      "observer.stick_threshold=0.03"] + NEAR, 120.0),
    (["observer.method=small_angle", "sensors.model=paper_additive",
      "observer.stick_threshold=0.03", "observer.integral=formula"] + NEAR, 120.0),
    (["observer.method=inversion", "sensors.model=paper_relative_all",
      "sensors.error_bound=0.02", "sensors.accel_definition=body", "model=no_beta_dot_sq",
      "seed=2"], 100.0),
    (["observer.method=inversion", "observer.integral=formula", "sensors.error_bound=0.02"],
     100.0),
    (["observer.method=inversion", "model=hard_horizontal"], 100.0),
    (["model=hard_inclined", "surface.z0=0.05", "sensors.model=paper_additive"], 100.0),
    (["observer.method=inversion", "surface.kind=sinusoid", "surface.amplitude=0.02",
      "surface.wavenumber=0.5"], 100.0),
    (["observer.method=inversion", "surface.kind=piecewise", "surface.breaks=[5.0]",
      "surface.values=[0.0, 0.03]"], 100.0),
    (["observer.method=inversion", "sensors.encoder.slip_ratio=0.1",
      "sensors.encoder.slip_intervals=[10.0, 20.0, 30.0, 31.0]"], 60.0),
    (["torque_limit=0.05", "sensors.model=paper_additive", "dt=0.05", "seed=3"], 60.0),
    (["observer.method=inversion", "k1=-1.7", "sensors.model=paper_additive"], 100.0),  # falls
    (["k1=-1.7"], 100.0),                                                                # falls
    (["observer.method=inversion", "sensors.model=ideal", "observer.stick_threshold=0.03"]
     + NEAR, 120.0),
]


def text(rows) -> list[str]:
    return [loop.format_row(r) for r in rows]


def same_plant(a, b) -> None:
    assert a.y.tobytes() == b.y.tobytes()
    assert (a.periods, a.t, a.mode, a.u) == (b.periods, b.t, b.mode, b.u)
    assert list(a.counts[:3]) == list(b.counts[:3])
    assert a.events == b.events


@pytest.mark.parametrize("sets, duration", CASES)
def test_compiled_loop_is_closed_loop_bit_for_bit(sets, duration):
    p = params.load(CONFIG, sets)
    assert fastloop.uncovered(p) is None
    fast = fastloop.simulate(p, duration)
    ref = loop.closed_loop(p, duration)
    assert fast is not None
    assert fast.fallen == ref.fallen
    assert text(fast.rows) == text(ref.rows)
    same_plant(fast.plant, ref.plant)
    assert [isinstance(v, int) for v in fast.rows[0]] == [isinstance(v, int) for v in ref.rows[0]]


def test_the_steps_compile_the_parts_own_functions():
    """The compiled steps call the objects' own arithmetic, not a copy of it."""
    from wip_core.control import pid
    from wip_core.dynamics import model
    from wip_core.estimation import base
    from wip_core.sensing import sensors
    for step, part in ((fastloop._pid_step, pid.pid_step),
                       (fastloop._is_fallen, model.is_fallen),
                       (fastloop._encoder_count, sensors.encoder_count),
                       (fastloop._paper_errors, sensors.paper_errors),
                       (fastloop._gyro_seed, base.gyro_seed),
                       (fastloop._contact_hypothesis, base.contact_hypothesis),
                       (fastloop._integral_step, base.integral_step)):
        assert getattr(step, "py_func", step) is part


def test_the_python_source_gives_the_compiled_rows():
    for sets, duration in (CASES[4], CASES[5], CASES[12]):
        p = params.load(CONFIG, sets)
        a, b = fastloop.simulate(p, duration), fastloop.simulate(p, duration, jit=False)
        assert a.table.tobytes() == b.table.tobytes()
        same_plant(a.plant, b.plant)


CHILD = """
import json, sys
from wip_core.harness import fastloop
from wip_core import params
p = params.load(sys.argv[1], json.loads(sys.argv[2]))
r = fastloop.simulate(p, float(sys.argv[3]))
sys.stdout.write(r.table.tobytes().hex())
"""


@pytest.mark.parametrize("case", [0, 4, 5])
def test_run_interpreted_whole_gives_the_compiled_rows(case):
    """NUMBA_DISABLE_JIT=1: every function of the loop run by the interpreter."""
    sets, _ = CASES[case]
    duration = 8.0
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", CHILD, CONFIG, json.dumps(sets), str(duration)],
                         env=env, capture_output=True, text=True, timeout=300, check=True)
    compiled = fastloop.simulate(params.load(CONFIG, sets), duration)
    assert bytes.fromhex(out.stdout) == compiled.table.tobytes()


@pytest.mark.parametrize("sets", [["observer.method=ukf"], ["observer.method=ekf"],
                                  ["sensors.timing=drivers", "observer.method=inversion"],
                                  ["sensors.model=datasheet", "observer.method=inversion"]])
def test_what_it_does_not_cover_is_left_to_closed_loop(sets):
    p = params.load(CONFIG, sets)
    assert fastloop.uncovered(p) is not None
    assert fastloop.simulate(p, 1.0) is None


def test_a_reading_the_front_end_would_hold_stops_it():
    """Diverging: a non-finite reading, which the fusion front end replaces by older values.

    Without a torque limit: the finite default keeps this loop's readings finite.
    """
    p = params.load(CONFIG, ["observer.method=small_angle", "sensors.model=paper_additive",
                             "sensors.error_bound=0.2", "seed=4", "torque_limit=0"])
    assert fastloop.uncovered(p) is None
    assert fastloop.simulate(p, 30.0) is None
    ref = loop.closed_loop(p, 30.0)
    # The general loop ends it as a fall once the plant's state blows up (no row of it).
    assert ref.fallen and not all(math.isfinite(v) for v in ref.plant.y)
    assert all(math.isfinite(v) for r in ref.rows for v in r[:8])


def test_table_and_rows_are_written_as_format_row_writes_them(tmp_path):
    p = params.load(CONFIG, CASES[4][0])
    res = fastloop.simulate(p, 60.0)
    t = res.table.copy()
    t[3, 2], t[4, 2], t[5, 3], t[6, 4], t[7, 5] = -0.0, math.inf, -math.inf, math.nan, 1e16
    t[8, 6] = -np.nan
    t[9:18, 2] = [5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 1e-05, 0.0001,
                  9999999999999998.0, 1e22, 123456789012345680.0, 0.30000000000000004]
    t[9:12, loop.COLUMNS.index("contact")] = [-3.0, 2.0 ** 53, -(2.0 ** 62)]
    t[:, loop.COLUMNS.index("slip_statistic")] = 0.5
    rows = fastloop.TableResult(t, res.plant, False, 0).rows
    expect = ",".join(loop.COLUMNS) + "\n" + "".join(loop.format_row(r) + "\n" for r in rows)
    loop.write_table(str(tmp_path / "a.csv"), t, fastloop.INT_COLUMNS)
    loop.write_csv(str(tmp_path / "b.csv"), rows)
    assert (tmp_path / "a.csv").read_text() == expect
    assert (tmp_path / "b.csv").read_text() == expect
    loop.write_csv(str(tmp_path / "c.csv"), [])
    assert (tmp_path / "c.csv").read_text() == ",".join(loop.COLUMNS) + "\n"


def edge_values() -> list[float]:
    """Values where repr's layout or Ryu's rarer branches decide the text."""
    out = [0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e-05, 1e-4, 1e+16, 1e15,
           9999999999999998.0, 1234567890123456.8, 5e-324, 2.225073858507201e-308,
           2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 0.30000000000000004,
           1e22, 1e23, 2.0 ** 53 + 2, 123456789012345675000.0, 9.999999999999999e-05]
    for v in [2.0 ** k for k in range(-1074, 1024, 7)] + [float(f"1e{k}") for k in
                                                          range(-323, 309)]:
        out += [v, -v, float(np.nextafter(v, math.inf)), float(np.nextafter(v, -math.inf))]
    out += [k / 2.0 ** j for k in range(-40, 41) for j in range(0, 60, 3)]
    out += [float(k) for k in range(-2000, 2000, 7)]
    return out


def test_the_compiled_repr_is_repr(tmp_path):
    """write_table's float text against repr: random bits, scaled, short and edge values."""
    rng = np.random.default_rng(7)
    ncol, rows = len(loop.COLUMNS), 4000
    k = ncol * rows
    short = [float(f"{int(rng.integers(1, 10 ** int(d)))}e{int(e)}")
             for d, e in zip(rng.integers(1, 18, k), rng.integers(-340, 310, k))]
    edge = edge_values()
    sets = [rng.integers(0, 2 ** 64, size=k, dtype=np.uint64).view(np.float64),
            rng.standard_normal(k) * 10.0 ** rng.integers(-25, 25, k),
            np.array(short) * rng.choice([-1.0, 1.0], k),
            np.array(edge + [0.5] * (-len(edge) % ncol))]
    for values in sets:
        t = np.asarray(values, float).reshape(-1, ncol)
        loop.write_table(str(tmp_path / "a.csv"), t)
        lines = (tmp_path / "a.csv").read_text().split("\n")
        assert lines[1:-1] == [",".join(map(repr, r)) for r in t.tolist()]
        assert lines[-1] == ""


WRITE_CHILD = """
import sys
import numpy as np
from wip_core.harness import loop
loop.write_table(sys.argv[1], np.load(sys.argv[2]), (7, 15))
"""


def test_write_table_without_the_compiler_writes_the_same_bytes(tmp_path):
    """NUMBA_DISABLE_JIT=1: repr writes the table."""
    edge = edge_values()[:26 * 40]
    t = np.array(edge + [1.0] * (-len(edge) % 26)).reshape(-1, 26)
    t[:, [7, 15]] = np.arange(2 * len(t)).reshape(-1, 2) - 30
    np.save(tmp_path / "t.npy", t)
    loop.write_table(str(tmp_path / "a.csv"), t, (7, 15))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", WRITE_CHILD, str(tmp_path / "b.csv"),
                    str(tmp_path / "t.npy")], env=env, timeout=300, check=True)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


@pytest.mark.parametrize("sets", [["observer.method=inversion", "seed=5"],
                                  ["observer.method=ukf"]])
def test_wip_simulate_writes_closed_loops_bytes(tmp_path, capsys, sets):
    args = ["--config", CONFIG, "--duration", "30", "--out", str(tmp_path / "a.csv")]
    for s in sets:
        args += ["--set", s]
    assert simulate.main(args) == 0
    ref = loop.closed_loop(params.load(CONFIG, sets), 30.0)
    loop.write_csv(str(tmp_path / "b.csv"), [tuple(r) for r in ref.rows])
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert "wrote" in capsys.readouterr().out


def test_the_monte_carlo_engine_runs_this_loop():
    src = open(os.path.join(ROOT, "src", "wip_tools", "wip_tools", "mc_engine.py")).read()
    assert "fastloop.run(" in src and "def read_sensors" not in src and "def invert" not in src
