#!/usr/bin/env bash
# The paper reproduced at reduced size, through the service: a daemon on a fresh store, the
# sediment packs prepared once (sweeps/reduced-preparation.json: 400 grains on L = 5 cm, the
# paper's height, 2 realizations), then one sweep tapping those same packs at every fluid
# velocity (sweeps/reduced.json: V = 0.2, 0.4, 0.8 cm/s, tau_0 = 0.03 s, 100 taps, every
# observable); prints the table of the paper's claims beside taplab's values
# (scripts/reproduce_table.py) and saves the sweep's figures. 35 minutes on 2 cores (measured).
# Results as they come: WORK/progress.log (a line per child), WORK/daemon.log.
#
#   [PORT=8765] [WORKERS=2] [PREP_JOB=J] bash scripts/reproduce-paper.sh [WORK]   (WORK: reproduce-work/)
set -euo pipefail
ROOT=${TAPLAB_ROOT:-$(cd "$(dirname "$0")/.." && pwd)}
WORK=${1:-reproduce-work}
BIN=${TAPLAB:-$ROOT/build/taplab}
PORT=${PORT:-8765}
WORKERS=${WORKERS:-2}
PREP=$ROOT/sweeps/reduced-preparation.json
SWEEP=$ROOT/sweeps/reduced.json
URL=http://127.0.0.1:$PORT
mkdir -p "$WORK/figures"
# PREP_JOB=J: keep WORK's store and start from its finished preparation job J (the packs take
# ~7 minutes of the hour).
[ -n "${PREP_JOB:-}" ] || rm -f "$WORK"/reproduce.db*
t0=$(date +%s)
"$BIN" serve --db "$WORK/reproduce.db" --port "$PORT" --workers "$WORKERS" 2> "$WORK/daemon.log" &
daemon=$!
trap 'kill -TERM $daemon 2>/dev/null; wait $daemon 2>/dev/null || true' EXIT
for _ in $(seq 100); do curl -fs "$URL/v1/health" > /dev/null && break; sleep 0.1; done

# 1. The packs: one job whose tap 0 is each realization's sediment.
if [ -n "${PREP_JOB:-}" ]; then prep=$PREP_JOB; else
prep=$(curl -fsS -X POST -H 'Content-Type: application/json' --data-binary @"$PREP" "$URL/v1/jobs" |
       python3 -c 'import json,sys; j=json.load(sys.stdin); print(j["id"]); \
p=j["cost"]["predicted"]; print("preparation job %d: predicted %.3g core-hours" % (j["id"], p["wall_seconds"]/3600), file=sys.stderr)')
fi
# 2. The sweep over V, every child starting from those packs (initial.from), submitted when the
#    preparation job is done.
python3 - "$SWEEP" "$prep" "$WORK/sweep.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
d["scene"]["initial"]["from"]["job"] = int(sys.argv[2])
json.dump(d, open(sys.argv[3], "w"), indent=1)
PY
while :; do
  status=$(curl -fsS "$URL/v1/jobs/$prep" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
  case $status in done) break ;; failed|cancelled) echo "preparation job $prep $status" >&2; exit 1 ;; esac
  sleep 5
done
echo "preparation done after $(( $(date +%s) - t0 )) s" | tee "$WORK/wall.txt"
"$BIN" sweep "$WORK/sweep.json" --server "$URL" --follow > "$WORK/summary.txt" 2> "$WORK/progress.log"
sweep=$(curl -fsS "$URL/v1/sweeps?limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["sweeps"][0]["id"])')
echo "sweep $sweep done after $(( $(date +%s) - t0 )) s" | tee -a "$WORK/wall.txt"
for f in phi laws diffusion stokes_einstein; do
  curl -fsS "$URL/v1/sweeps/$sweep/plots/$f.svg" -o "$WORK/figures/sweep-$f.svg" || echo "no $f figure" >&2
done
python3 "$ROOT/scripts/reproduce_table.py" --server "$URL" --sweep "$sweep" --json "$WORK/table.json" | tee "$WORK/table.md"
echo "wall $(( $(date +%s) - t0 )) s in all" | tee -a "$WORK/wall.txt"
