"""./run-demo.sh and its closing summary.

The full demo (t = 0..2500, both reversals, a 40-trajectory Monte Carlo) takes about two
minutes and is not run here. What is: the summary's reading of stops and reversals and of
the Monte Carlo's verdicts (no ROS), and the whole script end to end on a short run from a
cold compile cache (WIP_DEMO_DURATION and the Monte Carlo's size from the environment; inside
the private network namespace, ./run-tests.sh test/test_demo.py).
"""
import csv
import os
import subprocess
import sys

import pytest

from ros_util import ROOT, needs_netns, ros_env
from wip_tools.demo_summary import Stop, mc_lines, wheel_stops


def test_stops_and_reversals_from_the_contact_mode():
    t = [0.1 * i for i in range(12)]
    #      rolling +       stuck     rolling -   flips to +   stuck to the end
    c = [1, 1, 1, 0, 0, 0, -1, -1, 1, 1, 0, 0]
    stops = wheel_stops(t, c)
    assert stops == [Stop(pytest.approx(0.3), pytest.approx(0.6), 1, -1),
                     Stop(pytest.approx(0.8), pytest.approx(0.8), -1, 1),
                     Stop(pytest.approx(1.0), None, 1, 0)]
    assert [s.reversed for s in stops] == [True, True, False]
    assert "reverses: it rolls backwards from t = 0.6" in stops[0].words()
    assert "still stuck" in stops[2].words()
    # Stuck from the start is no stop; a stop followed by rolling on is no reversal.
    rest = wheel_stops([0, 1, 2, 3, 4, 5], [0, 0, 1, 0, 1, 1])
    assert len(rest) == 1 and not rest[0].reversed


def _row(noise, agrees, ratio, level="0.003", width="0.02"):
    return {"noise": noise, "level": level, "dt": "0.05", "width": width, "source": "true",
            "fallen": "0", "trajectories": "40", "agrees": agrees, "ratio_to_2dt": ratio,
            "verdict": f"{'AGREES' if agrees == 'yes' else 'DISAGREES'} with 2 dt: ...",
            "law_agrees": "yes", "predicted_mean_time": "0.1"}


def test_monte_carlo_verdicts_in_words():
    rows = [_row("paper_relative", "no", "103"), _row("paper_relative", "no", "262"),
            _row("paper_additive", "no", "4.1"), _row("paper_additive", "yes", "1.02", "0.02")]
    text = "\n".join(mc_lines(rows))
    assert "relative errors: 2 dt fails in all 2 testable rows" in text
    assert "additive errors: 2 dt holds in 1 of 2 testable rows (b = 0.02, dt = 0.05" in text
    assert text.count("with 2 dt") == 4


@pytest.mark.long
@needs_netns
def test_the_demo_runs_end_to_end_on_a_short_run(tmp_path):
    out = tmp_path / "demo"
    env = ros_env()
    # From a cold compile cache, whatever ran before: the set-up step (wip-compile) fills it.
    env.update(WIP_DEMO_OUT=str(out), WIP_DEMO_DURATION="30", WIP_DEMO_MC_TRAJECTORIES="4",
               WIP_DEMO_MC_DURATION="60", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    r = subprocess.run(["bash", os.path.join(ROOT, "run-demo.sh")], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "wip-compile: done" in r.stderr + r.stdout
    assert "compiling the core's numba code" not in r.stdout + r.stderr   # no node compiled
    # and wip-simulate finds its compiled loop and CSV writer there too
    probe = ("import sys\nfrom wip_core.compiled import jit\n"
             "from wip_core.harness import simulate\n"
             "code = simulate.main(['--duration', '1', '--out', sys.argv[1]])\n"
             "print(code, jit.cache_misses())\n")
    q = subprocess.run([sys.executable, "-c", probe, str(tmp_path / "s.csv")], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=300)
    assert q.stdout.split()[-2:] == ["0", "0"], q.stdout + q.stderr
    log = (out / "demo.log").read_text()
    summary = (out / "summary.txt").read_text()
    assert summary.strip() in log.replace("\r", "")
    assert "What the demo showed" in summary and "the wheel never stops in t <= 30" in summary
    assert "/wip/markers: 68 MarkerArrays" in summary          # floor(30 T 10) + 1
    assert "docs/foxglove-layout.json" in summary
    with open(out / "mc" / "montecarlo.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["noise"] for r in rows} == {"paper_relative", "paper_additive"}
    assert all("2 dt" in r["verdict"] for r in rows)
    # The log has dwell rows with a verdict (wip-analyze's and the Monte Carlo's tables).
    assert "| 2 dt? |" in log and "2 dt" in summary
    assert (out / "bag" / "metadata.yaml").exists() and (out / "trace.csv").exists()
