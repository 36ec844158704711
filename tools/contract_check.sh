#!/usr/bin/env bash
# docs/CONTRACT.md is the repository's copy of the wire and file contract, so that the code's
# "CONTRACT.md section N" comments point at a file every clone has. The contract's home is
# ../shared/design/CONTRACT.md (or $RTLS_SHARED_DIR/design/CONTRACT.md): this fails when the copy
# differs from it, and skips (77) where that folder is absent.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
shared=${RTLS_SHARED_DIR:-$root/../shared}
home=$shared/design/CONTRACT.md
if [[ ! -f $home ]]; then
  echo "skip: $home is absent (the contract's home); docs/CONTRACT.md not compared"
  exit 77
fi
if ! diff -u "$home" "$root/docs/CONTRACT.md"; then
  echo "docs/CONTRACT.md differs from $home: copy it again (cp $home docs/CONTRACT.md)" >&2
  exit 1
fi
echo "docs/CONTRACT.md is the contract of $home"
