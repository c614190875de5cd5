#!/usr/bin/env bash
# The demo through the service: starts the daemon on the embedded SQLite store, submits
# scenes/demo.json, follows it to the end (a progress line per tap), prints Phi(n), stops the daemon.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh > build-demo.log 2>&1 || { cat build-demo.log; exit 1; }
rm -f demo.db demo.db-wal demo.db-shm
port=${TAPLAB_DEMO_PORT:-18080}
./build/taplab serve --db demo.db --port "$port" --workers "$(nproc)" 2> demo-server.log &
server=$!
trap 'kill -TERM $server 2>/dev/null; wait $server 2>/dev/null || true' EXIT
for _ in $(seq 100); do
  curl -fs "http://127.0.0.1:$port/v1/health" > /dev/null && break
  sleep 0.1
done
./build/taplab submit scenes/demo.json --server "http://127.0.0.1:$port" --follow
echo "the daemon's log is in demo-server.log; the records in demo.db"
echo "(sqlite3 demo.db 'select realization, tap, phi from taps')"
