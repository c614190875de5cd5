#!/usr/bin/env bash
# Why does the reduced reproduction compact more slowly than the paper? The same sediment packs
# (the preparation job of scripts/reproduce-paper.sh, in WORK's store), tapped at V = 0.2 cm/s
# with the drag constant gamma changed (sweeps/probe-gamma.json: 300, 3000, 10000 g/s against
# the default 1000; sweeps/probe-literal-gamma.json: the paper's printed 1 N s/cm read
# literally, 1e5 g/s, 3 taps) and with the paper's energy rest criterion and the strict one
# (sweeps/probe-rest.json), 30 taps each; prints Phi(n) per child beside the reproduction's
# V = 0.2 child on the same packs (paired: the same realizations).
#
#   [PORT=8767] [PREP_JOB=1] [REFERENCE_JOB=2] bash scripts/probe-drag-and-rest.sh [WORK]
set -euo pipefail
ROOT=${TAPLAB_ROOT:-$(cd "$(dirname "$0")/.." && pwd)}
WORK=${1:-reproduce-work}
BIN=${TAPLAB:-$ROOT/build/taplab}
PORT=${PORT:-8767}
PREP_JOB=${PREP_JOB:-1}
REFERENCE_JOB=${REFERENCE_JOB:-2}
URL=http://127.0.0.1:$PORT
t0=$(date +%s)
"$BIN" serve --db "$WORK/reproduce.db" --port "$PORT" --workers 2 2> "$WORK/probe-daemon.log" &
daemon=$!
trap 'kill -TERM $daemon 2>/dev/null; wait $daemon 2>/dev/null || true' EXIT
for _ in $(seq 100); do curl -fs "$URL/v1/health" > /dev/null && break; sleep 0.1; done
ids=()
for s in probe-gamma probe-rest probe-literal-gamma; do
  python3 - "$ROOT/sweeps/$s.json" "$PREP_JOB" "$WORK/$s.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
d["scene"]["initial"]["from"]["job"] = int(sys.argv[2])
json.dump(d, open(sys.argv[3], "w"), indent=1)
PY
  "$BIN" sweep "$WORK/$s.json" --server "$URL" --follow > "$WORK/$s.summary.txt" 2> "$WORK/$s.progress.log" || true
  ids+=("$(curl -fsS "$URL/v1/sweeps?limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["sweeps"][0]["id"])')")
  echo "$s: sweep ${ids[-1]} after $(( $(date +%s) - t0 )) s" >&2
done
python3 - "$URL" "$REFERENCE_JOB" "${ids[@]}" <<'PY'
import json, sys, urllib.request
url, ref, sweeps = sys.argv[1], int(sys.argv[2]), [int(s) for s in sys.argv[3:]]
get = lambda p: json.load(urllib.request.urlopen(url + p))
def phis(job):
    taps = get(f"/v1/jobs/{job}/taps")["taps"]
    by = {}
    for t in taps: by.setdefault(t["realization"], {})[t["tap"]] = t["phi"]
    return by
def steps(job):
    taps = get(f"/v1/jobs/{job}/taps")["taps"]
    s = [t["pulse_steps"] + t["settle_steps"] for t in taps if t["tap"] >= 1]
    return sum(s) / len(s) if s else float("nan")
refphi = phis(ref)
cols = (1, 3, 10, 30)
print(f"{'child':34} {'r':>2} " + " ".join(f"{'dphi(%d)' % n:>10}" for n in cols) + f" {'steps/tap':>10}")
def row(label, job):
    by = phis(job)
    for r in sorted(by):
        p = by[r]
        print(f"{label:34} {r:>2} " + " ".join(f"{p[n] - p[0]:+10.6f}" if n in p else f"{'-':>10}" for n in cols)
              + f" {steps(job):10.0f}")
row(f"reference (job {ref}: gamma 1000, jammed)", ref)
for s in sweeps:
    for j in get(f"/v1/sweeps/{s}")["jobs"]:
        row(" ".join(f"{k.split('/')[-1]}={v}" for k, v in j["point"].items()) + f" (job {j['job']})", j["job"])
PY
echo "wall $(( $(date +%s) - t0 )) s"
