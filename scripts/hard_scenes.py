#!/usr/bin/env python3
"""Hard scenes (scripts/hard-scenes.sh): deliberately hard cases run to completion by `taplab run`.

Each case must end either done -- every stored value finite (the store refuses anything else),
no grain lost through the floor or out of the box (the engine stops a job that loses one, naming
the grain) -- or with a clear, specific error where the physics cannot proceed. A case passes when
its outcome is one of those it allows; the table gives the outcome, the wall time, the largest
overlap over the taps (in d), the steps and the message of a failure.
"""
import argparse
import json
import os
import sqlite3
import subprocess
import sys
import tempfile
import time


def base(n, side, taps=3, **protocol):
    p = {"taps": taps, "pulse_duration": 0.03, "fluid_velocity": 1.0, "rest_criterion": "jammed",
         "max_settle_time": 30.0}
    p.update(protocol)
    return {"seed": 1, "realizations": 1, "grains": {"count": n}, "box": {"side": side},
            "protocol": p}


def lattice(n, side, d=1.0, z0=1.5, spacing=1.0):
    """n centres on a square lattice of the given spacing (in d), layer after layer from z0."""
    per_row = max(1, int(side / (spacing * d)))
    out = []
    k = 0
    while len(out) < n:
        layer, rest = divmod(k, per_row * per_row)
        i, j = divmod(rest, per_row)
        out.append([(i + 0.5) * side / per_row, (j + 0.5) * side / per_row, z0 + layer * spacing * d])
        k += 1
    return out


def cases(heavy):
    out = []
    # The paper's gamma read literally (1e5 g/s): a drag time m/A of 1e-5 s, shorter than dt would
    # be without the exact drag integration; the pack crawls.
    s = base(400, 5.0, taps=1, fluid_velocity=0.2, max_settle_time=20.0)
    s["fluid"] = {"gamma": 1e5}
    out.append(("literal gamma = 1e5 g/s, 400 grains, 1 tap", s, {"done", "not at rest"}))
    # Impacts 100x faster than a tap's: a lattice of grains thrown at the floor at 300 cm/s
    # (a tap moves grains at ~3 cm/s); the time step follows t_c, which does not depend on speed.
    n = 100
    s = {"seed": 1, "realizations": 1, "grains": {"count": n}, "box": {"side": 5.0},
         "initial": {"positions": lattice(n, 5.0, spacing=1.2), "velocities": [[0, 0, -300.0]] * n},
         "protocol": {"type": "run", "duration": 0.2, "fluid_velocity": 0.0}}
    out.append(("impacts at 300 cm/s onto the floor, 100 grains, 0.2 s", s, {"done"}))
    # A million steps: a run of 200 grains (dt = t_c/50).
    s = {"seed": 1, "realizations": 1, "grains": {"count": 200}, "box": {"side": 5.0},
         "protocol": {"type": "run", "duration": 32.0, "fluid_velocity": 0.0}}
    out.append(("10^6 steps: a 32 s run of 200 grains", s, {"done"}))
    # Elastic and frictionless (e = 1, mu = 0): only the fluid's drag dissipates.
    s = base(200, 5.0)
    s["contact"] = {"restitution": 1.0, "friction": 0.0}
    s["effects"] = ["gravity", "contact", "fluid_drag"]
    out.append(("e = 1, mu = 0 (drag the only dissipation), 200 grains, 3 taps", s, {"done"}))
    # Very rough (mu = 10) and nearly perfectly plastic (e = 0.01).
    s = base(200, 5.0)
    s["contact"] = {"restitution": 0.01, "friction": 10.0}
    out.append(("e = 0.01, mu = 10, 200 grains, 3 taps", s, {"done"}))
    # A base only 3 d wide (the preparation once failed there: "grain fell through the floor").
    s = base(60, 3.0)
    out.append(("a base 3 d wide, 60 grains, 3 taps", s, {"done"}))
    # A tall, narrow column: 2 000 grains on a 4 d base (about 200 layers).
    s = base(2000, 4.0, taps=1)
    out.append(("a column of 2 000 grains on a 4 d base, 1 tap", s, {"done"}))
    if heavy:
        s = base(20000, 10.0, taps=1, max_settle_time=60.0)
        s["protocol"]["prepare_max_time"] = 60.0
        out.append(("a column of 20 000 grains on a 10 d base, 1 tap", s, {"done"}))
    return out


def outcome_of(status, log):
    if status == "done":
        return "done"
    low = log.lower()
    if "not at rest" in low:
        return "not at rest"
    return "failed"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--binary", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--heavy", action="store_true", help="also the 20 000-grain column")
    a = ap.parse_args()
    work = tempfile.mkdtemp(prefix="taplab-hard-")
    out = open(a.out, "a", buffering=1)
    print("| case | outcome | allowed | wall [s] | steps | largest overlap [d] | message |", file=out)
    print("|---|---|---|---|---|---|---|", file=out)
    failures = 0
    for k, (name, scene, allowed) in enumerate(cases(a.heavy)):
        path = os.path.join(work, f"case{k}.json")
        with open(path, "w") as f:
            json.dump(scene, f)
        t0 = time.time()
        r = subprocess.run([a.binary, "run", path, "--db", os.path.join(work, f"case{k}.db")],
                           capture_output=True, text=True, timeout=3600)
        wall = time.time() - t0
        status, steps, overlap, message = "failed", "", "", ""
        db = os.path.join(work, f"case{k}.db")
        if os.path.exists(db):
            con = sqlite3.connect(db)
            row = con.execute("SELECT status, steps, error FROM jobs ORDER BY id DESC LIMIT 1").fetchone()
            if row:
                status, steps, message = row[0], row[1], row[2] or ""
            ov = con.execute("SELECT max(max_overlap) FROM taps").fetchone()
            overlap = ov[0] if ov and ov[0] is not None else ""
            con.close()
        if not message and status != "done":
            message = (r.stderr.strip().splitlines() or [""])[-1]
        got = outcome_of(status, message + r.stderr[-2000:])
        ok = got in allowed
        failures += not ok
        overlap_text = f"{overlap:.2e}" if isinstance(overlap, float) else str(overlap)
        line = (f"| {name} | {got}{'' if ok else ' (NOT ALLOWED)'} | {', '.join(sorted(allowed))} | "
                f"{wall:.1f} | {steps} | {overlap_text} | {message[:160].replace('|', '/')} |")
        print(line, file=out)
        print(line, file=sys.stderr)
    print(f"\n{len(cases(a.heavy)) - failures}/{len(cases(a.heavy))} cases ended as allowed.", file=out)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
