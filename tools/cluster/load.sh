#!/usr/bin/env bash
# The end-to-end load run on the cluster of tools/cluster/up.sh (docs/cluster.md), beside
# tools/load/run-load.sh's single node: up.sh on config/load-warehouse.json with
# tools/load/load-server.json's settings (plus bus.shards 8, bus.replicas 3), rtls-load posting to
# the ingest node and watching /ws/live on the api node, then the CPU seconds each role used
# (each process's utime + stime from /proc, before and after), per 1000 reports, and down.sh.
#   tools/cluster/load.sh BUILD_DIR [rtls-load options...]
#   tools/cluster/load.sh build --tags 500 --rate 10 --duration 20
# Exit status: rtls-load's, or up.sh's (77: nats-server or PostgreSQL absent).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
build=${1:?usage: load.sh BUILD_DIR [rtls-load options...]}
shift
export RTLS_SERVER=$build/server/rtls-server
load=$build/tools/rtls-load
[[ -x $load ]] || { echo "load.sh: $load not found (ninja -C $build rtls-load)" >&2; exit 2; }
export RTLS_CLUSTER=$(mktemp -u /tmp/rtls-cluster-load.XXXXXX)
export RTLS_SHARDS=8
config=$(mktemp /tmp/rtls-cluster-load-config.XXXXXX.json)
sed 's/^}$/,"bus": {"shards": 8, "replicas": 3}}/' "$root/tools/load/load-server.json" >"$config"
trap 'rm -f "$config"; "$here/down.sh" "$RTLS_CLUSTER" >/dev/null 2>&1 || true' EXIT
RTLS_CLUSTER_CONFIG=$config "$here/up.sh" "$root/config/load-warehouse.json"
# shellcheck disable=SC1091
. "$RTLS_CLUSTER/env"

tck=$(getconf CLK_TCK)
cpu() {  # CPU seconds of the process in pid file $1 (0 when gone)
  local pid
  pid=$(cat "$RTLS_CLUSTER/$1.pid" 2>/dev/null || echo 0)
  awk -v k="$tck" '{ printf "%.2f", ($14 + $15) / k }' "/proc/$pid/stat" 2>/dev/null || echo 0
}
roles=(ingest engine1 engine2 api nats1 nats2 nats3)
declare -A before
for r in "${roles[@]}"; do before[$r]=$(cpu "$r"); done
pg_before=$("$root/tests/db/pg_cpu.sh")
rc=0
"$load" --port "$INGEST_PORT" --ws-port "$API_WS_PORT" --site "$root/config/load-warehouse.json" \
  --server-pid "$(cat "$RTLS_CLUSTER/ingest.pid")" "$@" || rc=$?
pg_after=$("$root/tests/db/pg_cpu.sh")
accepted=$(curl -s "http://127.0.0.1:$INGEST_PORT/metrics" |
  awk '/^rtls_reports_accepted_total / { print $2 }')
accepted=${accepted:-0}
echo
echo "CPU seconds each process used during the run (utime + stime), and per 1000 accepted reports"
echo "(${accepted} accepted, counted by the ingest node):"
for r in "${roles[@]}"; do
  awk -v n="$r" -v a="${before[$r]}" -v b="$(cpu "$r")" -v c="$accepted" \
    'BEGIN { per = c > 0 ? (b - a) * 1000 / c : 0; printf "  %-8s %7.2f s  %6.3f s per 1000 reports\n", n, b - a, per }'
done
awk -v a="$pg_before" -v b="$pg_after" -v c="$accepted" \
  'BEGIN { per = c > 0 ? (b - a) * 1000 / c : 0; printf "  %-8s %7.2f s  %6.3f s per 1000 reports (every postgres process of its user)\n", "postgres", b - a, per }'
exit $rc
