#!/usr/bin/env bash
# What the full study costs, as the service predicts it before running it: the preparation job
# (sweeps/paper-preparation.json: 32 sediments of 1600 grains on L = 10 cm) and the sweep
# (sweeps/paper.json: 6 velocities x 2 pulse durations, 300 taps, 32 realizations, every
# observable), each submitted to a daemon on a copy of STORE (default: the reduced
# reproduction's, whose measured taps the predictions use) and cancelled at once. The sweep is
# submitted with its own sediment preparation instead of initial.from (which needs the
# preparation job's packs stored), and its preparation time is taken out again.
#
#   [PORT=8766] bash scripts/predict-paper-cost.sh [STORE]      (STORE: reproduce-work/reproduce.db)
set -euo pipefail
ROOT=${TAPLAB_ROOT:-$(cd "$(dirname "$0")/.." && pwd)}
BIN=${TAPLAB:-$ROOT/build/taplab}
STORE=${1:-reproduce-work/reproduce.db}
PORT=${PORT:-8766}
URL=http://127.0.0.1:$PORT
tmp=$(mktemp -d)
trap 'kill -TERM $daemon 2>/dev/null; wait $daemon 2>/dev/null || true; rm -rf "$tmp"' EXIT
if [ -f "$STORE" ]; then sqlite3 "$STORE" ".backup '$tmp/s.db'" 2>/dev/null || cp "$STORE" "$tmp/s.db"; fi
"$BIN" serve --db "$tmp/s.db" --port "$PORT" --workers 1 2> "$tmp/daemon.log" &
daemon=$!
for _ in $(seq 100); do curl -fs "$URL/v1/health" > /dev/null && break; sleep 0.1; done
python3 - "$URL" "$ROOT/sweeps/paper-preparation.json" "$ROOT/sweeps/paper.json" <<'PY'
import json, sys, urllib.request
url, prep_path, sweep_path = sys.argv[1:4]
def call(method, path, body=None):
    req = urllib.request.Request(url + path, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req) as r:
        return json.load(r)
prep = call("POST", "/v1/jobs", json.load(open(prep_path)))
call("DELETE", f"/v1/jobs/{prep['id']}")
p = prep["cost"]["predicted"]
sweep = json.load(open(sweep_path))
prep_scene = json.load(open(prep_path))
sweep["scene"].pop("initial")
for k in ("preparation", "prepare_fraction", "prepare_max_time"):
    sweep["scene"]["protocol"][k] = prep_scene["protocol"][k]
s = call("POST", "/v1/sweeps", sweep)
call("DELETE", f"/v1/sweeps/{s['id']}")
taps_core = 0.0
rows = []
for child in s["jobs"]:
    c = call("GET", f"/v1/jobs/{child['job']}")["cost"]["predicted"]
    tap_wall = c["wall_seconds"] - sweep["scene"]["realizations"] * c["wall_seconds_preparation"]
    taps_core += tap_wall
    rows.append((child["point"], c["steps_per_tap"], c["wall_seconds_per_tap"], tap_wall / 3600, c.get("settle_basis", {}).get("kind", "?")))
print(f"preparation job: {prep['realizations']} x {prep['grains']} grains: predicted {p['wall_seconds']/3600:.1f} core-hours "
      f"({p['wall_seconds_preparation']:.0f} s per sediment; basis: {p.get('preparation_basis', {}).get('kind', '?')})")
print("sweep children (taps only):")
for point, steps, wall, hours, basis in rows:
    print(f"  {json.dumps(point)}: {steps} steps/tap, {wall:.1f} s/tap, {hours:.1f} core-hours (settle basis: {basis})")
print(f"sweep: {taps_core/3600:.0f} core-hours of taps; with the preparation, {(taps_core + p['wall_seconds'])/3600:.0f} core-hours")
print(f"throughput used: {p['particle_steps_per_second']:.3g} particle-steps/s per worker ({p['throughput_basis']['kind']}: {p['throughput_basis']['detail']})")
PY
