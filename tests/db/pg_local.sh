#!/bin/bash
# A throw-away PostgreSQL on loopback for tests and benchmarks (Debian's postgresql-15 binaries).
#   pg_local.sh start DIR [SERVER OPTIONS]  initdb in DIR (an empty or absent folder), start the
#                                            server on a free port (unix socket in DIR too) and
#                                            print its URI, postgresql://rtls@127.0.0.1:PORT/postgres
#   pg_local.sh stop DIR                     stop it (DIR is left for the caller to remove)
# Exits 77 (the skip code) when the binaries are absent. initdb refuses to run as root: as root,
# DIR is given to the unprivileged user `nobody` and the server runs as it (setpriv).
# PG_BIN overrides the binaries' folder (default /usr/lib/postgresql/15/bin).
set -euo pipefail
bin=${PG_BIN:-/usr/lib/postgresql/15/bin}
cmd=${1:-}
dir=${2:-}
if [[ -z "$cmd" || -z "$dir" ]]; then
  echo "usage: $0 start|stop DIR [server options]" >&2
  exit 2
fi
if [[ ! -x "$bin/initdb" || ! -x "$bin/pg_ctl" ]]; then
  echo "pg_local.sh: no PostgreSQL binaries in $bin (Debian package postgresql-15)" >&2
  exit 77
fi
run=()
if [[ $(id -u) -eq 0 ]]; then
  run=(setpriv --reuid=65534 --regid=65534 --clear-groups --)
fi
case "$cmd" in
  start)
    shift 2
    mkdir -p "$dir"
    [[ $(id -u) -eq 0 ]] && chown 65534:65534 "$dir"
    "${run[@]}" "$bin/initdb" -D "$dir/data" -U rtls -A trust -E UTF8 --locale=C --no-sync \
      >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
    # A free port: the server refuses to start on a taken one, so try a few at random.
    for attempt in 1 2 3 4 5 6 7 8; do
      port=$((20000 + RANDOM % 40000))
      if "${run[@]}" "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
          -o "-p $port -k $dir -c listen_addresses=127.0.0.1 $*" start >"$dir/pg_ctl.log" 2>&1; then
        echo "$port" >"$dir/port"
        echo "postgresql://rtls@127.0.0.1:$port/postgres"
        exit 0
      fi
    done
    cat "$dir/pg_ctl.log" "$dir/server.log" >&2 || true
    exit 1
    ;;
  stop)
    "${run[@]}" "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null 2>&1 || true
    ;;
  *)
    echo "usage: $0 start|stop DIR [server options]" >&2
    exit 2
    ;;
esac
