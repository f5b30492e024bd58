"""The core's numba cache is keyed by all of its sources (compiled.jit): numba itself checks a
cached function against its own file only, and the compiled loops call across files."""
import os
import shutil
import subprocess
import sys
import time

import numba

from wip_core.compiled import jit

from conftest import CONFIG

HERE = os.path.dirname(os.path.abspath(__file__))


def test_the_key_changes_with_any_core_source_and_only_then(tmp_path):
    root = tmp_path / "wip_core"
    shutil.copytree(jit.PACKAGE, root,
                    ignore=shutil.ignore_patterns("__pycache__"))
    k0 = jit.source_key(str(root))
    assert jit.source_key(str(root)) == k0
    (root / "__pycache__").mkdir()
    (root / "__pycache__" / "x.py").write_text("# not a source\n")
    assert jit.source_key(str(root)) == k0
    with open(root / "estimation" / "inversion.py", "a") as f:
        f.write("\n")
    k1 = jit.source_key(str(root))
    assert k1 != k0
    d, own = jit.cache_dir(str(root), environ={})
    assert own and d == str(root / "__pycache__" / (jit.PREFIX + k1))
    d, own = jit.cache_dir(str(root), environ={"NUMBA_CACHE_DIR": str(tmp_path / "c")})
    assert not own and d == str(tmp_path / "c" / "wip_core" / (jit.PREFIX + k1))


def test_only_the_trees_old_caches_are_pruned(tmp_path):
    keep = tmp_path / (jit.PREFIX + "now")
    names = [jit.PREFIX + "old", jit.PREFIX + "recent", "other-old"]
    for d in [keep, *(tmp_path / n for n in names)]:
        d.mkdir()
    for n in (jit.PREFIX + "old", "other-old"):
        t = time.time() - jit.STALE_AFTER_S - 60
        os.utime(tmp_path / n, (t, t))
    jit.prune(str(tmp_path), str(keep))
    assert sorted(os.listdir(tmp_path)) == sorted([keep.name, jit.PREFIX + "recent", "other-old"])


def test_numba_caches_the_core_there():
    from wip_core.dynamics import kernel
    assert numba.config.CACHE_DIR == jit.CACHE_DIR
    kernel.surface_z(0.3, kernel.Z_CONSTANT, 0.01)
    assert any(f.startswith("kernel.surface_z") for _d, _s, fs in os.walk(jit.CACHE_DIR)
               for f in fs)


def test_an_edited_callee_reaches_its_cached_caller(tmp_path):
    """A cached caller in one file, its inlined callee in kernel.py edited: the edit is used.

    kalman.state_accel inlines kernel.slip_accel as fastloop.run inlines the kernel (numba
    alone would load state_accel as compiled against the old kernel.py); it compiles in
    seconds where fastloop.run takes a minute.
    """
    root = tmp_path / "src"
    shutil.copytree(jit.PACKAGE, root / "wip_core",
                    ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import sys; sys.path.insert(0, sys.argv[1])\n"
            "import numpy as np\n"
            "from wip_core import params as P\n"
            "from wip_core.dynamics.model import MODEL_CODES, surface_arrays\n"
            "from wip_core.estimation.kalman import state_accel\n"
            f"p = P.load({CONFIG!r})\n"
            "x = np.array([0.1, 0.2, 0.05, 0.0, 3.0])   # alpha, alpha', u, beta, beta'\n"
            "add, bdd, z = state_accel(x, MODEL_CODES[p['model']], p['zeta'], p['rho'], "
            "p['nu'], p['gamma'], *surface_arrays(p))\n"
            "print(repr(add), repr(bdd))\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}

    def accel():
        out = subprocess.run([sys.executable, "-c", code, str(root)], env=env, check=True,
                             capture_output=True, text=True, timeout=600).stdout
        return out.split()[-2:]
    before = accel()
    assert before == accel()                # loaded from the cache: the same
    kernel = root / "wip_core" / "dynamics" / "kernel.py"
    src = kernel.read_text()
    # gamma (g/l scale of gravity) 1 % larger in the slipping equations: other accelerations.
    edited = src.replace("r1 = gamma * math.sin(alpha)", "r1 = 1.01 * gamma * math.sin(alpha)")
    assert edited != src
    kernel.write_text(edited)
    assert accel() != before


def test_numba_loads_without_coverage_and_coverage_still_imports():
    probe = ("import sys\nfrom wip_core.compiled import jit\njit.njit(lambda x: x)(1)\n"
             "before = 'coverage' in sys.modules\nimport coverage\n"
             "from numba.misc import coverage_support\n"
             "print(before, coverage.__name__, coverage_support.coverage_available)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=120)
    assert r.stdout.split() == ["False", "coverage", "False"], r.stdout + r.stderr[-2000:]
    # Under a coverage run (coverage imported first) numba reports to it as before.
    probe = ("import coverage\nfrom wip_core.compiled import jit\njit.njit(lambda x: x)(1)\n"
             "from numba.misc import coverage_support\n"
             "print(coverage_support.coverage_available)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=120)
    assert r.stdout.split() == ["True"], r.stdout + r.stderr[-2000:]
