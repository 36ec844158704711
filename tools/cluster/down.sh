#!/usr/bin/env bash
# Stops what tools/cluster/up.sh started and removes its state folder.
#   tools/cluster/down.sh [STATE]   (default: the folder of the last up.sh)
# Only the processes whose pid files the folder holds, and only while each still runs the program
# it was started as: the server nodes first (SIGTERM: they finish what they fetched and give their
# shard leases back), then the NATS servers, then PostgreSQL.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
state=${1:-$(cat "${TMPDIR:-/tmp}/rtls-cluster.last" 2>/dev/null || true)}
if [[ -z "$state" || ! -d "$state" ]]; then
  echo "down.sh: no cluster state folder${state:+ $state}" >&2
  exit 1
fi
state=$(cd "$state" && pwd)
# Refuse anything that is not an up.sh folder (it is removed whole).
if [[ ! -f "$state/server.json" && ! -f "$state/nats1/nats.conf" ]]; then
  echo "down.sh: $state is not a cluster state folder" >&2
  exit 1
fi

# Stops the process of pid file NAME.pid if it still runs PROGRAM; SIGKILL after 15 s.
stop() {
  local file="$state/$1.pid" program=$2
  [[ -f "$file" ]] || return 0
  local pid
  pid=$(cat "$file")
  if [[ -n "$pid" ]] && grep -qa "$program" "/proc/$pid/cmdline" 2>/dev/null; then
    kill -TERM "$pid" 2>/dev/null
    for _ in $(seq 1 150); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null
  fi
  rm -f "$file"
}
for name in ingest api engine1 engine2; do stop "$name" rtls-server & done
wait
for i in 1 2 3; do stop "nats$i" nats-server & done
wait
[[ -d "$state/pg/data" ]] && "$root/tests/db/pg_local.sh" stop "$state/pg"
rm -rf "$state"
last="${TMPDIR:-/tmp}/rtls-cluster.last"
[[ "$(cat "$last" 2>/dev/null)" == "$state" ]] && rm -f "$last"
echo "down.sh: stopped and removed $state"
