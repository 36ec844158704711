#!/usr/bin/env bash
# clang-tidy (.clang-tidy, each exclusion with its reason) on the C++ files changed since BASE
# (default origin/main, else the previous commit), with the build's compile_commands.json.
#   bash tools/tidy.sh [BASE] [BUILD_DIR]
# Prints the findings; exits 1 when there are any. Advice for a developer before a push, not a CI
# step: a fresh clone has no changes to look at.
set -uo pipefail
cd "$(dirname "$0")/.."
base=${1:-$(git rev-parse -q --verify origin/main || git rev-parse HEAD~1)}
build=${2:-${RTLS_BUILD_DIR:-build}}
command -v clang-tidy >/dev/null || { echo "tidy: clang-tidy is not installed" >&2; exit 2; }
[ -f "$build/compile_commands.json" ] || { echo "tidy: no $build/compile_commands.json (build first)" >&2; exit 2; }
mapfile -t files < <(git diff --name-only --diff-filter=AM "$base" -- '*.cc' | grep -v '^tests/fuzz/')
if [ ${#files[@]} -eq 0 ]; then echo "tidy: no C++ source changed since $base"; exit 0; fi
echo "tidy: ${#files[@]} changed files since $(git rev-parse --short "$base")"
out=$(clang-tidy -p "$build" --quiet "${files[@]}" 2>/dev/null | grep -E '^[^ ].*(warning|error):' || true)
if [ -n "$out" ]; then echo "$out"; echo "tidy: $(echo "$out" | wc -l) findings"; exit 1; fi
echo "tidy: no findings"
