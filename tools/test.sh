#!/usr/bin/env bash
# The test command: set up (tools/setup.sh), build, and run every test with ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
RTLS_WITH_WEB=1 bash tools/setup.sh
BUILD_DIR=${RTLS_BUILD_DIR:-build}
ctest --test-dir "$BUILD_DIR" --output-on-failure -j"$(nproc)" "$@"
