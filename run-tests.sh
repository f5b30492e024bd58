#!/usr/bin/env bash
# The whole test suite: sets up .venv if needed, then pytest in a private network namespace.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
# Arguments go to pytest; without a test path among them the whole test/ folder runs.
paths=(test)
for a in "$@"; do [[ "$a" != -* && -e "$a" ]] && paths=(); done
exec bash scripts/in-netns.sh "$root/.venv/bin/python" -m pytest -q "${paths[@]}" "$@"
