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

# bench_results KIND: from here on, stdout also goes to
# bench/results/<date>-<KIND><cpu>-<n>cores.txt (KIND "" or e.g. "store-"); sets OUT, cpu_model,
# cores (from /proc/cpuinfo, not nproc: that follows OMP_NUM_THREADS).
bench_results() {
  cpu_model=$(awk -F': *' '/^model name/ {print $2; exit}' /proc/cpuinfo)
  cores=$(grep -c '^processor' /proc/cpuinfo)
  local slug
  slug=$(printf '%s' "$cpu_model" | tr 'A-Z' 'a-z' | sed -e 's/([^)]*)//g' -e 's/[^a-z0-9]\+/-/g' \
         -e 's/^-//' -e 's/-$//')
  OUT="$BENCH_DIR/results/$(date +%F)-$1${slug}-${cores}cores.txt"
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
