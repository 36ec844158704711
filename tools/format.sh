#!/usr/bin/env bash
# The repository's C++ formatting (.clang-format, Debian's clang-format 14).
#   bash tools/format.sh          rewrites every tracked .cc/.h in place
#   bash tools/format.sh --check  changes nothing; lists the files that differ and exits 1 (the
#                                 repo_format test, so the test command and CI hold it)
# Exit 77 (ctest's skip) without clang-format or outside a git checkout.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v clang-format >/dev/null || { echo "format: clang-format is not installed (apt-get install clang-format): skipped" >&2; exit 77; }
git rev-parse --is-inside-work-tree >/dev/null 2>&1 || { echo "format: not a git checkout: skipped" >&2; exit 77; }
mapfile -t files < <(git ls-files '*.cc' '*.h')
if [ "${1:-}" = --check ]; then
  # One clang-format per file, on every core: the files that differ are the ones it fails on.
  mapfile -t bad < <(printf '%s\0' "${files[@]}" | xargs -0 -P"$(nproc)" -I{} \
    sh -c 'clang-format --dry-run --Werror "$1" >/dev/null 2>&1 || echo "$1"' _ {} | sort)
  if [ ${#bad[@]} -gt 0 ]; then
    echo "format: ${#bad[@]} of ${#files[@]} files differ from .clang-format (bash tools/format.sh fixes them):" >&2
    printf '  %s\n' "${bad[@]}" >&2
    exit 1
  fi
  echo "format: ${#files[@]} files as .clang-format says"
else
  clang-format -i "${files[@]}"
  echo "format: ${#files[@]} files formatted"
fi
