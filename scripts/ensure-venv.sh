#!/usr/bin/env bash
# Creates .venv and installs requirements.txt and the packages under src/ (editable), once:
# a stamp file skips the install until requirements or a setup.py change. Then wip-compile
# fills numba's cache with the compiled core (about two minutes the first time and after an
# edit of wip_core; a second when the cache is complete), so that no node compiles at start.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv="$root/.venv"
stamp="$venv/.installed"
inputs=("$root/requirements.txt" "$root"/src/*/setup.py)
# The Foxglove test client's npm packages (test/test_foxglove_live.py), from the lock file, into
# the git-ignored test/foxglove_client/node_modules; here, since the tests run without network.
npm_client() {
  local dir="$root/test/foxglove_client" npm_stamp="$root/test/foxglove_client/node_modules/.installed"
  [ -f "$npm_stamp" ] && [ ! "$dir/package-lock.json" -nt "$npm_stamp" ] && return 0
  if ! command -v npm >/dev/null; then
    echo "ensure-venv: npm not found: test/test_foxglove_live.py needs Node.js 20 and npm" >&2
    return 0
  fi
  echo "ensure-venv: npm ci in test/foxglove_client" >&2
  if ! (cd "$dir" && npm ci --no-audit --no-fund >"$dir/npm-install.log" 2>&1); then
    tail -20 "$dir/npm-install.log" >&2
    echo "ensure-venv: npm ci failed (log: $dir/npm-install.log)" >&2
    exit 1
  fi
  touch "$npm_stamp"
}
npm_client
fresh=0
if [ -f "$stamp" ]; then
  fresh=1
  for f in "${inputs[@]}"; do [ "$f" -nt "$stamp" ] && fresh=0; done
fi
if [ "$fresh" = 1 ]; then
  cd "$root" && exec "$venv/bin/wip-compile" --quiet
fi
echo "ensure-venv: installing into $venv (first run takes about a minute; log: $venv/install.log)" >&2
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
log="$venv/install.log"
pipi() {
  if ! "$venv/bin/python" -m pip install -q --disable-pip-version-check "$@" >>"$log" 2>&1; then
    grep -v '^WARNING: Location' "$log" | tail -30 >&2
    echo "ensure-venv: pip install $* failed (full log: $log)" >&2
    exit 1
  fi
}
: >"$log"
pipi --upgrade pip
pipi -r "$root/requirements.txt"
for pkg in "$root"/src/*/; do
  pipi --no-deps -e "$pkg"
done
"$venv/bin/python" -c "import numpy, scipy, sympy, matplotlib, numba, filterpy, yaml, pytest, hypothesis, rosbags, mcap, mcap_ros2, rclpy, sensor_msgs, foxglove, wip_core"
touch "$stamp"
cd "$root" && exec "$venv/bin/wip-compile" --quiet
