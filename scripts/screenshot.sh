#!/usr/bin/env bash
# Renders the service's HTML page (GET /) in headless Chromium and writes a PNG, to check by eye
# that the page and its SVG plots display without JavaScript. Usage:
#   bash scripts/screenshot.sh [URL] [OUT.png]      (default http://127.0.0.1:8080/ page.png)
set -euo pipefail
url=${1:-http://127.0.0.1:8080/}
out=${2:-page.png}
if ! command -v chromium > /dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium > /dev/null
fi
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --window-size=1400,1800 --hide-scrollbars \
  --screenshot="$out" "$url" 2> /dev/null
echo "wrote $out"
