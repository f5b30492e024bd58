"""wip-simulate and wip-plot as a user runs them."""
import csv
import os
import subprocess
import sys

from conftest import CONFIG, ROOT

BIN = os.path.dirname(sys.executable)


def run(*args, cwd):
    return subprocess.run([os.path.join(BIN, args[0]), *args[1:]], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_same_seed_same_file_byte_for_byte(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for out in (a, b):
        r = run("wip-simulate", "--config", CONFIG, "--duration", "50", "--seed", "3",
                "--out", str(out), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    assert a.read_bytes() == b.read_bytes()
    with open(a) as fh:
        head = next(csv.reader(fh))
    for col in ("t", "A", "alpha", "alpha_dot", "beta", "beta_dot", "u", "contact",
                "alpha_obs", "alpha_dot_obs", "A_obs", "u_obs"):
        assert col in head
    assert "fallen=no" in r.stdout


def test_overrides_apply_and_bad_ones_are_refused(tmp_path):
    out = tmp_path / "o.csv"
    r = run("wip-simulate", "--config", CONFIG, "--duration", "1", "--set", "dt=0.05",
            "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = list(csv.reader(open(out)))
    assert float(rows[2][0]) == 0.05
    r = run("wip-simulate", "--config", CONFIG, "--set", "h=0.5", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 2 and "'h'" in r.stderr and "dt" in r.stderr


def test_default_config_is_found_from_the_project_root(tmp_path):
    r = run("wip-simulate", "--duration", "1", "--out", str(tmp_path / "d.csv"), cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_plot_writes_both_figures(tmp_path):
    out = tmp_path / "p.csv"
    assert run("wip-simulate", "--config", CONFIG, "--duration", "20", "--out", str(out),
               cwd=tmp_path).returncode == 0
    r = run("wip-plot", str(out), "--out-dir", str(tmp_path / "fig"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name in ("p_alpha.png", "p_phase.png"):
        png = tmp_path / "fig" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    r = run("wip-plot", str(bad), cwd=tmp_path)
    assert r.returncode == 2 and "no column" in r.stderr


def test_output_folders_are_created_and_failures_are_one_line(tmp_path):
    """The README's first headless command in a fresh folder (out/ does not exist yet); a
    missing parameter file or an unwritable path: one line naming it, exit 2, no traceback."""
    r = run("wip-simulate", "--config", CONFIG, "--duration", "5", "--out", "out/paper.csv",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "paper.csv").exists()
    for args, what in ((("wip-simulate", "--config", "nope.yaml", "--duration", "1"), "nope.yaml"),
                       (("wip-simulate", "--config", CONFIG, "--duration", "1", "--out",
                         "/proc/no/x.csv"), "/proc/no/x.csv"),
                       (("wip-montecarlo", "--config", CONFIG, "--out-dir", "/proc/no",
                         "--levels", "0.003", "--trajectories", "2"), "/proc/no")):
        r = run(*args, cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert what in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
