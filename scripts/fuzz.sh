#!/usr/bin/env bash
# The libFuzzer targets of fuzz/ (clang, AddressSanitizer + UndefinedBehaviorSanitizer):
#
#   bash scripts/fuzz.sh 60                          # every target for 60 s
#   TAPLAB_FUZZ_TARGETS="scene packing" bash scripts/fuzz.sh 300
#
# Configures build-fuzz/ (CC=clang CXX=clang++ -DTAPLAB_FUZZ=ON, no tests, no benchmarks), builds
# the targets (-j2 unless TAPLAB_FUZZ_JOBS says otherwise), and runs each for SECONDS on a copy of
# its committed seed corpus fuzz/corpus/<target>/ (build-fuzz/runs/<target>/: corpus/ grows there,
# the repository's corpus stays as committed). Prints per target the executions, exec/s, the
# coverage reached from the seeds, the inputs added, and the findings: the crash-, leak-, timeout-
# and oom- files libFuzzer wrote in build-fuzz/runs/<target>/findings/, each with the line that
# says what it was. libFuzzer stops a target at its first finding. Exit status 1 if any target
# found something. Reproduce one: build-fuzz/fuzz/fuzz_<target> <the file>.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-}
if ! [[ $seconds =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
  echo "usage: bash scripts/fuzz.sh SECONDS   (per target)" >&2
  exit 2
fi
targets=${TAPLAB_FUZZ_TARGETS:-scene packing checkpoint http}
dir=build-fuzz
jobs=${TAPLAB_FUZZ_JOBS:-2}

mkdir -p "$dir"
CC=clang CXX=clang++ cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTAPLAB_FUZZ=ON \
  -DTAPLAB_BUILD_TESTS=OFF -DTAPLAB_BUILD_BENCH=OFF > "$dir/configure.log" 2>&1 ||
  { cat "$dir/configure.log" >&2; exit 2; }
build_targets=()
for t in $targets; do build_targets+=("fuzz_$t"); done
cmake --build "$dir" -j "$jobs" --target "${build_targets[@]}"

# A sanitizer report ends the run with the stack; UBSan does not go on after one.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_stack_use_after_return=1:detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}

# One input may take this long before it counts as a hang (a sweep of 1000 children is validated
# child by child; the HTTP target waits up to 20 s for an answer itself).
timeout_for() { case $1 in http) echo 30 ;; *) echo 10 ;; esac; }
max_len_for() { case $1 in checkpoint) echo 16384 ;; http) echo 8192 ;; *) echo 8192 ;; esac; }
stat() { grep -a "^stat::$1:" "$2" | tail -1 | awk '{print $2}'; }

status=0
summary=()
for t in $targets; do
  run=$dir/runs/$t
  rm -rf "$run"
  mkdir -p "$run/corpus" "$run/findings"
  cp fuzz/corpus/"$t"/* "$run/corpus/"
  seeds=$(ls "$run/corpus" | wc -l)
  echo "== fuzz_$t: $seconds s from $seeds seeds (log: $run/log)"
  # The HTTP daemon's threads hold memory across inputs: leaks are checked at exit only.
  extra=()
  [ "$t" = http ] && extra+=(-detect_leaks=0)
  set +e
  "$dir/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout="$(timeout_for "$t")" -rss_limit_mb=4096 \
    -max_len="$(max_len_for "$t")" -print_final_stats=1 -artifact_prefix="$run/findings/" \
    "${extra[@]}" "$run/corpus" > "$run/log" 2>&1
  rc=$?
  set -e
  execs=$(stat number_of_executed_units "$run/log")
  rate=$(stat average_exec_per_sec "$run/log")
  added=$(stat new_units_added "$run/log")
  cov0=$(grep -a -m1 -E '^#[0-9]+[[:space:]]+INITED' "$run/log" | grep -o 'cov: [0-9]*' | awk '{print $2}')
  cov1=$(grep -a -E '^#[0-9]+[[:space:]]' "$run/log" | grep -o 'cov: [0-9]*' | tail -1 | awk '{print $2}')
  findings=$(ls "$run/findings" | wc -l)
  line=$(printf '%-10s %10s execs %8s exec/s  cov %s -> %s (+%s inputs)  findings %s' "$t" "${execs:-?}" \
    "${rate:-?}" "${cov0:-?}" "${cov1:-?}" "${added:-?}" "$findings")
  summary+=("$line")
  echo "$line"
  if [ "$findings" -gt 0 ] || [ "$rc" -ne 0 ]; then
    status=1
    [ "$findings" -eq 0 ] && echo "   fuzz_$t exited $rc without a finding file: see $run/log"
    for f in "$run/findings"/*; do
      [ -e "$f" ] || continue
      what=$(grep -a -m1 -E '==== taplab fuzz finding|terminate called after|ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer)|runtime error:' "$run/log" || true)
      echo "   $f: ${what:-see $run/log}"
      echo "   reproduce: $dir/fuzz/fuzz_$t $f"
    done
  fi
done
echo "== summary ($seconds s per target)"
printf '%s\n' "${summary[@]}"
exit "$status"
