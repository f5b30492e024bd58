#!/usr/bin/env bash
# The whole test suite: sets up .venv if needed, then pytest in a private network namespace.
set -euo pipefail
root=$(cd "$(dirname "$0")" && pwd)
cd "$root"
bash scripts/ensure-venv.sh
source scripts/dds-env.sh
# Arguments go to pytest. With a test path among them, those tests run one at a time; without,
# the whole test/ folder runs: the tests marked serial (wall-clock timing, test/conftest.py)
# alone, after the others, which run three at a time, each worker in a private network namespace.
for a in "$@"; do
  if [[ "$a" != -* && -e "${a%%::*}" ]]; then      # a path, or a path::test
    exec bash scripts/in-netns.sh "$root/.venv/bin/python" -m pytest -q "$@"
  fi
done
exec bash scripts/in-netns.sh bash "$root/scripts/suite.sh" "$@"
