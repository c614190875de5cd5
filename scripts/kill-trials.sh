#!/usr/bin/env bash
# Kill trials (docs/RELIABILITY.md): N trials of SIGKILLing the daemon at random moments (seeded)
# while it runs several jobs, restarting it on the same SQLite store each time; every job must end
# done with every tap exactly once, the same bits as an uninterrupted run, and the store must pass
# PRAGMA integrity_check. Writes one line per trial, as it ends, to
# bench/results/<date>-kill-trials-<cpu>-<n>cores.txt (and the terminal).
#
#   bash scripts/kill-trials.sh N [--seed S] [--kills K] [--jobs J] ...   (scripts/kill_trials.py -h)
#
# Needs a built taplab (scripts/build.sh); ~25 s a trial on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 1 ]; then
  echo "usage: bash scripts/kill-trials.sh N [options of scripts/kill_trials.py]" >&2
  exit 2
fi
BIN=${TAPLAB:-build/taplab}
if [ ! -x "$BIN" ]; then bash scripts/build.sh; fi
BENCH_DIR=$PWD/bench
. bench/common.sh
bench_result_file "kill-trials-"
{
  echo "# taplab kill trials, $(date -u '+%F %H:%M UTC'), commit $(git rev-parse --short HEAD 2>/dev/null || echo '?')"
  bench_machine | sed 's/^/# /'
} > "$OUT"
python3 scripts/kill_trials.py "$@" --binary "$BIN" --out "$OUT"
