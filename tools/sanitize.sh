#!/usr/bin/env bash
# The sanitizer pass (CI runs it after the test command):
#   asan: every gtest program and fuzz corpus replay (target rtls_test_programs) built with
#         AddressSanitizer + UndefinedBehaviorSanitizer (with float-cast-overflow, which gcc leaves
#         out of "undefined") + LeakSanitizer (gcc, -O1 -g1), and their
#         tests run (ctest labels gtest and fuzz: not the browser, soak or tool tests);
#   tsan: the tests that run threads (target rtls_threaded_test_programs, ctest label "threads":
#         ingest pipeline, HTTP and WebSocket servers, track writer) built with ThreadSanitizer.
# Any sanitizer report fails the pass: every report stops its process (halt_on_error, and
# -fno-sanitize-recover=all at compile time) and is also written to <build dir>/sanitizer-logs/,
# which must stay empty, so a report in a process whose exit status nobody checks still counts.
# Suppressions: tools/sanitizers/*.supp, one reason per entry.
#
# Usage: bash tools/sanitize.sh [asan] [tsan]      (no argument: both)
#   RTLS_ASAN_DIR (build-asan), RTLS_TSAN_DIR (build-tsan): build folders;
#   RTLS_JOBS (nproc): build and ctest parallelism; extra ctest arguments in RTLS_SANITIZE_CTEST_ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
SUPP=$ROOT/tools/sanitizers
JOBS=${RTLS_JOBS:-$(nproc)}
PASSES=("$@")
[ ${#PASSES[@]} -gt 0 ] || PASSES=(asan tsan)
for p in "${PASSES[@]}"; do
  case "$p" in asan|tsan) ;; *) echo "sanitize: unknown pass '$p' (asan or tsan)" >&2; exit 2 ;; esac
done

# Packages only: the same ones the test command uses (gcc brings the sanitizer runtimes).
RTLS_SETUP_NO_BUILD=1 bash tools/setup.sh

TIMES=()
SUMMARY=()
now() { date +%s; }

# configure DIR SANITIZERS: a lean build folder (no benchmarks; -O1 -g1: line tables only, so
# reports have exact file:line stacks; tests/core/engine_test.cc compiles in 16.9 s of CPU
# against 23.6 s with -g, its object 3.6 MB against 9.4 MB).
configure() {
  cmake -S . -B "$1" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" \
    "-DRTLS_SANITIZERS=$2" -DRTLS_BUILD_BENCH=OFF -DRTLS_FUZZ=OFF >/dev/null
}

# check_logs DIR NAME: fails when any sanitizer wrote a report.
check_logs() {
  local logs
  logs=$(find "$1/sanitizer-logs" -type f -size +0 2>/dev/null | sort)
  if [ -n "$logs" ]; then
    echo "sanitize: $2 reports:" >&2
    for f in $logs; do echo "==== $f" >&2; cat "$f" >&2; done
    return 1
  fi
}

# run_pass NAME DIR SANITIZERS TARGET CTEST-ARGS...: build TARGET, run ctest, check the logs.
run_pass() {
  local name=$1 dir=$2 san=$3 target=$4; shift 4
  local t0 t1 t2 rc=0
  t0=$(now)
  echo "sanitize: $name: building $target in $dir"
  # The build runs the test programs too (gtest test discovery): their reports count as well.
  rm -rf "$dir/sanitizer-logs"; mkdir -p "$dir/sanitizer-logs"
  # set -e does not hold in a function called from `||`: a failed build stops the pass here.
  if ! configure "$dir" "$san" || ! cmake --build "$dir" -j"$JOBS" --target "$target"; then
    TIMES+=("$name: build FAILED after $(($(now) - t0)) s")
    echo "sanitize: $name: build failed" >&2
    return 1
  fi
  t1=$(now)
  echo "sanitize: $name: ctest $*"
  # shellcheck disable=SC2086
  ctest --test-dir "$dir" --output-on-failure --no-tests=error -j"$JOBS" "$@" ${RTLS_SANITIZE_CTEST_ARGS:-} \
    2>&1 | tee "$dir/ctest.log"
  [ "${PIPESTATUS[0]}" -eq 0 ] || rc=1
  check_logs "$dir" "$name" || rc=1
  # What failed, again at the end (CI shows the last lines of its log): the failed tests and the
  # first lines of each sanitizer report, with the process it came from.
  if [ $rc -ne 0 ]; then
    SUMMARY+=("$name: $(sed -n '/The following tests FAILED/,/^$/p' "$dir/ctest.log" | tr -s ' \t\n' ' ')")
    local f
    for f in $(find "$dir/sanitizer-logs" -type f -size +0 2>/dev/null | sort); do
      SUMMARY+=("$name: report $(basename "$f"): $(grep -m1 -E 'ERROR|runtime error|WARNING' "$f")")
      SUMMARY+=("    $(grep -m6 -E '^ +#[0-9]+ .* in (rtls|main|TestBody)' "$f" | sed -E 's/^ +#[0-9]+ 0x[0-9a-f]+ in //' | cut -c1-160 | tr '\n' '|')")
    done
  fi
  t2=$(now)
  TIMES+=("$name: build $((t1 - t0)) s, tests $((t2 - t1)) s")
  echo "sanitize: $name: build $((t1 - t0)) s, tests $((t2 - t1)) s wall"
  return $rc
}

failed=()
for p in "${PASSES[@]}"; do
  if [ "$p" = asan ]; then
    dir=${RTLS_ASAN_DIR:-build-asan}
    logs=$ROOT/$dir; case "$dir" in /*) logs=$dir ;; esac
    logs=$logs/sanitizer-logs
    export ASAN_OPTIONS="halt_on_error=1:abort_on_error=0:detect_leaks=1:detect_stack_use_after_return=1:check_initialization_order=1:strict_init_order=1:detect_invalid_pointer_pairs=0:strict_string_checks=1:suppressions=$SUPP/asan.supp:log_path=$logs/asan"
    export LSAN_OPTIONS="suppressions=$SUPP/lsan.supp:print_suppressions=0"
    export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:report_error_type=1:suppressions=$SUPP/ubsan.supp:log_path=$logs/ubsan"
    run_pass asan "$dir" "address;undefined;float-cast-overflow" rtls_test_programs -L '^(gtest|fuzz)$' || failed+=(asan)
    unset ASAN_OPTIONS LSAN_OPTIONS UBSAN_OPTIONS
  else
    dir=${RTLS_TSAN_DIR:-build-tsan}
    logs=$ROOT/$dir; case "$dir" in /*) logs=$dir ;; esac
    logs=$logs/sanitizer-logs
    export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:history_size=4:suppressions=$SUPP/tsan.supp:log_path=$logs/tsan"
    run_pass tsan "$dir" thread rtls_threaded_test_programs -L '^threads$' || failed+=(tsan)
    unset TSAN_OPTIONS
  fi
done

echo "sanitize: wall times (machine: $(nproc) cores, -j$JOBS):"
for t in "${TIMES[@]}"; do echo "  $t"; done
if [ ${#failed[@]} -gt 0 ]; then
  for l in "${SUMMARY[@]}"; do echo "sanitize: $l" >&2; done
  echo "sanitize: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "sanitize: no sanitizer report"
