"""The style checks ament_python packages run in their tests (ament_flake8, ament_pep257), on
every package, the tests and the benchmarks: flake8 (pycodestyle + pyflakes) at ament's line
length of 99, and pydocstyle with the pep257 convention and ament's ignores (missing
docstrings, D203/D212/D404). ament's flake8 plugins for quotes and import order are not
applied: this code base uses double quotes throughout."""
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATHS = ["src", "test", "benchmarks"]


def run(*argv):
    return subprocess.run([sys.executable, "-m", *argv, *PATHS], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_flake8():
    pytest.importorskip("flake8")
    r = run("flake8", "--max-line-length=99", "--extend-ignore=W503,W504",
            "--exclude=__pycache__,build,install,log")
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]


def test_pep257():
    pytest.importorskip("pydocstyle")
    r = run("pydocstyle", "--convention=pep257",
            "--add-ignore=D100,D101,D102,D103,D104,D105,D106,D107,D404")
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
