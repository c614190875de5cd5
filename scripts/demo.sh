#!/usr/bin/env bash
# The demo: a small pack tapped 20 times; one progress line per tap, then the JSON summary.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh > build-demo.log 2>&1 || { cat build-demo.log; exit 1; }
rm -f demo.db demo.db-wal demo.db-shm
./build/taplab run scenes/demo.json --db demo.db --dump demo-final.xyz --threads "$(nproc)"
echo "per-tap records are in demo.db (sqlite3 demo.db 'select realization, tap, phi from taps')"
