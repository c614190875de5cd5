#!/usr/bin/env bash
# Thread scaling of the engine alone: the settled 6400- and 1600-grain beds stepped with 1 and
# THREADS_MAX threads, alternately, RUNS times each (bench/README.md). The same as the Threads
# section of run_vs_lammps.sh, with more runs and without LAMMPS, to be run when the machine is
# otherwise idle: two threads need two free cores at every step.
#
#   bash bench/run_threads.sh
#
# Builds taplab_bench in Release, prepares the beds if needed (shares bench/work/ with
# run_vs_lammps.sh). Output: bench/results/<date>-threads-<machine>.txt (and the terminal).
# Knobs (environment): RUNS (7), STEPS_1600 (50000), STEPS_6400 (12500), THREADS_MAX (2),
# TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
RUNS=${RUNS:-7}
STEPS_1600=${STEPS_1600:-50000}
STEPS_6400=${STEPS_6400:-12500}
THREADS_MAX=${THREADS_MAX:-2}
export OMP_NUM_THREADS=1
export LC_ALL=C
# shellcheck source=bench/common.sh
. "$BENCH_DIR/common.sh"
mkdir -p "$WORK" "$BENCH_DIR/results"

bench_build taplab_bench "$WORK/build.log"
bench_prepare bed_1600 bed_6400

bench_results "threads-"
echo "taplab thread scaling, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo
bench_threads bed_6400 "$STEPS_6400"
bench_threads bed_1600 "$STEPS_1600"
echo "load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
