#!/bin/bash
# Prints the CPU seconds (user + system, with reaped children) of every process named postgres run
# by the user pg_local.sh runs the server as (nobody as root, else the caller): read it before and
# after a benchmark for the server's share (docs/postgresql.md).
set -euo pipefail
user=$([[ $(id -u) -eq 0 ]] && echo 65534 || id -u)
tck=$(getconf CLK_TCK)
total=0
for p in $(pgrep -u "$user" -x postgres || true); do
  s=$(awk '{print $14+$15+$16+$17}' "/proc/$p/stat" 2>/dev/null || echo 0)
  total=$((total + s))
done
awk -v t="$total" -v k="$tck" 'BEGIN { printf "%.2f\n", t / k }'
