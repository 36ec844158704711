#!/usr/bin/env bash
# End-to-end load run: starts rtls-server on a fresh temporary db with tools/load/load-server.json
# (or $RTLS_LOAD_CONFIG) and config/load-warehouse.json (or $RTLS_LOAD_SITE), runs rtls-load against
# it with the given arguments, stops the server (SIGTERM: it flushes), and prints rtls-load's table.
# RTLS_LOAD_SERVER_LOG=FILE keeps a copy of the server's output. With --kind K the server's site also
# lists the load's tags as K (e.g. --kind item: goods standing on shelves).
# Builds nothing.
#
#   tools/load/run-load.sh BUILD_DIR [rtls-load options...]
#   tools/load/run-load.sh build --tags 2000 --rate 10 --duration 60 --transport ws --json out.json
#
# Exit status: rtls-load's (0 ok, 1 lost or errors, 3 only 503s), 2 for a bad call, 5 when the
# server did not start or did not stop cleanly.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
if [[ $# -lt 1 || "$1" == -* ]]; then
  echo "usage: $0 BUILD_DIR [rtls-load options...]" >&2
  exit 2
fi
build="$1"
shift
server_bin="$build/server/rtls-server"
load_bin="$build/tools/rtls-load"
for bin in "$server_bin" "$load_bin"; do
  if [[ ! -x "$bin" ]]; then
    echo "$0: $bin not found: build it first (ninja -C $build rtls-server rtls-load)" >&2
    exit 2
  fi
done
site="${RTLS_LOAD_SITE:-$root/config/load-warehouse.json}"
config="${RTLS_LOAD_CONFIG:-$here/load-server.json}"

tmp="$(mktemp -d /tmp/rtls-load.XXXXXX)"
server_pid=""
cleanup() {
  if [[ -n "$server_pid" ]] && kill -0 "$server_pid" 2>/dev/null; then
    kill -TERM "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  if [[ -n "${RTLS_LOAD_SERVER_LOG:-}" ]]; then cp "$tmp/server.log" "$RTLS_LOAD_SERVER_LOG" || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

# --kind K: the server's site lists the load's tags as K (rtls-load --print-site writes it).
server_site="$site"
for arg in "$@"; do
  if [[ "$arg" == --kind || "$arg" == --kind=* ]]; then
    "$load_bin" --site "$site" "$@" --print-site >"$tmp/site.json"
    server_site="$tmp/site.json"
    break
  fi
done

# Port 0: the server takes free ports and prints them; we read them from its log.
"$server_bin" --site "$server_site" --db "$tmp/rtls.db" --config "$config" --port 0 --ws-port 0 \
  >"$tmp/server.log" 2>&1 &
server_pid=$!
http_port=""
for _ in $(seq 1 100); do
  http_port="$(grep -oE 'HTTP[^0-9]*[0-9]+' "$tmp/server.log" 2>/dev/null | head -1 | grep -oE '[0-9]+$' || true)"
  [[ -n "$http_port" ]] && break
  if ! kill -0 "$server_pid" 2>/dev/null; then break; fi
  sleep 0.1
done
if [[ -z "$http_port" ]]; then
  echo "$0: rtls-server did not start:" >&2
  cat "$tmp/server.log" >&2
  exit 5
fi
ws_port="$(grep -oE 'WebSocket[^0-9]*[0-9]+' "$tmp/server.log" | head -1 | grep -oE '[0-9]+$' || true)"
ws_args=()
[[ -n "$ws_port" ]] && ws_args=(--ws-port "$ws_port")

status=0
"$load_bin" --port "$http_port" "${ws_args[@]}" --site "$site" --server-pid "$server_pid" \
  --db "$tmp/rtls.db" "$@" | tee "$tmp/load.txt" || status=${PIPESTATUS[0]}

kill -TERM "$server_pid"
if ! wait "$server_pid"; then
  echo "$0: rtls-server did not stop cleanly; its log:" >&2
  tail -20 "$tmp/server.log" >&2
  [[ $status -eq 0 ]] && status=5
fi
server_pid=""
# After the clean stop (which flushes) every accepted report's fix must be in the file: count the
# rows of the load's tags with the sqlite3 shell where there is one. The tool's own check ran
# before the stop, within its drain timeout.
prefix="ld-"
args=("$@")
for ((i = 0; i < ${#args[@]}; ++i)); do
  [[ "${args[$i]}" == --tag-prefix ]] && prefix="${args[$((i + 1))]:-ld-}"
  [[ "${args[$i]}" == --tag-prefix=* ]] && prefix="${args[$i]#--tag-prefix=}"
done
accepted="$(sed -nE 's/^  accepted reports +([0-9]+).*/\1/p' "$tmp/load.txt" | head -1)"
if [[ -n "$accepted" ]] && command -v sqlite3 >/dev/null; then
  rows="$(sqlite3 "$tmp/rtls.db" "SELECT coalesce(sum(n), 0) FROM track_chunks WHERE tag GLOB '${prefix}*'" 2>&1 || true)"
  # A clean stop seals every open chunk (the log is empty then): the chunks hold every fix.
  if [[ "$rows" == "$accepted" ]]; then
    echo "  after the server's clean stop the db holds $rows fixes of the load's tags = every accepted report"
  else
    echo "  after the server's clean stop the db holds $rows fixes of the load's tags, $accepted accepted: LOST"
    [[ $status -eq 0 || $status -eq 3 ]] && status=1
  fi
fi
if grep -qiE 'error|dropped|gave up' "$tmp/server.log"; then
  echo "server log:" >&2
  grep -iE 'error|dropped|gave up' "$tmp/server.log" | head -20 >&2
fi
exit $status
