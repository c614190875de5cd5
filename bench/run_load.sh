#!/usr/bin/env bash
# The daemon under load (docs/RELIABILITY.md, "Load"): the GET endpoints with CONNECTIONS
# keep-alive connections for SECONDS each (Debian's wrk, installed if missing), first while two
# workers run taps, then with QUEUED jobs waiting in the queue. Loopback only, bounded in time.
#
#   bash bench/run_load.sh
#
# Per route: requests/s, p50 / p99 / max latency, errors (non-2xx and socket errors). The goal
# the issue sets: no errors, p99 under 20 ms for the status and Phi routes, the HTML page under
# 100 ms with 10 000 jobs. Output: bench/results/<date>-load-<cpu>-<n>cores.txt.
#
# Knobs (environment): CONNECTIONS (64), SECONDS (30), QUEUED (10000), TAPLAB (build/taplab).
set -euo pipefail

BENCH_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$BENCH_DIR/.." && pwd)
BUILD=${TAPLAB_BENCH_BUILD:-$BENCH_DIR/build}
. "$BENCH_DIR/common.sh"
WORK=${TAPLAB_BENCH_WORK:-$BENCH_DIR/work}/load
CONNECTIONS=${CONNECTIONS:-64}
SECONDS_EACH=${SECONDS:-30}
QUEUED=${QUEUED:-10000}
TAPLAB=${TAPLAB:-$ROOT/build/taplab}
export LC_ALL=C

if ! command -v wrk > /dev/null; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends wrk > /dev/null
fi
[ -x "$TAPLAB" ] || { echo "no taplab binary at $TAPLAB (bash scripts/build.sh)" >&2; exit 1; }
rm -rf "$WORK"
mkdir -p "$WORK" "$BENCH_DIR/results"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$TAPLAB" serve --store "$WORK/load.db" --port "$port" --workers 2 --max-queued $((QUEUED + 100)) \
  > "$WORK/daemon.log" 2>&1 &
daemon=$!
trap 'kill -9 $daemon 2>/dev/null || true' EXIT
for _ in $(seq 1 300); do curl -sf "http://127.0.0.1:$port/v1/health" > /dev/null && break; sleep 0.1; done

# A job that runs while the load is on (its taps keep both workers busy), one done job to read.
tiny='{"seed": SEED, "realizations": 1, "grains": {"count": 40}, "box": {"side": 4.0},
       "fluid": {"gamma": 100.0}, "measure": {"slab_bottom": 0.5, "slab_top": 0.5},
       "protocol": {"taps": TAPS, "pulse_duration": 0.01, "fluid_velocity": 5.0, "rest_criterion": "energy"}}'
submit() { echo "${tiny//SEED/$1}" | sed "s/TAPS/$2/" | curl -sf -H 'Content-Type: application/json' \
  --data-binary @- "http://127.0.0.1:$port/v1/jobs" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'; }
done_job=$(submit 1 20)
until curl -sf "http://127.0.0.1:$port/v1/jobs/$done_job" | grep -q '"status": *"done"'; do sleep 0.5; done
running=$(submit 2 100000)
submit 3 100000 > /dev/null

routes=("/v1/health" "/v1/jobs/$done_job" "/v1/jobs/$done_job/phi" "/v1/jobs/$done_job/fit"
        "/v1/jobs?limit=50" "/v1/jobs/$done_job/plots/phi.svg" "/")

measure() {
  printf '  %-34s %10s %9s %9s %9s %8s\n' route "req/s" p50 p99 max errors
  for r in "${routes[@]}"; do
    wrk -t2 -c"$CONNECTIONS" -d"${SECONDS_EACH}s" --latency --timeout 10s "http://127.0.0.1:$port$r" > "$WORK/wrk.txt" 2>&1 || true
    python3 - "$r" "$WORK/wrk.txt" <<'EOF'
import re, sys
route, text = sys.argv[1], open(sys.argv[2]).read()
def ms(s):
    m = re.match(r"([\d.]+)(us|ms|s)", s)
    v, u = float(m.group(1)), m.group(2)
    return v / 1000 if u == "us" else v * 1000 if u == "s" else v
lat = {p: ms(v) for p, v in re.findall(r"^\s+(50|99)%\s+(\S+)", text, re.M)}
mx = re.search(r"Latency\s+\S+\s+\S+\s+(\S+)", text)
rps = re.search(r"Requests/sec:\s+([\d.]+)", text)
non2xx = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
errors = (int(non2xx.group(1)) if non2xx else 0) + (sum(map(int, sock.groups())) if sock else 0)
print(f"  {route:34s} {float(rps.group(1)) if rps else 0:10.0f} {lat.get('50', float('nan')):7.2f}ms "
      f"{lat.get('99', float('nan')):7.2f}ms {ms(mx.group(1)) if mx else float('nan'):7.1f}ms {errors:8d}")
EOF
  done
}

bench_results "load-"
echo "taplab: the daemon under load, $(date -u '+%F %H:%M UTC')"
echo
bench_machine
echo "  wrk:       $(wrk --version 2>&1 | head -1 | cut -d' ' -f1-2), -t2 -c$CONNECTIONS -d${SECONDS_EACH}s, loopback"
echo "  daemon:    2 workers, 16 HTTP threads (the default), SQLite store"
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at start"
echo
echo "1. While two workers run taps (jobs $running and $((running + 1)), 40 grains):"
measure
echo
echo "2. With $QUEUED more jobs queued (submitted through POST /v1/jobs):"
python3 - "$port" "$QUEUED" <<'EOF'
import http.client, json, sys, time
port, n = int(sys.argv[1]), int(sys.argv[2])
scene = {"seed": 0, "realizations": 1, "grains": {"count": 40}, "box": {"side": 4.0},
         "protocol": {"taps": 5, "rest_criterion": "energy"}}
c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
t0 = time.time()
for k in range(n):
    scene["seed"] = 1000 + k
    c.request("POST", "/v1/jobs", json.dumps(scene), {"Content-Type": "application/json"})
    r = c.getresponse(); body = r.read()
    if r.status != 201:
        sys.exit(f"POST {k}: {r.status} {body[:200]}")
print(f"  ({n} submissions in {time.time() - t0:.1f} s: {n / (time.time() - t0):.0f} jobs/s)")
EOF
measure
echo
echo "  load:      $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) at the end"
kill -TERM $daemon
wait $daemon || true
