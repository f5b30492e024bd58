#!/usr/bin/env bash
# The main job: a paper-parameter closed-loop run and its plots, written to ./out/.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
mkdir -p out
.venv/bin/wip-simulate --config config/wip.yaml --duration 3000 --out out/paper.csv "$@"
.venv/bin/wip-plot out/paper.csv --out-dir out
