"""The core's numba cache is keyed by all of its sources (wip_core.jit): numba itself checks a
cached function against its own file only, and the compiled loops call across files."""
import os
import shutil
import subprocess
import sys
import time

import numba

from wip_core import jit

from conftest import CONFIG

HERE = os.path.dirname(os.path.abspath(__file__))


def test_the_key_changes_with_any_core_source_and_only_then(tmp_path):
    root = tmp_path / "wip_core"
    shutil.copytree(os.path.dirname(jit.__file__), root,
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
    from wip_core import kernel
    assert numba.config.CACHE_DIR == jit.CACHE_DIR
    kernel.surface_z(0.3, kernel.Z_CONSTANT, 0.01)
    assert any(f.startswith("kernel.surface_z") for _d, _s, fs in os.walk(jit.CACHE_DIR)
               for f in fs)


def test_an_edited_callee_reaches_its_cached_caller(tmp_path):
    """fastloop.run compiled and cached, then kernel.py edited: the next run uses the edit."""
    root = tmp_path / "src"
    shutil.copytree(os.path.dirname(jit.__file__), root / "wip_core",
                    ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import sys; sys.path.insert(0, sys.argv[1])\n"
            "from wip_core import params as P, fastloop\n"
            f"p = P.load({CONFIG!r}, ['observer.method=exact', 'sensors.model=ideal'])\n"
            "print(repr(fastloop.simulate(p, 2.0).rows[-1][2]))\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}

    def alpha_end():
        out = subprocess.run([sys.executable, "-c", code, str(root)], env=env, check=True,
                             capture_output=True, text=True, timeout=600).stdout
        return float(out.split()[-1])
    before = alpha_end()
    kernel = root / "wip_core" / "kernel.py"
    src = kernel.read_text()
    # gamma (g/l scale of gravity) 1 % larger in the slipping equations: another trajectory.
    edited = src.replace("r1 = gamma * math.sin(alpha)", "r1 = 1.01 * gamma * math.sin(alpha)")
    assert edited != src
    kernel.write_text(edited)
    assert alpha_end() != before
