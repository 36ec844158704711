#!/usr/bin/env bash
# The main job: set up (tools/setup.sh), build, and start the server on the demo warehouse with the
# built-in simulator. Open the URL it prints. Ctrl-C stops it cleanly. Builds only the server
# (tools/test.sh builds the tests, benchmarks and tools).
#   PORT=8080 (default) DB=rtls-demo.db (default)
set -euo pipefail
cd "$(dirname "$0")/.."
RTLS_WITH_WEB=1 RTLS_WEB_BROWSER=0 RTLS_BUILD_TARGETS=rtls-server bash tools/setup.sh
BUILD_DIR=${RTLS_BUILD_DIR:-build}
exec "$BUILD_DIR/server/rtls-server" --site config/demo-warehouse.json \
  --db "${DB:-rtls-demo.db}" --port "${PORT:-8080}" --simulate "$@"
