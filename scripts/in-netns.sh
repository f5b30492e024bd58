#!/usr/bin/env bash
# Runs "$@" in a private network namespace with only loopback up, so DDS traffic cannot
# leave this process tree or meet another run's. Root: unshare -n; otherwise a user
# namespace (unshare -rn). If neither is possible it refuses rather than run on the host net.
set -euo pipefail
if [ "${WIP_IN_NETNS:-}" = 1 ]; then exec "$@"; fi
export WIP_IN_NETNS=1
if [ "$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then
  exec unshare -n bash -c 'ip link set lo up && exec "$@"' bash "$@"
elif unshare -rn true 2>/dev/null; then
  exec unshare -rn bash -c 'ip link set lo up && exec "$@"' bash "$@"
fi
echo "in-netns: cannot create a private network namespace (need root or user namespaces)" >&2
exit 3
