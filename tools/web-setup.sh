#!/usr/bin/env bash
# Installs what the map page (web/) and its browser tests (tests/web) need on Debian 12: Chromium, and Node
# with npm where missing (Debian packages), then the pinned npm packages into web/node_modules (npm ci from
# web/package-lock.json). The server serves web/ with its node_modules, so the page works offline.
# Safe to run again. Never downloads a browser of its own: the tests use /usr/bin/chromium.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
# Chromium only for the browser tests: RTLS_WEB_BROWSER=0 (tools/run.sh) skips it.
if [ "${RTLS_WEB_BROWSER:-1}" != 0 ]; then [ -x /usr/bin/chromium ] || missing+=(chromium); fi
command -v node >/dev/null || missing+=(nodejs)
command -v npm >/dev/null || missing+=(npm)  # a Node from elsewhere may bring its own npm
if [ ${#missing[@]} -gt 0 ]; then
  echo "web-setup: installing ${missing[*]}"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# npm ci only when web/node_modules is missing or older than the lock file.
stamp=web/node_modules/.package-lock.json
if [ ! -f "$stamp" ] || [ web/package-lock.json -nt "$stamp" ] ||
   [ ! -f web/node_modules/leaflet/dist/leaflet.js ] || [ ! -f web/node_modules/playwright-core/index.mjs ]; then
  echo "web-setup: npm ci in web/"
  PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --prefix web --no-audit --no-fund
fi
echo "web-setup: node $(node --version), $(/usr/bin/chromium --version 2>/dev/null || echo 'no chromium'), web/node_modules ready"
