#!/usr/bin/env bash
# The whole suite (run by ./run-tests.sh inside its network namespace), in two parts:
#  1. the tests marked neither serial nor long, three at a time (pytest-xdist; they wait for
#     processes and DDS a fifth of the time, so on two cores three workers keep both busy);
#  2. the serial ones (wall-clock timing) alone, and beside them the long ones (cold compiles:
#     CPU work without a wall-clock claim) two at a time at the idle scheduling class
#     (SCHED_IDLE): a realtime test that wakes takes the CPU from them at once, so they use
#     only what the serial tests leave idle (about 1.1 of the 2 cores here).
# Exit 0 only if every part passed; the wall time of each part and of the whole is printed.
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
"$py" -m pytest -q -n 3 --dist worksteal -p no:rerunfailures --durations=15 \
    -m "not serial and not long" test "$@"
rc1=$?
t1=$SECONDS
idle=(chrt --idle 0)
"${idle[@]}" true 2>/dev/null || idle=(nice -n 19)
long_log=$(mktemp)
"${idle[@]}" "$py" -m pytest -q -n 2 -p no:rerunfailures --durations=5 \
    -m "long and not serial" test "$@" > "$long_log" 2>&1 &
long=$!
"$py" -m pytest -q --durations=10 -m serial test "$@"
rc2=$?
t2=$SECONDS
wait "$long"
rc3=$?
echo "--- the long tests, run beside the serial ones:"
cat "$long_log" && rm -f "$long_log"
echo "suite: parallel part $((t1 - t0)) s (exit $rc1), serial part $((t2 - t1)) s (exit $rc2), long tests beside it $((SECONDS - t1)) s (exit $rc3), whole $((SECONDS - t0)) s; speed probe $speed0 before, $(probe) after"
# 5 = nothing collected (a -k or -m that selects only one part's tests)
if [ "$rc1" = 5 ] && [ "$rc2" = 5 ] && [ "$rc3" = 5 ]; then exit 5; fi
[[ "$rc1" =~ ^(0|5)$ ]] && [[ "$rc2" =~ ^(0|5)$ ]] && [[ "$rc3" =~ ^(0|5)$ ]]
