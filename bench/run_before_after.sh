#!/usr/bin/env bash
# The engine's speed before and after a change that is not meant to change it: builds
# taplab_bench at BASE (a git revision, in a worktree under bench/work/) and at the working tree,
# and times both ALTERNATELY, single thread, RUNS times per scene, the order swapped every run, on
# the scenes of bench/run_vs_lammps.sh: bed_1600 at rest and the same bed lifted by the fluid
# (lifted_1600). Both builds must also give the same state bits (the hash in their output).
#
#   BASE=e975921 bash bench/run_before_after.sh
#
# Knobs (environment): BASE (required), RUNS (7), STEPS_1600 (100000), STEPS_LIFTED (50000),
# TAPLAB_BENCH_WORK (bench/work). Output: bench/results/<date>-before-after-<machine>.txt.
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$BENCH_DIR/.." && pwd)
: "${BASE:?set BASE to the revision to compare with, e.g. BASE=e975921}"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
RUNS=${RUNS:-7}
STEPS_1600=${STEPS_1600:-100000}
STEPS_LIFTED=${STEPS_LIFTED:-50000}
export OMP_NUM_THREADS=1 LC_ALL=C
mkdir -p "$WORK" "$BENCH_DIR/results"

# --- Builds -----------------------------------------------------------------------------------
BUILD=$BENCH_DIR/build
. "$BENCH_DIR/common.sh"
bench_build taplab_bench "$WORK/build.log"
AFTER=$BIN
base_rev=$(git -C "$ROOT" rev-parse --short "$BASE")
BASE_TREE=$WORK/base-$base_rev
if [ ! -d "$BASE_TREE" ]; then
  git -C "$ROOT" worktree add --detach "$BASE_TREE" "$BASE" > /dev/null
fi
( BENCH_DIR=$BASE_TREE/bench BUILD=$BASE_TREE/bench/build; . "$BASE_TREE/bench/common.sh"
  bench_build taplab_bench "$WORK/build-base.log" )
BEFORE=$BASE_TREE/bench/build/taplab_bench

# --- Scenes (prepared once by the current build; both read the same files) ---------------------
BIN=$AFTER bench_prepare bed_1600 lifted_1600

bench_results "before-after-"
echo "taplab_bench before ($base_rev) and after ($(git -C "$ROOT" rev-parse --short HEAD)$(git -C "$ROOT" diff --quiet || echo '+changes')), $(date -u '+%F %H:%M UTC')"
bench_machine
echo
for s in bed_1600 lifted_1600; do
  case $s in bed_1600) steps=$STEPS_1600 ;; lifted_1600) steps=$STEPS_LIFTED ;; esac
  echo "Timing: $s, $steps steps, $RUNS runs each, alternating, the order swapped every run"
  printf '  %-3s | %-9s %-9s | %-9s %-9s | %s\n' run before_s cpu_s after_s cpu_s "after/before (cpu)"
  : > "$WORK/$s.ba.ratio"; : > "$WORK/$s.ba.before"; : > "$WORK/$s.ba.after"
  for i in $(seq 1 "$RUNS"); do
    if [ $((i % 2)) = 1 ]; then
      b=$("$BEFORE" run "$s" "$steps" --dir "$WORK"); a=$("$AFTER" run "$s" "$steps" --dir "$WORK")
    else
      a=$("$AFTER" run "$s" "$steps" --dir "$WORK"); b=$("$BEFORE" run "$s" "$steps" --dir "$WORK")
    fi
    hb=$(field state_hash <<< "$b"); ha=$(field state_hash <<< "$a")
    if [ "$hb" != "$ha" ]; then echo "  the builds disagree: hash $hb before, $ha after" >&2; exit 1; fi
    bc=$(field cpu_seconds <<< "$b"); ac=$(field cpu_seconds <<< "$a")
    echo "$bc" >> "$WORK/$s.ba.before"; echo "$ac" >> "$WORK/$s.ba.after"
    awk -v a="$ac" -v b="$bc" 'BEGIN {printf "%.4f\n", a / b}' >> "$WORK/$s.ba.ratio"
    printf '  %-3s | %-9s %-9s | %-9s %-9s | %s\n' "$i" "$(field seconds <<< "$b")" "$bc" \
      "$(field seconds <<< "$a")" "$ac" "$(tail -1 "$WORK/$s.ba.ratio")"
  done
  echo "  median cpu seconds: before $(median < "$WORK/$s.ba.before"), after $(median < "$WORK/$s.ba.after");" \
       "median of the paired ratios after/before = $(median < "$WORK/$s.ba.ratio")" \
       "(range $(span < "$WORK/$s.ba.ratio")); state hash $ha in both"
  echo
done
echo "load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
echo "Reproduce: BASE=$base_rev bash bench/run_before_after.sh   (RUNS=$RUNS STEPS_1600=$STEPS_1600 STEPS_LIFTED=$STEPS_LIFTED)"
