#!/usr/bin/env bash
# Does a loose start compact? The same 400-grain scene on L = 5 cm (the paper's height), tapped
# at V = 0.2 cm/s, from a dry pour and from a sediment (scenes/probe-dry.json,
# scenes/probe-sediment.json: jammed rest with sleeping grains), each through `taplab run` on its
# own store, TAPS taps (30) and REALIZATIONS realizations (2) each; prints Φ after taps 0, 1, 10,
# 30, ... per realization, the change from tap 0, and the wall time. Progress as it comes:
# WORK/<scene>.log.
#
#   [TAPS=300] [REALIZATIONS=2] bash scripts/probe-compaction.sh [WORK]   (WORK: probe-work/)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-probe-work}
BIN=${TAPLAB:-$ROOT/build/taplab}
TAPS=${TAPS:-30}
REALIZATIONS=${REALIZATIONS:-2}
mkdir -p "$WORK"
: > "$WORK/wall.txt"
for s in probe-dry probe-sediment; do
  python3 -c "import json, sys; d = json.load(open(sys.argv[1])); d['protocol']['taps'] = int(sys.argv[2]); \
d['realizations'] = int(sys.argv[3]); json.dump(d, open(sys.argv[4], 'w'), indent=1)" \
    "$ROOT/scenes/$s.json" "$TAPS" "$REALIZATIONS" "$WORK/$s.scene.json"
  t0=$(date +%s)
  rm -f "$WORK/$s.db"
  "$BIN" run "$WORK/$s.scene.json" --db "$WORK/$s.db" --threads 2 > "$WORK/$s.json" 2> "$WORK/$s.log"
  echo "$s: $(( $(date +%s) - t0 )) s wall" >> "$WORK/wall.txt"
done
python3 - "$WORK" "$TAPS" <<'PY'
import json, sys
work, taps = sys.argv[1], int(sys.argv[2])
cols = [n for n in (0, 1, 3, 10, 30, 100, 300, 1000) if n <= taps]
walls = dict(l.split(': ') for l in open(f"{work}/wall.txt").read().split('\n') if l)
print(f"{'scene':16} {'r':>2} " + " ".join(f"{'phi(%d)' % n:>11}" for n in cols) + f" {'last-phi(0)':>12}")
for s in ("probe-dry", "probe-sediment"):
    out = json.load(open(f"{work}/{s}.json"))
    for r in out["realizations"]:
        phi = r["phi"]
        print(f"{s:16} {r['realization']:>2} " + " ".join(f"{phi[n]:11.6f}" for n in cols)
              + f" {phi[-1] - phi[0]:+12.6f}")
    print(f"{s:16}    wall {walls[s]}")
PY
