#!/usr/bin/env bash
# ctest (label "cluster"): tools/cluster/up.sh brings the whole cluster up on loopback, a few
# reports posted to the ingest node come back from the api node (REST from PostgreSQL), the two
# engines hold the shards between them (each one once); one NATS server is killed (kill -9) and
# the next reports are still accepted and stored, none lost; tools/cluster/down.sh stops
# everything and removes the state.
#   cluster_up_test.sh RTLS_SERVER_BINARY
# Exits 77 (skip) where nats-server, PostgreSQL, curl or python3 is absent.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
export RTLS_SERVER=${1:?usage: cluster_up_test.sh RTLS_SERVER_BINARY}
command -v curl >/dev/null || { echo "skip: curl is not installed"; exit 77; }
py=/usr/bin/python3
[[ -x $py ]] || { echo "skip: /usr/bin/python3 is not installed"; exit 77; }
export RTLS_CLUSTER=$(mktemp -u /tmp/rtls-cluster-test.XXXXXX)
export RTLS_SHARDS=4
site=$root/config/demo-warehouse.json
start=$(date +%s.%N)
rc=0
"$here/up.sh" "$site" || rc=$?
[[ $rc == 77 ]] && exit 77
[[ $rc == 0 ]] || { echo "FAIL: up.sh exited $rc"; exit 1; }
trap '"$here/down.sh" "$RTLS_CLUSTER" >/dev/null 2>&1 || true' EXIT
# shellcheck disable=SC1091
. "$RTLS_CLUSTER/env"
since() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }'; }
echo "figures: up.sh took $(since "$start") s"

# 30 exact `ranges` reports of each of 4 tags at 10 Hz, one body, against the site's anchors;
# body N is the next 3 s of them.
t0=$(date +%s)
make_body() {
  "$py" - "$site" "$t0" "$1" <<'EOF'
import json, math, sys
site = json.load(open(sys.argv[1]))
anchors = site["anchors"]
t0 = float(sys.argv[2]) - 60.0 + 3.0 * int(sys.argv[3])
reports = []
for i in range(30):
    for k, tag in enumerate(["agv-01", "agv-02", "person-01", "cl-probe-4"]):
        x, y, z = 20.0 + 10 * k + 0.1 * i, 25.0, 1.0
        near = sorted(anchors, key=lambda a: (a["pos"][0] - x) ** 2 + (a["pos"][1] - y) ** 2)[:6]
        ranges = [{"anchor": a["id"],
                   "d": math.dist(a["pos"], [x, y, z])} for a in near]
        reports.append({"type": "ranges", "tag": tag, "t": round(t0 + 0.1 * i, 3),
                        "ranges": ranges})
print(json.dumps(reports))
EOF
}
# Posts body N until it is answered 202 (a 503 while the NATS cluster elects new leaders is the
# client's to retry; the retry is de-duplicated by the message id), up to 60 s.
post() {
  local body answer
  body=$(make_body "$1")
  for _ in $(seq 1 60); do
    answer=$(curl -s -m 10 -w ' %{http_code}' -H 'Content-Type: application/json' \
      --data-binary "$body" "http://127.0.0.1:$INGEST_PORT/api/v1/reports" || true)
    [[ "$answer" == *" 202" ]] && break
    sleep 1
  done
  echo "ingest answered body $1: $answer"
  [[ "$answer" == *" 202" ]] || { echo "FAIL: ingest did not answer 202"; exit 1; }
  [[ "$answer" == *'"accepted":120'* ]] || { echo "FAIL: not every report accepted"; exit 1; }
}
# Every tag's fixes back from the api node (the engines commit, the api node reads PostgreSQL).
expect_fixes() {
  local want=$1 tag n
  for tag in agv-01 agv-02 person-01 cl-probe-4; do
    n=0
    for _ in $(seq 1 600); do
      n=$(curl -s -m 10 "http://127.0.0.1:$API_PORT/api/v1/tags/$tag/track?limit=1000" |
        "$py" -c 'import json,sys; print(len(json.load(sys.stdin).get("points", [])))' \
          2>/dev/null || echo 0)
      [[ $n == "$want" ]] && break
      sleep 0.1
    done
    echo "api node: $tag has $n fixes"
    [[ $n == "$want" ]] || { echo "FAIL: $tag: $n of $want fixes on the api node"; exit 1; }
  done
}
post 0
expect_fixes 30

# The two engines hold the 4 shards between them, each once (a moment to settle: a share moves
# a shard only when seen two lease rounds in a row).
held() {
  for p in "$ENGINE1_PORT" "$ENGINE2_PORT"; do
    curl -s "http://127.0.0.1:$p/healthz" |
      "$py" -c 'import json,sys; print(" ".join(map(str, json.load(sys.stdin)["node"]["shards"])))'
  done | tr ' ' '\n' | grep -v '^$' | sort -n | tr '\n' ' '
}
for _ in $(seq 1 100); do
  shards=$(held)
  [[ "$shards" == "0 1 2 3 " ]] && break
  sleep 0.1
done
echo "engines' shards: $shards"
[[ "$shards" == "0 1 2 3 " ]] || { echo "FAIL: the engines do not hold the 4 shards once each"; exit 1; }
curl -sf "http://127.0.0.1:$API_PORT/" >/dev/null || { echo "FAIL: no map page on the api node"; exit 1; }

# kill -9 of one of the three NATS servers (streams and leases have 3 replicas): reports are
# still accepted (after a retry while leaders move) and none is lost.
kill -KILL "$(cat "$RTLS_CLUSTER/nats2.pid")"
killed=$(date +%s.%N)
post 1
echo "figures: a body posted after a NATS server's kill -9 was answered 202" \
  "$(since "$killed") s after the kill"
expect_fixes 60

pids=$(cat "$RTLS_CLUSTER"/*.pid)
trap - EXIT
"$here/down.sh" "$RTLS_CLUSTER"
[[ ! -e "$RTLS_CLUSTER" ]] || { echo "FAIL: down.sh left $RTLS_CLUSTER"; exit 1; }
for pid in $pids; do
  if kill -0 "$pid" 2>/dev/null; then echo "FAIL: process $pid still runs"; exit 1; fi
done
echo "PASS"
