#!/usr/bin/env bash
# A whole cluster on loopback from Debian packages only (docs/cluster.md): a 3-node NATS cluster
# with JetStream (nats-server), a PostgreSQL (postgresql-15, initdb in a temporary folder, run as
# `nobody` when this runs as root: initdb refuses root), 2 engine nodes, 1 ingest and 1 api node
# of rtls-server. Everything lives in one temporary folder; tools/cluster/down.sh stops it all and
# removes the folder.
#   tools/cluster/up.sh [SITE.json]
# Environment:
#   RTLS_SERVER   the rtls-server binary (default: build/server/rtls-server)
#   RTLS_CLUSTER  the state folder to create (default: a new /tmp/rtls-cluster.XXXXXX)
#   RTLS_SHARDS   report shards (default 8)
#   RTLS_CLUSTER_CONFIG  the nodes' settings file instead of {"http": {"bind": "127.0.0.1"},
#                 "bus": {"shards": RTLS_SHARDS, "replicas": 3}} (give its bus.shards as RTLS_SHARDS)
# Prints the map URL (the api node) and the ingest URL; the state folder's `env` file has every
# port. Exits 77 (the tests' skip code) when nats-server or PostgreSQL is not installed.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
site=${1:-$root/config/demo-warehouse.json}
server=${RTLS_SERVER:-$root/build/server/rtls-server}
shards=${RTLS_SHARDS:-8}
nats=$(command -v nats-server || true)
[[ -z "$nats" && -x /usr/sbin/nats-server ]] && nats=/usr/sbin/nats-server
if [[ -z "$nats" ]]; then
  echo "up.sh: nats-server is not installed (Debian package nats-server)" >&2
  exit 77
fi
if [[ ! -x "${PG_BIN:-/usr/lib/postgresql/15/bin}/initdb" ]]; then
  echo "up.sh: PostgreSQL is not installed (Debian package postgresql-15)" >&2
  exit 77
fi
if [[ ! -x "$server" ]]; then
  echo "up.sh: no rtls-server at $server (build it, or set RTLS_SERVER)" >&2
  exit 2
fi
[[ -f "$site" ]] || { echo "up.sh: no site file $site" >&2; exit 2; }

if [[ -n "${RTLS_CLUSTER:-}" ]]; then
  state=$RTLS_CLUSTER
  mkdir "$state"  # must not exist: down.sh removes it whole
else
  state=$(mktemp -d /tmp/rtls-cluster.XXXXXX)
fi
state=$(cd "$state" && pwd)
chmod 755 "$state"  # PostgreSQL runs as nobody when this runs as root: it must reach pg/
echo "$state" >"${TMPDIR:-/tmp}/rtls-cluster.last"
fail() {
  echo "up.sh: $*" >&2
  "$here/down.sh" "$state" >&2 || true
  exit 1
}

# A free loopback port: nothing answers a connect to it, no other port of this cluster has it,
# and it is below the kernel's ephemeral range (32768-60999), where outgoing connections bind.
taken=" "
free_port() {
  local p
  for _ in $(seq 1 200); do
    p=$((20000 + RANDOM % 12000))  # below the ephemeral range (outgoing connections)
    [[ "$taken" == *" $p "* ]] && continue
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then
      taken+="$p "
      echo "$p"
      return 0
    fi
  done
  return 1
}
# Waits until FILE contains TEXT (up to SECONDS) while PID lives.
wait_for() {
  local file=$1 text=$2 pid=$3 seconds=$4
  for _ in $(seq 1 $((seconds * 10))); do
    grep -q "$text" "$file" 2>/dev/null && return 0
    kill -0 "$pid" 2>/dev/null || return 1
    sleep 0.1
  done
  return 1
}

# --- NATS: three servers, one cluster, JetStream on each (server_name is required for it). ---
declare -a client route monitor
for i in 1 2 3; do
  client[$i]=$(free_port)
  route[$i]=$(free_port)
  monitor[$i]=$(free_port)
done
mqtt=$(free_port)
for i in 1 2 3; do
  routes=""
  for j in 1 2 3; do
    [[ $j == "$i" ]] || routes+="nats-route://127.0.0.1:${route[$j]}, "
  done
  mkdir -p "$state/nats$i"
  {
    echo "server_name: rtls_nats_$i"
    echo "listen: 127.0.0.1:${client[$i]}"
    echo "http: 127.0.0.1:${monitor[$i]}"
    echo "jetstream { store_dir: \"$state/nats$i/js\" }"
    echo "cluster { name: rtls_cluster, listen: 127.0.0.1:${route[$i]}, routes: [${routes%, }] }"
    # Gateways may publish over MQTT 3.1.1 (CONTRACT.md section 9) to the first server.
    [[ $i == 1 ]] && echo "mqtt { listen: 127.0.0.1:$mqtt }"
  } >"$state/nats$i/nats.conf"
  setsid "$nats" -c "$state/nats$i/nats.conf" -l "$state/nats$i/nats.log" </dev/null \
    >/dev/null 2>&1 &
  echo $! >"$state/nats$i.pid"
done
for i in 1 2 3; do
  wait_for "$state/nats$i/nats.log" "Server is ready" "$(cat "$state/nats$i.pid")" 60 ||
    fail "nats-server $i did not start: $(tail -5 "$state/nats$i/nats.log")"
done
# JetStream is usable once the cluster has elected its meta leader: /healthz answers ok then.
js_ready() {
  curl -sf "http://127.0.0.1:${monitor[1]}/healthz" 2>/dev/null | grep -q '"ok"' &&
    curl -sf "http://127.0.0.1:${monitor[1]}/jsz" 2>/dev/null | grep -q '"leader"'
}
for _ in $(seq 1 600); do
  js_ready && break
  sleep 0.1
done
js_ready || fail "the NATS cluster elected no JetStream leader within 60 s"
bus="nats://127.0.0.1:${client[1]},127.0.0.1:${client[2]},127.0.0.1:${client[3]}"

# --- PostgreSQL: tests/db/pg_local.sh (initdb in the state folder, a free port). ---
pg_uri=$("$root/tests/db/pg_local.sh" start "$state/pg") || fail "PostgreSQL did not start"
pg_port=$(cat "$state/pg/port")
"${PG_BIN:-/usr/lib/postgresql/15/bin}/createdb" -h 127.0.0.1 -p "$pg_port" -U rtls rtls ||
  fail "createdb rtls failed"
store="postgresql://rtls@127.0.0.1:$pg_port/rtls"

# --- rtls-server nodes: the same binary, one role each, replicas 3 on the 3-node cluster. ---
if [[ -n "${RTLS_CLUSTER_CONFIG:-}" ]]; then
  cp "$RTLS_CLUSTER_CONFIG" "$state/server.json"  # the caller's settings (its "bus" included)
else
  cat >"$state/server.json" <<EOF
{"http": {"bind": "127.0.0.1"}, "bus": {"shards": $shards, "replicas": 3}}
EOF
fi
start_node() {
  local name=$1 role=$2 port=$3 ws=$4
  setsid "$server" --site "$site" --store "$store" --bus "$bus" --role "$role" \
    --config "$state/server.json" --port "$port" --ws-port "$ws" </dev/null \
    >"$state/$name.log" 2>&1 &
  echo $! >"$state/$name.pid"
}
declare -A http ws
for name in engine1 engine2 ingest api; do
  http[$name]=$(free_port)
  ws[$name]=$(free_port)
done
# The engines first (they create the streams and take the shards), then the doors.
for name in engine1 engine2; do
  start_node "$name" engine "${http[$name]}" "${ws[$name]}"
  wait_for "$state/$name.log" "HTTP on port" "$(cat "$state/$name.pid")" 60 ||
    fail "$name did not start: $(tail -5 "$state/$name.log")"
done
start_node ingest ingest "${http[ingest]}" "${ws[ingest]}"
start_node api api "${http[api]}" "${ws[api]}"
for name in ingest api; do
  wait_for "$state/$name.log" "HTTP on port" "$(cat "$state/$name.pid")" 60 ||
    fail "$name did not start: $(tail -5 "$state/$name.log")"
done

# The engines share the shards out (a few seconds: the first gives up half, the second takes it).
shards_held() {  # NAME...: how many shards these engines hold
  for name in "$@"; do
    curl -s "http://127.0.0.1:${http[$name]}/healthz" | sed -n 's/.*"shards":\[\([0-9,]*\)\].*/\1/p'
  done | tr ',' '\n' | grep -c . || true
}
for _ in $(seq 1 150); do
  [[ $(shards_held engine2) -gt 0 ]] && break
  sleep 0.1
done
echo "up.sh: the engines hold $(shards_held engine1) and $(shards_held engine2) of $shards shards"

{
  echo "STATE=$state"
  echo "BUS=$bus"
  echo "STORE=$store"
  echo "MQTT_PORT=$mqtt"
  for i in 1 2 3; do echo "NATS${i}_PORT=${client[$i]}"; done
  for name in engine1 engine2 ingest api; do
    echo "${name^^}_PORT=${http[$name]}"
    echo "${name^^}_WS_PORT=${ws[$name]}"
  done
} >"$state/env"

echo "cluster: 3 NATS servers ($bus), PostgreSQL ($store), 2 engines, ingest, api"
echo "state:   $state (ports in $state/env, logs beside them)"
echo "ingest:  http://127.0.0.1:${http[ingest]}/api/v1/reports (MQTT 127.0.0.1:$mqtt)"
echo "map:     http://127.0.0.1:${http[api]}/"
echo "stop:    $here/down.sh $state"
