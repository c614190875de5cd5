#!/usr/bin/env bash
# What storing a tap costs against the tap's wall time, on the 1600-grain bed (bench/README.md,
# "Storing a tap").
#
#   bash bench/run_store.sh
#
# Builds taplab_bench_store in Release, prepares the default scene's bed and taps it (the wall time
# of a tap, measured here: MEASURED_TAPS default-scene taps and one with the strict rest criterion
# of scenes/paper.json, ~3-5 min in all on a 2-core VM), then stores TAPS taps twice through the
# real store (the default scene; every observable at its default schedule) in a SQLite file under
# bench/work/store/, as the daemon's workers do.
# Output: bench/results/<date>-store-<cpu>-<n>cores.txt (and the terminal).
#
# Knobs (environment): TAPS (200), MEASURED_TAPS (3), STRICT_TAP (1; 0 skips the strict tap),
# TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
TAPS=${TAPS:-200}
MEASURED_TAPS=${MEASURED_TAPS:-3}
STRICT_TAP=${STRICT_TAP:-1}
export LC_ALL=C

mkdir -p "$WORK/store" "$BENCH_DIR/results"

bench_build taplab_bench_store "$WORK/store/build.log"

bench_results "store-"

echo "taplab: the cost of storing a tap against the tap, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  SQLite:    $(sqlite3 --version 2>/dev/null | cut -d' ' -f1 || echo '?') (Debian libsqlite3-dev $(dpkg-query -W -f='${Version}' libsqlite3-dev 2>/dev/null || echo '?'))"
echo "  store on:  $(df -T "$WORK/store" | awk 'NR == 2 {print $2 " (" $1 ")"}')"
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo

args=(--taps "$TAPS" --measured-taps "$MEASURED_TAPS" --db "$WORK/store/bench.db")
if [ "$STRICT_TAP" = 1 ]; then args+=(--strict-tap); fi
"$BIN" "${args[@]}"

echo
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
