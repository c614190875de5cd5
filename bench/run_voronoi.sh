#!/usr/bin/env bash
# taplab's CGAL Voronoi volumes against voro++ on the same packings (bench/README.md, "Voronoi"):
# per-grain volumes compared, both codes timed alternately in one process.
#
#   bash bench/run_voronoi.sh
#
# Installs the Debian package voro++-dev if it is missing (a dependency of this benchmark only),
# builds taplab_bench_voronoi in Release, builds the two packings (cached in bench/work/voronoi/;
# the 1600-grain bed is the engine's dry pour, ~30 s; the 50 000-grain pack ~1-2 min) and runs.
# Output: bench/results/<date>-voronoi-<cpu>-<n>cores.txt (and the terminal).
#
# Knobs (environment): RUNS (5), TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work),
# FORCE_PREPARE=1 to rebuild the packings (they are rebuilt anyway when the binary is newer).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
RUNS=${RUNS:-5}
export LC_ALL=C

mkdir -p "$WORK/voronoi" "$BENCH_DIR/results"

# --- 1. voro++ (benchmark-only dependency) -----------------------------------------------------
if ! dpkg-query -W -f='${Status}' voro++-dev 2>/dev/null | grep -q "install ok installed"; then
  echo "installing voro++-dev ..." >&2
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends voro++-dev
fi

# --- 2. Build (Release) -----------------------------------------------------------------------
bench_build taplab_bench_voronoi "$WORK/voronoi/build.log"

for s in bed_1600 dense_50000; do
  f="$WORK/voronoi/$s.pack"
  if [ -f "$f" ] && { [ "${FORCE_PREPARE:-0}" = 1 ] || [ "$BIN" -nt "$f" ]; }; then rm -f "$f"; fi
done

# --- Output file ------------------------------------------------------------------------------
bench_results "voronoi-"

echo "taplab (CGAL) vs voro++ Voronoi volumes, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  CGAL:      Debian package libcgal-dev $(dpkg-query -W -f='${Version}' libcgal-dev 2>/dev/null || echo '?')"
echo "  voro++:    Debian package voro++-dev $(dpkg-query -W -f='${Version}' voro++-dev 2>/dev/null || echo '?')"
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo
echo "Both codes single thread, in one process, alternately, $RUNS runs each: every grain's cell"
echo "volume, floor grains included (the service's call: observables::voronoi_cells with its"
echo "default options; voro++: container periodic in x and y, walls at its z faces, c_loop_all +"
echo "compute_cell + volume, grid of blocks set in the process to voro++'s fastest). Same domain:"
echo "x, y periodic with period L, walls at z = 0 and d above the highest centre."
echo

"$BIN" --runs "$RUNS" --cache "$WORK/voronoi"

echo
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
