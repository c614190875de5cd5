# Shared by bench/run_*.sh (sourced, after BENCH_DIR and BUILD are set): the Release build of one
# program, the results file named after the date and the machine, and the machine's description.

# bench_build TARGET LOG: configures bench/ in Release in $BUILD, builds TARGET; sets BIN.
bench_build() {
  local target=$1 log=$2
  echo "building $target (Release) ..." >&2
  cmake -S "$BENCH_DIR" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release > "$log" 2>&1 ||
    { cat "$log" >&2; exit 1; }
  cmake --build "$BUILD" -j1 --target "$target" >> "$log" 2>&1 || { cat "$log" >&2; exit 1; }
  BIN=$BUILD/$target
}

# bench_prepare SCENE...: the scenes taplab_bench ($BIN) knows, prepared into $WORK once (a
# state file there is reused).
bench_prepare() {
  local s
  for s in "$@"; do
    if [ ! -f "$WORK/$s.state" ]; then
      echo "preparing $s (a dry pour: a few minutes for bed_6400) ..." >&2
      "$BIN" prepare "$s" "$WORK" > "$WORK/$s.prepare.txt"
    fi
  done
}

# bench_result_file KIND: sets OUT to bench/results/<date>-<KIND><cpu>-<n>cores[-runN].txt (KIND ""
# or e.g. "store-"), a name no result file has yet, and cpu_model, cores (from /proc/cpuinfo, not
# nproc: that follows OMP_NUM_THREADS).
bench_result_file() {
  cpu_model=$(awk -F': *' '/^model name/ {print $2; exit}' /proc/cpuinfo)
  cores=$(grep -c '^processor' /proc/cpuinfo)
  local slug
  slug=$(printf '%s' "$cpu_model" | tr 'A-Z' 'a-z' | sed -e 's/([^)]*)//g' -e 's/[^a-z0-9]\+/-/g' \
         -e 's/^-//' -e 's/-$//')
  OUT="$BENCH_DIR/results/$(date +%F)-$1${slug}-${cores}cores.txt"
  # A second run on the same day gets its own file (-run2, -run3, ...): results are never
  # overwritten.
  local n=2 base=${OUT%.txt}
  while [ -e "$OUT" ]; do OUT="$base-run$n.txt"; n=$((n + 1)); done
}

# bench_results KIND: bench_result_file KIND, and from here on stdout also goes to $OUT.
bench_results() {
  bench_result_file "$1"
  exec > >(tee "$OUT")
}

# bench_machine: the "Machine" block's lines every result file has (callers add their own).
bench_machine() {
  echo "Machine"
  echo "  CPU:       $cpu_model ($cores logical cores in /proc/cpuinfo; $(awk -F': *' '/^cpu MHz/ {print $2 " MHz"; exit}' /proc/cpuinfo))"
  echo "  memory:    $(awk '/^MemTotal/ {printf "%.1f GiB", $2 / 1048576}' /proc/meminfo)"
  echo "  OS:        $(. /etc/os-release && echo "$PRETTY_NAME"), kernel $(uname -r)"
  echo "  compiler:  $(c++ --version | head -1)"
}

# median < numbers; field KEY < "key value ..." line; rate STEPS MOBILE SECONDS (particle-steps/s).
median() { sort -g | awk '{a[NR] = $1} END {if (NR % 2) print a[(NR + 1) / 2]; else print (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }
field() { awk -v key="$1" '{for (k = 1; k < NF; ++k) if ($k == key) print $(k + 1)}'; }
rate() { awk -v n="$1" -v m="$2" -v t="$3" 'BEGIN {printf "%.4e", n * m / t}'; }
# span < numbers: "smallest .. largest"
span() { sort -g | awk 'NR == 1 {lo = $1} {hi = $1} END {print lo " .. " hi}'; }

# bench_threads SCENE STEPS: taplab_bench ($BIN) on $WORK/SCENE.state with 1 and $THREADS_MAX
# threads, alternately, $RUNS times; prints each run, the medians, the speed-up and whether every
# run ended with the same state hash (the engine's results do not depend on the thread count).
# The CPU seconds of the 2-thread runs show the time spent waiting: 2 x wall when both threads
# are busy all along, less when one waits at a barrier or is descheduled. Each run's own speed-up
# (its 1-thread time over the N-thread time right after it) is printed too, and their median: on
# a host whose speed drifts over minutes, neighbouring runs see the most similar machine.
# On a shared host the cores are not all there at every moment: each run also starts
# $THREADS_MAX independent 1-thread copies at once and takes the slowest. The host's ceiling,
# N x (1-thread time) / (slowest copy), is the speed-up a perfect split with no communication at
# all would get from the cores the host gave right then; "of ceiling" is the run's speed-up
# over it (what the engine's threads lose themselves).
# Threads of one process that meet at every step are served differently from independent
# processes (two barriers a step: both cores are needed at every step): each run also times
# `taplab_bench lockstep`, $THREADS_MAX full 1-thread copies in one process, one per thread,
# meeting at two barriers after every step but sharing no data (`lock_s`). N x (1-thread time) /
# lock_s is the "lockstep" ceiling: what a split step could reach if sharing the grains cost
# nothing; "of lockstep" is the run's speed-up over it — what the split itself loses (the data
# crossing the cut, the balance of each phase), apart from what the host takes from coupled
# threads.
# The vCPUs of a shared host need not be equally fast (one may share its physical core with
# another guest): each run also times one 1-thread copy pinned to each of the first
# $THREADS_MAX CPUs this shell may use, one after the other (`pinned_s`, in CPU order), and
# "cores" = sum over those CPUs of (1-thread time) / (pinned time) is the speed-up a perfect split
# would get from cores as fast as they are alone; "of cores" is the run's speed-up over it.
# allowed_cpus N: the first N CPUs of this shell's affinity list, one per line (none without
# taskset).
allowed_cpus() {
  command -v taskset > /dev/null || return 0
  taskset -pc $$ | sed 's/.*: *//' | tr ',' '\n' |
    awk -F- 'NF == 2 {for (c = $1; c <= $2; ++c) print c; next} NF == 1 {print $1}' | head -n "$1"
}

bench_threads() {
  local s=$1 steps=$2 mobile i k a b ta tb ca cb ha hb tc pids hashes="" m1 mn mr mc me distinct
  local cpus cpu pinned tp cc mcc mce l tl ml mle
  mobile=$(awk '/^mobile/ {print $2; exit}' "$WORK/$s.state")
  echo "Threads: $s, $steps steps, $RUNS runs each, alternating 1 and $THREADS_MAX threads, the order swapped every run (taplab)"
  cpus=$(allowed_cpus "$THREADS_MAX")
  printf '  %-3s | %-8s %-8s %-11s %-16s | %-8s %-8s %-11s %-16s | %-8s %-8s | %-8s %-7s %-10s %-8s %-11s | %-13s %-6s %s\n' run \
    1thr_s cpu_s wall_p-s/s state_hash "${THREADS_MAX}thr_s" cpu_s wall_p-s/s state_hash "${THREADS_MAX}x1_s" \
    lock_s speed-up ceiling "of ceiling" lockstep "of lockstep" pinned_s cores "of cores"
  : > "$WORK/$s.t1"; : > "$WORK/$s.tn"; : > "$WORK/$s.tr"; : > "$WORK/$s.tc"; : > "$WORK/$s.te"
  : > "$WORK/$s.tcc"; : > "$WORK/$s.tce"; : > "$WORK/$s.tl"; : > "$WORK/$s.tle"
  for i in $(seq 1 "$RUNS"); do
    # Odd runs time 1 thread first, even runs N threads first: on this kind of host the second of
    # two back-to-back runs can be served a few per cent differently from the first, and a fixed
    # order would put that into every speed-up.
    if [ $((i % 2)) = 1 ]; then
      a=$("$BIN" run "$s" "$steps" --dir "$WORK" --threads 1)
      b=$("$BIN" run "$s" "$steps" --dir "$WORK" --threads "$THREADS_MAX")
    else
      b=$("$BIN" run "$s" "$steps" --dir "$WORK" --threads "$THREADS_MAX")
      a=$("$BIN" run "$s" "$steps" --dir "$WORK" --threads 1)
    fi
    pids=""
    for k in $(seq 1 "$THREADS_MAX"); do
      "$BIN" run "$s" "$steps" --dir "$WORK" --threads 1 > "$WORK/$s.copy$k" &
      pids="$pids $!"
    done
    # These copies only: a bare `wait` would also wait for the results file's tee.
    for k in $pids; do wait "$k"; done
    tc=$(for k in $(seq 1 "$THREADS_MAX"); do field seconds < "$WORK/$s.copy$k"; done | sort -g | tail -n 1)
    ta=$(field seconds <<< "$a"); tb=$(field seconds <<< "$b")
    l=$("$BIN" lockstep "$s" "$steps" --dir "$WORK" --copies "$THREADS_MAX")
    tl=$(field seconds <<< "$l")
    [ "$(field state_hash <<< "$l")" = "$(field state_hash <<< "$a")" ] && [ "$(field copies_agree <<< "$l")" = yes ] ||
      { echo "lockstep copies did not end with the 1-thread run's state" >&2; return 1; }
    pinned=""; cc=0
    for cpu in $cpus; do
      tp=$(taskset -c "$cpu" "$BIN" run "$s" "$steps" --dir "$WORK" --threads 1 | field seconds)
      pinned="${pinned:+$pinned/}$(awk -v t="$tp" 'BEGIN {printf "%.2f", t}')"
      cc=$(awk -v c="$cc" -v a="$ta" -v t="$tp" 'BEGIN {printf "%.3f", c + a / t}')
    done
    ca=$(field cpu_seconds <<< "$a"); cb=$(field cpu_seconds <<< "$b")
    ha=$(field state_hash <<< "$a"); hb=$(field state_hash <<< "$b")
    hashes="$hashes $ha $hb"
    rate "$steps" "$mobile" "$ta" >> "$WORK/$s.t1"; echo >> "$WORK/$s.t1"
    rate "$steps" "$mobile" "$tb" >> "$WORK/$s.tn"; echo >> "$WORK/$s.tn"
    awk -v a="$ta" -v b="$tb" 'BEGIN {printf "%.3f\n", a / b}' >> "$WORK/$s.tr"
    awk -v a="$ta" -v c="$tc" -v n="$THREADS_MAX" 'BEGIN {printf "%.3f\n", n * a / c}' >> "$WORK/$s.tc"
    awk -v r="$(tail -n 1 "$WORK/$s.tr")" -v c="$(tail -n 1 "$WORK/$s.tc")" 'BEGIN {printf "%.3f\n", r / c}' \
      >> "$WORK/$s.te"
    awk -v a="$ta" -v l="$tl" -v n="$THREADS_MAX" 'BEGIN {printf "%.3f\n", n * a / l}' >> "$WORK/$s.tl"
    awk -v r="$(tail -n 1 "$WORK/$s.tr")" -v c="$(tail -n 1 "$WORK/$s.tl")" 'BEGIN {printf "%.3f\n", r / c}' \
      >> "$WORK/$s.tle"
    if [ -n "$pinned" ]; then
      echo "$cc" >> "$WORK/$s.tcc"
      awk -v r="$(tail -n 1 "$WORK/$s.tr")" -v c="$cc" 'BEGIN {printf "%.3f\n", r / c}' >> "$WORK/$s.tce"
    fi
    printf '  %-3s | %-8.3f %-8.3f %-11s %-16s | %-8.3f %-8.3f %-11s %-16s | %-8.3f %-8.3f | %-8s %-7s %-10s %-8s %-11s | %-13s %-6s %s\n' \
      "$i" "$ta" "$ca" "$(rate "$steps" "$mobile" "$ta")" "$ha" "$tb" "$cb" "$(rate "$steps" "$mobile" "$tb")" "$hb" \
      "$tc" "$tl" "$(tail -n 1 "$WORK/$s.tr")" "$(tail -n 1 "$WORK/$s.tc")" "$(tail -n 1 "$WORK/$s.te")" \
      "$(tail -n 1 "$WORK/$s.tl")" "$(tail -n 1 "$WORK/$s.tle")" \
      "${pinned:--}" "$([ -n "$pinned" ] && echo "$cc" || echo -)" \
      "$([ -n "$pinned" ] && tail -n 1 "$WORK/$s.tce" || echo -)"
  done
  rm -f "$WORK/$s".copy*
  m1=$(median < "$WORK/$s.t1"); mn=$(median < "$WORK/$s.tn"); mr=$(median < "$WORK/$s.tr")
  mc=$(median < "$WORK/$s.tc"); me=$(median < "$WORK/$s.te")
  distinct=$(tr ' ' '\n' <<< "$hashes" | sed '/^$/d' | sort -u | wc -l)
  printf '  median wall particle-steps/s: 1 thread %s, %s threads %s, speed-up %s\n' "$m1" \
    "$THREADS_MAX" "$mn" "$(awk -v a="$mn" -v b="$m1" 'BEGIN {printf "%.3f", a / b}')"
  printf '  median of the runs'"'"' own speed-ups: %s (range %s)\n' "$mr" "$(span < "$WORK/$s.tr")"
  printf '  median host ceiling: %s (range %s); the runs'"'"' speed-up over it: median %s\n' "$mc" \
    "$(span < "$WORK/$s.tc")" "$me"
  ml=$(median < "$WORK/$s.tl"); mle=$(median < "$WORK/$s.tle")
  printf '  median lockstep ceiling (%s copies meeting every step, no data shared): %s (range %s); the runs'"'"' speed-up over it: median %s (range %s)\n' \
    "$THREADS_MAX" "$ml" "$(span < "$WORK/$s.tl")" "$mle" "$(span < "$WORK/$s.tle")"
  if [ -s "$WORK/$s.tcc" ]; then
    mcc=$(median < "$WORK/$s.tcc"); mce=$(median < "$WORK/$s.tce")
    printf '  median ceiling of the cores'"'"' own speeds (pinned, one at a time): %s (range %s); the runs'"'"' speed-up over it: median %s\n' \
      "$mcc" "$(span < "$WORK/$s.tcc")" "$mce"
  fi
  if [ "$distinct" = 1 ]; then
    echo "  determinism: every run, 1 or $THREADS_MAX threads, ended with the same state hash"
  else
    echo "  determinism: FAILED, $distinct different state hashes"
  fi
  echo
}
