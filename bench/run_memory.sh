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
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
TAPS=${TAPS:-1}
export LC_ALL=C

mkdir -p "$WORK" "$BENCH_DIR/results"

echo "building taplab_bench_memory (Release) ..." >&2
cmake -S "$BENCH_DIR" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release > "$WORK/memory-build.log" 2>&1 ||
  { cat "$WORK/memory-build.log" >&2; exit 1; }
cmake --build "$BUILD" -j1 --target taplab_bench_memory >> "$WORK/memory-build.log" 2>&1 ||
  { cat "$WORK/memory-build.log" >&2; exit 1; }
BIN=$BUILD/taplab_bench_memory

cpu_model=$(awk -F': *' '/^model name/ {print $2; exit}' /proc/cpuinfo)
cores=$(grep -c '^processor' /proc/cpuinfo)
slug=$(printf '%s' "$cpu_model" | tr 'A-Z' 'a-z' | sed -e 's/([^)]*)//g' -e 's/[^a-z0-9]\+/-/g' \
       -e 's/^-//' -e 's/-$//')
OUT="$BENCH_DIR/results/$(date +%F)-memory-${slug}-${cores}cores.txt"
exec > >(tee "$OUT")

echo "taplab: the engine's memory per grain, $(date -u '+%F %H:%M UTC')"
echo
echo "Machine"
echo "  CPU:       $cpu_model ($cores logical cores in /proc/cpuinfo)"
echo "  memory:    $(awk '/^MemTotal/ {printf "%.1f GiB", $2 / 1048576}' /proc/meminfo)"
echo "  OS:        $(. /etc/os-release && echo "$PRETTY_NAME"), kernel $(uname -r)"
echo "  compiler:  $(c++ --version | head -1)"
echo "  glibc:     $(ldd --version | head -1)"
echo
echo "Heap bytes counted by replacing operator new/delete (malloc_usable_size of every block):"
echo "'held' is what the realization (Simulation + floor) holds at rest after the preparation and"
echo "$TAPS tap(s), 'peak' the most it held on the way; the default scene (the paper's: contact,"
echo "friction, drag with the exact local fraction) with the bed's grains and side, seed 1."
echo

for s in bed_1600 bed_6400; do "$BIN" "$s" --taps "$TAPS"; echo; done
