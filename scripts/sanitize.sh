#!/usr/bin/env bash
# The test suite under sanitizers (docs/RELIABILITY.md):
#
#   bash scripts/sanitize.sh asan   # every test, AddressSanitizer + UndefinedBehaviorSanitizer
#   bash scripts/sanitize.sh tsan   # the threaded engine, the worker pool and the daemon, ThreadSanitizer
#
# Builds in build-asan/ or build-tsan/ (RelWithDebInfo, -O2 -g, GCC's sanitizers) and runs ctest
# there; any sanitizer report fails the test it happened in (halt_on_error, no recovery). The
# output goes to the terminal and to build-<kind>/sanitize.log. Extra arguments go to ctest (e.g.
# -R 'Store' to run part of it). Needs what scripts/setup.sh installs.
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-}
shift || true
case $kind in
  asan) flags="address,undefined" ;;
  tsan) flags="thread" ;;
  *) echo "usage: bash scripts/sanitize.sh asan|tsan [ctest arguments]" >&2; exit 2 ;;
esac
bash scripts/setup.sh
dir=build-$kind
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTAPLAB_SANITIZE="$flags" -DTAPLAB_BUILD_BENCH=OFF
# The daemon's crash tests start the real binary, so it is built (and sanitized) too.
cmake --build "$dir" -j "$(nproc)"
export ASAN_OPTIONS=halt_on_error=1:abort_on_error=1:detect_leaks=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# second_deadlock_stack: both stacks of a lock-order report.
export TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1
args=(--test-dir "$dir" --output-on-failure -j "$(nproc)" --timeout 3000)
if [ "$kind" = tsan ] && [ $# -eq 0 ]; then
  # What runs threads: the engine's teams (threads sharing a realization's steps), the worker pool,
  # the daemon's HTTP and WAL threads, the store under concurrent connections.
  args+=(-R 'Thread|Team|Worker|Daemon|Concurren|Http|Service|Events|Cancel|Sweep|Shared|Store')
fi
start=$(date +%s)
ctest "${args[@]}" "$@" 2>&1 | tee "$dir/sanitize.log"
status=${PIPESTATUS[0]}
echo "sanitize $kind: ctest exit $status, $(( $(date +%s) - start )) s" | tee -a "$dir/sanitize.log"
exit "$status"
