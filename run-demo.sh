#!/usr/bin/env bash
# The main job: the paper's observed closed loop over DDS (plant, observer and PID nodes in
# lockstep, in a private network namespace), recorded to an MCAP bag, then the paper's plots
# and the dwell statistics near the upright position. Everything lands in ./out/demo/.
# Extra arguments go to wip-bringup (e.g. --duration 3000, --set observer.method=ukf).
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
rm -rf out/demo && mkdir -p out/demo
.venv/bin/wip-bringup --netns --mode lockstep --duration 1000 --set observer.method=inversion \
    --record out/demo/bag --trace out/demo/trace.csv --quiet "$@"
.venv/bin/wip-analyze out/demo/bag --out-dir out/demo
