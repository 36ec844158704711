#!/usr/bin/env bash
# The README's curl examples, run against the demo (rtls-server with config/demo-warehouse.json and
# --simulate, as tools/run.sh starts it). The examples are every fenced block of README.md opened
# with ```sh that names localhost:8080; the port is replaced with the test server's. Each curl must
# succeed (an HTTP error fails it: --fail-with-body), and a comment line "# -> TEXT" right after a
# command is the exact output that command must print. Exit 77 (skip) without curl.
#   readme_examples_test.sh RTLS_SERVER SOURCE_DIR
set -uo pipefail
server="$1"
src="$2"
command -v curl >/dev/null || { echo "skip: curl not installed"; exit 77; }
work=$(mktemp -d /tmp/rtls_readme_XXXXXX)
pid=""
cleanup() {
  if [ -n "$pid" ]; then kill "$pid" 2>/dev/null; wait "$pid" 2>/dev/null; fi
  rm -rf "$work"
}
trap cleanup EXIT

python3 - "$src/README.md" "$work/examples.sh" <<'PY'
import re, sys, shlex
text = open(sys.argv[1]).read()
blocks = re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M)
blocks = [b for b in blocks if "localhost:8080" in b]
if not blocks:
    sys.exit("README.md: no ```sh block with localhost:8080 examples")
out = []
for block in blocks:
    for line in block.splitlines():
        m = re.match(r"^# -> (.*)$", line)
        if m:
            out.append("__expect " + shlex.quote(m.group(1)))
        else:
            out.append(line)
open(sys.argv[2], "w").write("\n".join(out) + "\n")
print("readme: %d example block(s), %d curl command(s)" % (len(blocks), sum(b.count("curl ") for b in blocks)))
PY
[ $? -eq 0 ] || exit 1

"$server" --site "$src/config/demo-warehouse.json" --db "$work/demo.db" --port 0 --ws-port 0 --simulate \
  > "$work/server.out" 2>&1 &
pid=$!
port=""
for _ in $(seq 1 100); do
  port=$(sed -n 's/^rtls-server: HTTP on port \([0-9]*\).*/\1/p' "$work/server.out" | head -1)
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || { echo "server did not start:"; cat "$work/server.out"; exit 1; }

cat > "$work/run.sh" <<'SH'
fails=0
last="$RTLS_WORK/last.out"
: > "$last"
curl() {
  # Prints what curl prints and keeps it for __expect; an HTTP error or a failed transfer fails
  # the example (23: the reader, e.g. `head`, closed the pipe early: fine).
  command curl --fail-with-body -sS "$@" > "$last"
  local rc=$?
  cat "$last"
  if [ $rc -ne 0 ] && [ $rc -ne 23 ]; then
    echo "FAIL: curl $* -> exit $rc" >&2
    fails=$((fails + 1))
  fi
  return 0
}
__expect() {
  if [ "$(cat "$last")" != "$1" ]; then
    echo "FAIL: expected $1" >&2
    echo "      got      $(cat "$last")" >&2
    fails=$((fails + 1))
  fi
}
SH
sed "s/localhost:8080/localhost:$port/g" "$work/examples.sh" >> "$work/run.sh"
echo 'exit $((fails > 0))' >> "$work/run.sh"
RTLS_WORK="$work" bash "$work/run.sh" > "$work/run.out"
rc=$?
head -c 4000 "$work/run.out"
echo
[ $rc -eq 0 ] && echo "readme examples: all passed" || echo "readme examples: FAILED"
exit $rc
