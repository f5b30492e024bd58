#!/usr/bin/env bash
# The main job, in about two minutes here: the paper's observed closed loop over DDS (plant,
# observer and PID nodes in lockstep, in a private network namespace) for the whole loop,
# t = 0..2500: the wheel stops near t = 523 and reverses, stops near t = 2372 and reverses
# again. It is recorded to an MCAP bag with the robot drawn on /wip/markers (open it in
# Foxglove with docs/foxglove-layout.json), plotted, analysed and animated; then a short
# Monte Carlo answers the paper's "2 dt" question with verdicts (relative against additive
# errors); a closing summary says in words what was shown and where the files are.
# Everything lands in ./out/demo/ (demo.log: all of the output, summary.txt: the summary).
# Extra arguments go to wip-bringup (e.g. --set observer.method=ukf). Shorter runs (tests):
# WIP_DEMO_DURATION, WIP_DEMO_MC_TRAJECTORIES, WIP_DEMO_MC_DURATION, WIP_DEMO_OUT.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
out=${WIP_DEMO_OUT:-out/demo}
duration=${WIP_DEMO_DURATION:-2500}
mc_trajectories=${WIP_DEMO_MC_TRAJECTORIES:-40}
mc_duration=${WIP_DEMO_MC_DURATION:-700}
rm -rf "$out" && mkdir -p "$out"
exec > >(tee "$out/demo.log") 2>&1
t0=$SECONDS
run=(--set observer.method=inversion --set ros.markers_hz=10)

echo "== 1/4 the observed loop over DDS, lockstep, t = 0..$duration, recorded to $out/bag"
.venv/bin/wip-bringup --netns --mode lockstep --duration "$duration" "${run[@]}" \
    --record "$out/bag" --trace "$out/trace.csv" --quiet "$@"

echo "== 2/4 the paper's plots and the dwell table of this run (wip-analyze)"
.venv/bin/wip-analyze "$out/bag" --out-dir "$out" --set observer.method=inversion
if [ -x .venv/bin/wip-animate ]; then
  .venv/bin/wip-animate "$out/trace.csv" --out "$out/wip.gif" --every 125
else
  echo "(no wip-animate in .venv/bin: animation skipped)"
fi

echo "== 3/4 Monte Carlo: is the mean time near the upright the paper's 2 dt?"
echo "   relative vs additive errors, b = 0.003 and 0.02, dt = 0.05, layers |beta'| < 0.005, 0.02"
.venv/bin/wip-montecarlo --noise paper_relative,paper_additive --levels 0.003,0.02 --dt 0.05 \
    --widths 0.005,0.02 --trajectories "$mc_trajectories" --duration "$mc_duration" \
    --out-dir "$out/mc"

echo "== 4/4 summary"
.venv/bin/python -m wip_tools.demo_summary --bag "$out/bag" --mc "$out/mc/montecarlo.csv" \
    --trace "$out/trace.csv" --out-dir "$out" "${run[@]}" \
    --file "$out/demo.log=all of this output" --file "$out/summary.txt=this summary"
echo "run-demo: done in $((SECONDS - t0)) s"
