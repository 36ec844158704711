#!/usr/bin/env bash
# The fuzz minute (CI runs it after the test command): builds every libFuzzer program that
# tests/fuzz/CMakeLists.txt defines (targets named *_fuzzer, built with clang, -DRTLS_FUZZ=ON:
# libFuzzer + ASan + UBSan, coverage in every library) and fuzzes each in turn, seeded from its
# committed corpus tests/fuzz/corpus/<name>, so that all of them together take about
# RTLS_FUZZ_SECONDS (60). Without clang it says so and skips (exit 0).
# A crash, leak, sanitizer report, timeout or out-of-memory fails the script and leaves the
# reproducer in <build dir>/fuzz-out/<name>/ with the command that replays it.
#
# Usage: bash tools/fuzz.sh [target...]     (no argument: every *_fuzzer target)
#   RTLS_FUZZ_DIR (build-fuzz): build folder; RTLS_FUZZ_SECONDS (60): the whole budget;
#   RTLS_FUZZ_RSS_MB (2048): memory limit of one fuzzer; RTLS_FUZZ_TIMEOUT (10): seconds per input.
# clang for it: RTLS_WITH_CLANG=1 RTLS_SETUP_NO_BUILD=1 bash tools/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
DIR=${RTLS_FUZZ_DIR:-build-fuzz}
case "$DIR" in /*) ;; *) DIR=$ROOT/$DIR ;; esac
BUDGET=${RTLS_FUZZ_SECONDS:-60}
RSS_MB=${RTLS_FUZZ_RSS_MB:-2048}
TIMEOUT=${RTLS_FUZZ_TIMEOUT:-10}
JOBS=${RTLS_JOBS:-$(nproc)}

CXX_FUZZ=""
for c in clang++ clang++-14; do
  if command -v "$c" >/dev/null; then CXX_FUZZ=$(command -v "$c"); break; fi
done
if [ -z "$CXX_FUZZ" ]; then
  echo "fuzz: clang++ not found: skipping the fuzz minute" \
       "(install it with: RTLS_WITH_CLANG=1 RTLS_SETUP_NO_BUILD=1 bash tools/setup.sh)"
  exit 0
fi
# The rest of the packages (no-op when the test command ran first).
RTLS_SETUP_NO_BUILD=1 bash tools/setup.sh

t0=$(date +%s)
cmake -S . -B "$DIR" -G Ninja -DCMAKE_CXX_COMPILER="$CXX_FUZZ" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" -DRTLS_FUZZ=ON -DRTLS_BUILD_BENCH=OFF >/dev/null
if [ $# -gt 0 ]; then
  TARGETS=("$@")
else
  # Every *_fuzzer program the build defines (ninja lists each as a phony alias).
  mapfile -t TARGETS < <(ninja -C "$DIR" -t targets all | sed -n 's/^\([A-Za-z0-9_]*_fuzzer\): phony$/\1/p' |
                         grep -v '^cmake_' | sort -u)
fi
if [ ${#TARGETS[@]} -eq 0 ]; then
  echo "fuzz: no *_fuzzer target in $DIR" >&2
  exit 1
fi
echo "fuzz: building ${TARGETS[*]} with $CXX_FUZZ"
cmake --build "$DIR" -j"$JOBS" --target "${TARGETS[@]}"
t1=$(date +%s)

PER=$((BUDGET / ${#TARGETS[@]}))
[ "$PER" -ge 5 ] || PER=5
export ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:detect_stack_use_after_return=1:suppressions=$ROOT/tools/sanitizers/asan.supp"
export LSAN_OPTIONS="suppressions=$ROOT/tools/sanitizers/lsan.supp"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$ROOT/tools/sanitizers/ubsan.supp"
passed=0
failed=()
for t in "${TARGETS[@]}"; do
  name=${t%_fuzzer}
  exe=$(find "$DIR" -type f -name "$t" -perm -u+x | head -n1)
  out=$DIR/fuzz-out/$name
  rm -rf "$out"; mkdir -p "$out/corpus"
  seeds=()
  [ -d "tests/fuzz/corpus/$name" ] && seeds+=("$ROOT/tests/fuzz/corpus/$name")
  # New inputs go to fuzz-out/<name>/corpus (the first folder); the committed corpus is only read.
  echo "fuzz: $t for $PER s (seeds: ${seeds[*]:-none})"
  rc=0
  "$exe" -max_total_time="$PER" -rss_limit_mb="$RSS_MB" -timeout="$TIMEOUT" -print_final_stats=1 \
    -artifact_prefix="$out/" "$out/corpus" "${seeds[@]}" >"$out/log.txt" 2>&1 || rc=$?
  grep -E '^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::peak_rss_mb)' "$out/log.txt" | sed "s/^/fuzz:   /" || true
  if [ $rc -ne 0 ]; then
    failed+=("$t")
    echo "fuzz: $t FAILED (exit $rc); last lines of $out/log.txt:" >&2
    tail -n 60 "$out/log.txt" >&2
    for a in "$out"/crash-* "$out"/leak-* "$out"/timeout-* "$out"/oom-* "$out"/slow-unit-*; do
      [ -e "$a" ] && echo "fuzz: reproducer $a; replay it with: $exe $a" >&2
    done
  else
    passed=$((passed + 1))
  fi
done
t2=$(date +%s)
echo "fuzz: wall times: build $((t1 - t0)) s, fuzzing $((t2 - t1)) s (${#TARGETS[@]} targets, $PER s each)"
echo "fuzz: ${passed} passed, ${#failed[@]} failed"
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz: FAILED: ${failed[*]}" >&2
  exit 1
fi
