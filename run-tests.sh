#!/usr/bin/env bash
# The whole test suite: sets up .venv if needed, then pytest in a private network namespace.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
exec bash scripts/in-netns.sh "$root/.venv/bin/python" -m pytest -q test "$@"
