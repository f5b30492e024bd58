#!/usr/bin/env bash
# Creates .venv and installs requirements.txt and the packages under src/ (editable), once:
# a stamp file makes later calls return at once until requirements or a setup.py change.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv="$root/.venv"
stamp="$venv/.installed"
inputs=("$root/requirements.txt" "$root"/src/*/setup.py)
if [ -f "$stamp" ]; then
  fresh=1
  for f in "${inputs[@]}"; do [ "$f" -nt "$stamp" ] && fresh=0; done
  [ "$fresh" = 1 ] && exit 0
fi
echo "ensure-venv: installing into $venv (first run takes about a minute)" >&2
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | grep -v '^WARNING: Location' >&2 || true
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$root/requirements.txt" 2>&1 | grep -v '^WARNING: Location' >&2 || true
for pkg in "$root"/src/*/; do
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e "$pkg" 2>&1 | grep -v '^WARNING: Location' >&2 || true
done
# Fail loudly if anything did not install (the greps above hide only pip's index warnings).
"$venv/bin/python" -c "import numpy, scipy, sympy, matplotlib, numba, filterpy, yaml, pytest, hypothesis, rosbags, rclpy, sensor_msgs, wip_core"
touch "$stamp"
