#!/usr/bin/env bash
# Installs what the project needs on Debian 12 (only what is missing), then configures and builds.
# Used by tools/run.sh and tools/test.sh; safe to run again.
#   RTLS_BUILD_TARGETS="rtls-server" builds only those targets (tools/run.sh); default: everything.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ninja-build pkg-config ccache git
  libeigen3-dev libceres-dev nlohmann-json3-dev libgtest-dev libgmock-dev libbenchmark-dev
  libsqlite3-dev sqlite3 liblz4-dev libcpp-httplib-dev libboost-dev libboost-system-dev
  libpq-dev postgresql-15
  nats-server libnats-dev  # --bus nats://... (bus/); the bus tests start a nats-server on loopback
  mosquitto-clients  # tests/bus: MQTT ingest through the nats-server MQTT listener (mosquitto_pub)
  python3-prometheus-client  # tests/server/metrics_prometheus_test.py parses /metrics with it
  python3 python3-jsonschema
  curl  # tests/server/readme_examples_test.sh runs the README's curl examples (it skips without)
  clang-format  # the repo_format test runs tools/format.sh --check (it skips without)
)
# clang and its sanitizer/libFuzzer runtimes for tools/fuzz.sh, clang-tidy for tools/tidy.sh:
# RTLS_WITH_CLANG=1.
if [ "${RTLS_WITH_CLANG:-0}" = 1 ]; then PACKAGES+=(clang-14 libclang-rt-14-dev clang-tidy); fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
echo "setup: [1/4] Debian packages (${#PACKAGES[@]} needed, ${#missing[@]} missing)"
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# Packages only (tools/sanitize.sh and tools/fuzz.sh configure their own build folders).
if [ "${RTLS_SETUP_NO_BUILD:-0}" = 1 ]; then exit 0; fi

# The map page's npm packages (and, for the browser tests, Chromium): RTLS_WITH_WEB=1.
if [ "${RTLS_WITH_WEB:-0}" = 1 ]; then
  echo "setup: [2/4] the map page's npm packages"
  bash tools/web-setup.sh
fi

BUILD_DIR=${RTLS_BUILD_DIR:-build}
echo "setup: [3/4] configure ($BUILD_DIR/)"
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=${RTLS_BUILD_TYPE:-RelWithDebInfo} \
  ${RTLS_CMAKE_ARGS:-} >/dev/null
targets=()
for t in ${RTLS_BUILD_TARGETS:-}; do targets+=(--target "$t"); done
echo "setup: [4/4] build ${RTLS_BUILD_TARGETS:-every target} on $(nproc) cores (ninja counts [done/total])"
cmake --build "$BUILD_DIR" -j"$(nproc)" "${targets[@]}"
