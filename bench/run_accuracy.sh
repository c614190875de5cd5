#!/usr/bin/env bash
# What accuracy costs in time (docs/ACCURACY.md): the document's two sweeps, each knob varied
# alone on the same prepared packs, with the options the document's tables were made with.
#
#   bash bench/run_accuracy.sh
#
# Builds taplab_accuracy in Release, then runs
#   energy: 400 grains, L = 5 cm, 5 taps, 4 seeds, the default (energy) rest criterion, every knob
#           (~3-4 min on a 2-core VM);
#   strict: 150 grains, L = 4 cm, 3 taps, 3 seeds, the strict rest criterion, dt, k_n, rest, Phi_l
#           (~5 min).
# Output: bench/results/<date>-accuracy-<sweep>-<cpu>-<n>cores.txt (and the terminal), and the
# figures docs/accuracy-<sweep>.svg (overwritten: they are the document's plots; git diff shows
# whether they moved). Steps per tap are exact and reproducible bit for bit; wall times are this
# machine's at that moment.
#
# Knobs (environment): SWEEPS ("energy strict"), JOBS (2: realizations run side by side),
# TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
SWEEPS=${SWEEPS:-energy strict}
JOBS=${JOBS:-2}
DOCS=$(cd "$BENCH_DIR/.." && pwd)/docs
export LC_ALL=C

mkdir -p "$WORK" "$BENCH_DIR/results"
bench_build taplab_accuracy "$WORK/accuracy-build.log"

for sweep in $SWEEPS; do
  case $sweep in
    energy) args=(--grains 400 --side 5 --taps 5 --seeds 4) ;;
    strict) args=(--grains 150 --side 4 --taps 3 --seeds 3 --strict --knobs dt,kn,rest,lf) ;;
    *) echo "run_accuracy.sh: unknown sweep '$sweep' (energy, strict)" >&2; exit 2 ;;
  esac
  args+=(--jobs "$JOBS" --svg "$DOCS/accuracy-$sweep.svg")
  bench_result_file "accuracy-$sweep-"
  {
    echo "# taplab_accuracy ${args[*]/#$DOCS/docs}"
    echo "# $(date -u '+%F %H:%M UTC'); wall times are this machine's at that moment (shared hosts: +-50 %); steps per tap are exact"
    bench_machine | sed 's/^/# /'
    echo "#   load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
    "$BIN" "${args[@]}"
    echo "# load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
  } | tee "$OUT"
  echo "wrote $OUT and docs/accuracy-$sweep.svg" >&2
done
