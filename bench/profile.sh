#!/usr/bin/env bash
# Where taplab's time goes on bed_1600 (bench/README.md).
#
#   bash bench/profile.sh
#
# Builds taplab_bench in Release with debug information (-g only: the same -O3 code, plus line
# tables), prepares bed_1600 if needed (shares bench/work/ with run_vs_lammps.sh), then
#  - perf (sampling the cpu-clock, self time per function and per source line), if perf works;
#  - valgrind --tool=callgrind on a short run (instructions, self and inclusive per function).
# Output: bench/results/profile-<date>.txt (and the terminal).
#
# Knobs (environment): PERF_STEPS (20000), CALLGRIND_STEPS (1000), TAPLAB_BENCH_WORK (bench/work),
# TAPLAB_PROFILE_BUILD (bench/build-profile).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BUILD=${TAPLAB_PROFILE_BUILD:-$BENCH_DIR/build-profile}
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}
PERF_STEPS=${PERF_STEPS:-20000}
CALLGRIND_STEPS=${CALLGRIND_STEPS:-1000}
SCENE=bed_1600
export OMP_NUM_THREADS=1
export LC_ALL=C
mkdir -p "$WORK" "$BENCH_DIR/results"

echo "building taplab_bench (Release + -g) ..." >&2
cmake -S "$BENCH_DIR" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS=-g \
  > "$WORK/build-profile.log" 2>&1 || { cat "$WORK/build-profile.log" >&2; exit 1; }
cmake --build "$BUILD" -j1 --target taplab_bench >> "$WORK/build-profile.log" 2>&1 ||
  { cat "$WORK/build-profile.log" >&2; exit 1; }
BIN=$BUILD/taplab_bench

if [ ! -f "$WORK/$SCENE.state" ]; then
  echo "preparing $SCENE ..." >&2
  "$BIN" prepare "$SCENE" "$WORK" > "$WORK/$SCENE.prepare.txt"
fi

OUT="$BENCH_DIR/results/profile-$(date +%F).txt"
exec > >(tee "$OUT")

cpu_model=$(awk -F': *' '/^model name/ {print $2; exit}' /proc/cpuinfo)
echo "Profile of taplab_bench run $SCENE, $(date -u '+%F %H:%M UTC')"
echo "  CPU: $cpu_model ($(grep -c '^processor' /proc/cpuinfo) cores), $(c++ --version | head -1)"
echo "  build: Release (-O3 -DNDEBUG -ffp-contract=off) plus -g; load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "  the shear springs start at zero (as in the benchmark), constant drag A = 1000 g/s"
echo
echo "Plain run of the profiled binary:"
"$BIN" run "$SCENE" "$PERF_STEPS" --dir "$WORK" | sed 's/^/  /'
echo

REPO=$(cd "$BENCH_DIR/.." && pwd)
# Names without their namespaces, paths relative to the repository, so the tables read.
tidy() {
  sed -e 's/taplab::engine:://g' -e 's/(anonymous namespace):://g' -e "s|$REPO/||g" \
      -e 's|/usr/include/c++/[0-9]*/|<c++>/|g' -e 's/std::span<Vec3 const, [0-9]*ul>/span<Vec3>/g'
}
# perf's "NN.NN%  file:line" rows, each followed by the text of that line.
with_source() {
  while read -r pct where; do
    file=${where%:*}; line=${where##*:}
    text=""
    for f in "$REPO/$file" "$REPO/engine/$file" "$file"; do
      if [ -f "$f" ] && [[ $line =~ ^[0-9]+$ ]]; then text=$(sed -n "${line}p" "$f" | sed 's/^ *//'); break; fi
    done
    printf '  %7s  %-24s %s\n' "$pct" "$where" "$text" | cut -c1-150
  done
}
# callgrind_annotate splits a function by the file of each inlined line: per function, sum the
# self costs ($2 = sum), or take the largest inclusive cost ($2 = max: the entry of the function's
# own file is the whole of it, the others are parts of it).
per_function() {
  awk -v mode="$2" '/PROGRAM TOTALS/ { total = $1; gsub(",", "", total); next }
       /file:function/ { table = 1; next }
       table && /^ *[0-9,]+ +\(/ {
         n = $1; gsub(",", "", n); n += 0; $1 = ""; $2 = ""; sub(/^ +/, "");
         f = $0; sub(/^[^:]*:/, "", f); sub(/ \[[^]]*\]$/, "", f)
         if (mode == "max") { if (n > sum[f]) sum[f] = n } else sum[f] += n
       }
       END { for (f in sum) printf "%6.2f%%  %s\n", 100 * sum[f] / total, f }' | sort -rn |
    awk -v k="$1" 'NR <= k'  # not head: an early exit would fail the pipeline (pipefail)
}

if perf record -e cpu-clock -o /dev/null -- true > /dev/null 2>&1; then
  echo "== perf: $PERF_STEPS steps, cpu-clock sampling at 2 kHz, self time =="
  perf record -e cpu-clock -F 2000 -o "$WORK/perf.data" -- \
    "$BIN" run "$SCENE" "$PERF_STEPS" --dir "$WORK" > /dev/null 2> "$WORK/perf-record.log"
  echo "-- per function --"
  perf report -i "$WORK/perf.data" --stdio --no-children --sort symbol --percent-limit 0.3 \
    2> /dev/null | grep -v '^#' | grep -v '^$' | tidy | sed 's/[[:space:]]*-[[:space:]]*-[[:space:]]*$//' |
    cut -c1-150
  echo "-- per source line (functions inlined into their callers show here) --"
  perf report -i "$WORK/perf.data" --stdio --no-children --sort srcline --percent-limit 1 \
    2> /dev/null | grep -v '^#' | grep -v '^$' | tidy | with_source
  echo
else
  echo "== perf not usable here (no permission or no perf): callgrind only =="
  echo
fi

if command -v valgrind > /dev/null; then
  echo "== callgrind: $CALLGRIND_STEPS steps (instructions; setup and file reading included) =="
  valgrind --tool=callgrind --callgrind-out-file="$WORK/callgrind.out" \
    "$BIN" run "$SCENE" "$CALLGRIND_STEPS" --dir "$WORK" > /dev/null 2> "$WORK/callgrind.log"
  echo "-- self (exclusive), % of all instructions --"
  callgrind_annotate --auto=no --threshold=100 "$WORK/callgrind.out" 2> /dev/null | tidy |
    per_function 15 sum |
    cut -c1-150
  echo "-- inclusive --"
  callgrind_annotate --auto=no --inclusive=yes --threshold=100 "$WORK/callgrind.out" 2> /dev/null | tidy |
    per_function 15 max | cut -c1-150
else
  echo "== valgrind not installed: no callgrind section =="
fi
echo
echo "Reproduce: bash bench/profile.sh   (PERF_STEPS=$PERF_STEPS CALLGRIND_STEPS=$CALLGRIND_STEPS)"
