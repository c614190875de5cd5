#!/usr/bin/env bash
# Hard scenes (docs/RELIABILITY.md): deliberately hard cases, each run to completion by
# `taplab run`, each allowed to end done (all values finite, no grain lost) or with a clear,
# specific error; the table goes to bench/results/<date>-hard-scenes-<cpu>-<n>cores.txt.
#
#   bash scripts/hard-scenes.sh [--heavy]     # --heavy: also a 20 000-grain column (long)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${TAPLAB:-build/taplab}
if [ ! -x "$BIN" ]; then bash scripts/build.sh; fi
BENCH_DIR=$PWD/bench
. bench/common.sh
bench_result_file "hard-scenes-"
{
  echo "# taplab hard scenes, $(date -u '+%F %H:%M UTC'), commit $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
  bench_machine | sed 's/^/# /'
  echo
} > "$OUT"
python3 scripts/hard_scenes.py --binary "$BIN" --out "$OUT" "$@"
