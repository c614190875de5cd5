#!/usr/bin/env bash
# The engine's memory per grain on the 1600- and 6400-grain beds (bench/README.md, "Memory").
#
#   bash bench/run_memory.sh
#
# Builds taplab_bench_memory in Release and runs it on each bed, each in its own process: the
# realization is prepared (the dry pour; ~30 s and ~2-4 min on a 2-core VM) and tapped TAPS
# times, and the heap bytes it holds are counted exactly (replaced operator new/delete).
# Output: bench/results/<date>-memory-<cpu>-<n>cores.txt (and the terminal).
#
# Knobs (environment): TAPS (1), TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
TAPS=${TAPS:-1}
export LC_ALL=C

mkdir -p "$WORK" "$BENCH_DIR/results"

bench_build taplab_bench_memory "$WORK/memory-build.log"

bench_results "memory-"

echo "taplab: the engine's memory per grain, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  glibc:     $(ldd --version | head -1)"
echo
echo "Heap bytes counted by replacing operator new/delete (malloc_usable_size of every block):"
echo "'held' is what the realization (Simulation + floor) holds at rest after the preparation and"
echo "$TAPS tap(s), 'peak' the most it held on the way; the default scene (the paper's: contact,"
echo "friction, drag with the exact local fraction) with the bed's grains and side, seed 1."
echo

for s in bed_1600 bed_6400; do "$BIN" "$s" --taps "$TAPS"; echo; done
