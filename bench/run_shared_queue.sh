#!/usr/bin/env bash
# The lab-wide queue against one SQLite daemon (bench/README.md, "The shared queue"): taps per
# minute of 1, 2 and 3 `taplab worker` processes on a PostgreSQL store behind a daemon with no
# workers, against one SQLite daemon with the same number of workers (one thread each), on the
# same jobs; then the queue's own cost per claimed task (taplab_bench_queue: claim, taps' appends,
# finish, nothing simulated) on both stores.
#
#   bash bench/run_shared_queue.sh
#
# The PostgreSQL server is a throwaway one on 127.0.0.1 (tests/postgres-server.sh) with its
# durability settings as shipped (fsync and synchronous commits on): the SQLite store is durable
# too (WAL, synchronous=NORMAL). Each configuration runs REPEATS times, the order of the two stores
# swapped every repeat; the table gives medians. On a host with fewer cores than workers the
# extra workers share cores: the table says how many cores there are.
# Output: bench/results/<date>-shared-queue-<cpu>-<n>cores.txt (and the terminal).
#
# Knobs (environment): WORKERS ("1 2 3"), REPEATS (2), JOBS (2), SCENE (scenes/demo.json with
# REALIZATIONS (3) and TAPS (6)), TAPLAB (a built taplab binary; default: build/taplab, built if
# missing), TAPLAB_BENCH_BUILD (bench/build), TAPLAB_BENCH_WORK (bench/work).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$BENCH_DIR/.." && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}/shared-queue
WORKERS=${WORKERS:-"1 2 3"}
REPEATS=${REPEATS:-2}
JOBS=${JOBS:-2}
REALIZATIONS=${REALIZATIONS:-3}
TAPS=${TAPS:-6}
SCENE=${SCENE:-$ROOT/scenes/demo.json}
export LC_ALL=C

rm -rf "$WORK"
mkdir -p "$WORK" "$BENCH_DIR/results"
bench_build taplab_bench_queue "$WORK/build.log"
QUEUE_BIN=$BIN
bench_build taplab_bench_events "$WORK/build-events.log"
EVENTS_BIN=$BIN
TAPLAB=${TAPLAB:-$ROOT/build/taplab}
if [ ! -x "$TAPLAB" ]; then
  cmake -S "$ROOT" -B "$ROOT/build" -DCMAKE_BUILD_TYPE=Release >> "$WORK/build.log"
  cmake --build "$ROOT/build" --target taplab -j "$(nproc)" >> "$WORK/build.log"
fi

PG_DIR=$WORK/pg
TAPLAB_PG_DURABLE=1 bash "$ROOT/tests/postgres-server.sh" start "$PG_DIR" > "$WORK/pg.log" 2>&1 ||
  { cat "$WORK/pg.log" >&2; exit 1; }
PG_BASE=$(cat "$PG_DIR/url")
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  bash "$ROOT/tests/postgres-server.sh" stop "$PG_DIR" > /dev/null 2>&1 || true
}
trap cleanup EXIT

# The scene: SCENE with REALIZATIONS realizations and TAPS taps (seed k for job k).
scene_for() {
  python3 - "$SCENE" "$REALIZATIONS" "$TAPS" "$1" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
s["realizations"] = int(sys.argv[2]); s["protocol"]["taps"] = int(sys.argv[3]); s["seed"] = int(sys.argv[4])
print(json.dumps(s))
EOF
}

free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }

wait_health() {
  for _ in $(seq 1 300); do
    curl -sf "http://127.0.0.1:$1/v1/health" > /dev/null && return 0
    sleep 0.1
  done
  echo "daemon on port $1 did not start" >&2
  return 1
}

# all_done PORT IDS...: 0 once every job is done; exits on a failed or cancelled one.
all_done() {
  local port=$1 id status
  shift
  for id in "$@"; do
    status=$(curl -sf "http://127.0.0.1:$port/v1/jobs/$id" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
    case $status in
      done) ;;
      failed | cancelled) echo "job $id $status" >&2; exit 1 ;;
      *) return 1 ;;
    esac
  done
}

# run_config STORE W: prints the wall seconds from the first submission to the last job done.
run_config() {
  local kind=$1 w=$2 port location ids=() t0 t1 k
  port=$(free_port)
  if [ "$kind" = sqlite ]; then
    location=$WORK/sqlite-$w-$RANDOM.db
    "$TAPLAB" serve --store "$location" --port "$port" --workers "$w" >> "$WORK/daemon.log" 2>&1 &
  else
    local db="bench_${w}_$RANDOM"
    psql -q "$PG_BASE" -c "CREATE DATABASE $db" > /dev/null
    location=${PG_BASE%/postgres}/$db
    "$TAPLAB" serve --store "$location" --port "$port" --workers 0 >> "$WORK/daemon.log" 2>&1 &
  fi
  local daemon=$!
  PIDS+=("$daemon")
  wait_health "$port"
  t0=$(date +%s.%N)
  for k in $(seq 1 "$JOBS"); do
    ids+=("$(scene_for "$k" | curl -sf -H 'Content-Type: application/json' --data-binary @- \
      "http://127.0.0.1:$port/v1/jobs" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')")
  done
  local workers=()
  if [ "$kind" = postgresql ]; then
    for k in $(seq 1 "$w"); do
      "$TAPLAB" worker --store "$location" --exit-when-idle >> "$WORK/workers.log" 2>&1 &
      workers+=("$!")
      PIDS+=("$!")
    done
  fi
  until all_done "$port" "${ids[@]}"; do sleep 0.2; done
  t1=$(date +%s.%N)
  for p in "${workers[@]}"; do wait "$p" || true; done
  kill -TERM "$daemon"
  wait "$daemon" || true
  awk -v a="$t0" -v b="$t1" 'BEGIN {printf "%.2f\n", b - a}'
}

bench_results "shared-queue-"
echo "taplab: the shared PostgreSQL queue against one SQLite daemon, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  PostgreSQL: $("$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)/postgres" --version), on 127.0.0.1, fsync on"
echo "  SQLite:     $(sqlite3 --version 2>/dev/null | cut -d' ' -f1 || echo '?'), WAL, synchronous=NORMAL"
echo "  load:       $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo
taps_total=$((JOBS * REALIZATIONS * TAPS))
echo "Jobs: $JOBS x $(basename "$SCENE") with $REALIZATIONS realizations and $TAPS taps (seeds 1..$JOBS):"
echo "$((JOBS * REALIZATIONS)) tasks, $taps_total taps after the preparations. Wall time from the first"
echo "submission to the last job done; taps/min = $taps_total taps / wall. Each worker one thread."
echo

declare -A walls
for w in $WORKERS; do
  for r in $(seq 1 "$REPEATS"); do
    if [ $((r % 2)) = 1 ]; then order="sqlite postgresql"; else order="postgresql sqlite"; fi
    for kind in $order; do
      t=$(run_config "$kind" "$w")
      walls[$kind-$w]="${walls[$kind-$w]:-} $t"
      echo "  run: $kind, $w worker(s), repeat $r: $t s" >&2
    done
  done
done

printf '  %-8s %-36s %-36s %s\n' workers "SQLite daemon: wall [s], taps/min" "PostgreSQL + taplab worker: wall, taps/min" "PG/SQLite taps/min"
for w in $WORKERS; do
  s=$(printf '%s\n' ${walls[sqlite-$w]} | median)
  p=$(printf '%s\n' ${walls[postgresql-$w]} | median)
  awk -v w="$w" -v s="$s" -v p="$p" -v n="$taps_total" -v sa="${walls[sqlite-$w]}" -v pa="${walls[postgresql-$w]}" \
    'BEGIN {printf "  %-8s %6.1f (%s) %6.1f     %6.1f (%s) %6.1f     %.3f\n", w, s, sa, 60 * n / s, p, pa, 60 * n / p, s / p}'
done
echo
echo "Live progress of taps another process wrote: a daemon with no workers on the PostgreSQL store,"
echo "one job ($(basename "$SCENE"), 1 realization, 20 taps) run by one taplab worker, its event"
echo "stream followed (taplab_bench_events; the daemon reads the store for new taps every 200 ms):"
port=$(free_port)
db="events_$RANDOM"
psql -q "$PG_BASE" -c "CREATE DATABASE $db" > /dev/null
location=${PG_BASE%/postgres}/$db
"$TAPLAB" serve --store "$location" --port "$port" --workers 0 >> "$WORK/daemon.log" 2>&1 &
daemon=$!
wait_health "$port"
REALIZATIONS_SAVED=$REALIZATIONS TAPS_SAVED=$TAPS
REALIZATIONS=1 TAPS=20
id=$(scene_for 1 | curl -sf -H 'Content-Type: application/json' --data-binary @- \
  "http://127.0.0.1:$port/v1/jobs" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
REALIZATIONS=$REALIZATIONS_SAVED TAPS=$TAPS_SAVED
"$EVENTS_BIN" --store "$location" --server "http://127.0.0.1:$port" --job "$id" &
events=$!
sleep 1
"$TAPLAB" worker --store "$location" --exit-when-idle >> "$WORK/workers.log" 2>&1
wait "$events"
kill -TERM "$daemon"
wait "$daemon" || true
echo
echo "The queue's own cost per task (taplab_bench_queue: 200 jobs of one realization, 4 taps of"
echo "1600 grains' positions each, a checkpoint on the first; nothing simulated):"
for clients in 1 3; do
  echo
  echo "SQLite file, $clients client(s):"
  "$QUEUE_BIN" --store "$WORK/queue-$clients.db" --tasks 200 --clients "$clients"
  db="queue_$clients"
  psql -q "$PG_BASE" -c "CREATE DATABASE $db" > /dev/null
  echo
  echo "PostgreSQL, $clients client(s):"
  "$QUEUE_BIN" --store "${PG_BASE%/postgres}/$db" --tasks 200 --clients "$clients"
done
echo
echo "  load:       $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
