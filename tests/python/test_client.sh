#!/usr/bin/env bash
# The Python client (clients/python/taplab_client.py) against a real daemon: starts `taplab serve`
# with --auth on a free loopback port and a temporary SQLite store, runs tests/python/test_client.py
# against it, and stops the daemon however the checks end.
#
# usage: bash tests/python/test_client.sh TAPLAB_BINARY   (CTest passes $<TARGET_FILE:taplab>)
set -euo pipefail

[ $# -eq 1 ] && [ -x "$1" ] || { echo "usage: bash tests/python/test_client.sh TAPLAB_BINARY" >&2; exit 2; }
taplab="$1"
here="$(cd "$(dirname "$0")" && pwd)"
tmp="$(mktemp -d)"
server=""
stop() {
  if [ -n "$server" ]; then
    kill -TERM "$server" 2>/dev/null || true
    wait "$server" 2>/dev/null || true
  fi
  rm -rf "$tmp"
}
trap stop EXIT

TAPLAB_TOKEN="$("$taplab" token add pyclient --file "$tmp/tokens.json")"
export TAPLAB_TOKEN
unset TAPLAB_SERVER

# A port nobody listens on now; another process could take it before the daemon binds, so a
# daemon that exits at start is retried on a new one (as tests/http/helpers.hpp's start_daemon).
for attempt in 1 2 3 4 5; do
  port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
  "$taplab" serve --store "$tmp/lab.db" --bind 127.0.0.1 --port "$port" --workers 1 \
    --auth "$tmp/tokens.json" 2>"$tmp/serve.log" &
  server=$!
  up=""
  for _ in $(seq 1 150); do
    kill -0 "$server" 2>/dev/null || break
    if python3 -c "import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=1)" \
        "http://127.0.0.1:$port/v1/health" 2>/dev/null; then
      up=1
      break
    fi
    sleep 0.1
  done
  [ -n "$up" ] && break
  kill -TERM "$server" 2>/dev/null || true
  wait "$server" 2>/dev/null || true
  server=""
done
if [ -z "$up" ]; then
  echo "test_client: taplab serve did not start; its log:" >&2
  cat "$tmp/serve.log" >&2
  exit 1
fi

if ! timeout 50 python3 "$here/test_client.py" "http://127.0.0.1:$port"; then
  echo "test_client: FAIL; the daemon's log:" >&2
  tail -n 40 "$tmp/serve.log" >&2
  exit 1
fi
