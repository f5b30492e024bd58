#!/usr/bin/env bash
# The whole suite (run by ./run-tests.sh inside its network namespace): the tests that are not
# marked serial three at a time (pytest-xdist; they wait for processes and DDS a fifth of the
# time, so on two cores three workers keep both busy), then the serial ones alone. Exit 0 only
# if both passed; the wall time of each part and of the whole is printed.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
py="$root/.venv/bin/python"
# The host's speed moves by half within a day: a pure-Python loop timed before and after lets
# suite times of different hours be compared (0.8-1.1 s on a fast hour here, 1.3-1.5 s slow).
probe() {
  "$py" -c "import time; t = time.perf_counter(); sum(i * i for i in range(10**7)); print(f'{time.perf_counter() - t:.2f} s')"
}
speed0=$(probe)
# -p no:rerunfailures: that plugin (a colcon dependency) serves its xdist socket on the
# controller's loopback, which the workers' own namespaces cannot reach.
t0=$SECONDS
"$py" -m pytest -q -n 3 --dist worksteal -p no:rerunfailures --durations=15 -m "not serial" test "$@"
rc1=$?
t1=$SECONDS
"$py" -m pytest -q --durations=10 -m serial test "$@"
rc2=$?
echo "suite: parallel part $((t1 - t0)) s (exit $rc1), serial part $((SECONDS - t1)) s (exit $rc2), whole $((SECONDS - t0)) s; speed probe $speed0 before, $(probe) after"
# 5 = nothing collected (a -k or -m that selects only one part's tests)
if [ "$rc1" = 5 ] && [ "$rc2" = 5 ]; then exit 5; fi
[[ "$rc1" =~ ^(0|5)$ ]] && [[ "$rc2" =~ ^(0|5)$ ]]
