#!/usr/bin/env bash
# Where a tap's steps go (docs/ACCURACY.md, "Settling"): taplab_settling on the paper's scene at
# V = 0.2 cm/s and on 400 grains (L = 5 cm) at V = 1.0 cm/s, every rest criterion on the same
# prepared beds.
#
#   bash bench/run_settling.sh
#
# Output: bench/results/<date>-settling-<case>-<cpu>-<n>cores.txt, written as the taps finish.
# Steps are exact and reproducible bit for bit; wall times are this machine's at that moment.
# The prepared beds are kept in $TAPLAB_BENCH_WORK/beds and reused by a later run.
#
# Knobs (environment): CASES ("paper v1"), SEEDS (4), FIRST_SEED (1: seeds 1 .. SEEDS), TAPS (10),
# JOBS (2), CRITERIA
# (strict,jammed,jammed4,energy), TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
CASES=${CASES:-paper v1}
SEEDS=${SEEDS:-4}
FIRST_SEED=${FIRST_SEED:-1}
TAPS=${TAPS:-10}
JOBS=${JOBS:-2}
CRITERIA=${CRITERIA:-strict,jammed,jammed4,energy}
export LC_ALL=C

mkdir -p "$WORK/beds" "$BENCH_DIR/results"
bench_build taplab_settling "$WORK/settling-build.log"

for case in $CASES; do
  case $case in
    paper) args=(--grains 1600 --side 10 --velocity 0.2) ;;
    v1) args=(--grains 400 --side 5 --velocity 1.0) ;;
    *) echo "run_settling.sh: unknown case '$case' (paper, v1)" >&2; exit 2 ;;
  esac
  args+=(--taps "$TAPS" --seeds "$SEEDS" --first-seed "$FIRST_SEED" --jobs "$JOBS" --criteria "$CRITERIA" --beds "$WORK/beds")
  bench_result_file "settling-$case-"
  {
    echo "# taplab_settling ${args[*]/#$WORK/bench/work}"
    echo "# $(date -u '+%F %H:%M UTC'); wall times are this machine's at that moment (shared hosts: +-50 %); steps are exact"
    bench_machine | sed 's/^/# /'
    echo "#   load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
    "$BIN" "${args[@]}"
    echo "# load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
  } | tee "$OUT"
  echo "wrote $OUT" >&2
done
