#!/usr/bin/env bash
# Does a loose start compact? The same 400-grain scene on L = 5 cm (the paper's height), tapped
# at V = 0.2 cm/s, from a dry pour and from a sediment (scenes/probe-dry.json,
# scenes/probe-sediment.json: 2 realizations, 30 taps, jammed rest with sleeping grains), each
# through `taplab run` on its own store; prints Φ after taps 0, 1, 3, 10, 30 per realization and
# the change from tap 0, and the wall time. Results as they come: WORK/<scene>.log.
#
#   bash scripts/probe-compaction.sh [WORK]   (WORK defaults to probe-work/; --threads 2 per run)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-probe-work}
BIN=${TAPLAB:-$ROOT/build/taplab}
mkdir -p "$WORK"
for s in probe-dry probe-sediment; do
  t0=$(date +%s)
  rm -f "$WORK/$s.db"
  "$BIN" run "$ROOT/scenes/$s.json" --db "$WORK/$s.db" --threads 2 > "$WORK/$s.json" 2> "$WORK/$s.log"
  echo "$s: $(( $(date +%s) - t0 )) s wall" >> "$WORK/wall.txt"
done
python3 - "$WORK" <<'PY'
import json, sys
work = sys.argv[1]
walls = dict(l.split(': ') for l in open(f"{work}/wall.txt").read().split('\n') if l)
print(f"{'scene':16} {'r':>2} " + " ".join(f"{'phi(%d)' % n:>11}" for n in (0, 1, 3, 10, 30)) + f" {'phi(30)-phi(0)':>15}")
for s in ("probe-dry", "probe-sediment"):
    out = json.load(open(f"{work}/{s}.json"))
    for r in out["realizations"]:
        phi = r["phi"]
        print(f"{s:16} {r['realization']:>2} " + " ".join(f"{phi[n]:11.6f}" for n in (0, 1, 3, 10, 30))
              + f" {phi[30] - phi[0]:+15.6f}")
    print(f"{s:16}    wall {walls[s]}")
PY
