#!/usr/bin/env python3
"""Kill trials: the daemon SIGKILLed at random moments loses nothing (scripts/kill-trials.sh).

Each trial (seeded: trial t uses random.Random(seed + t)) starts `taplab serve` on a fresh SQLite
store, submits JOBS small tap jobs, and KILLS times waits a random moment, SIGKILLs the daemon
(no warning: no checkpoint is written on the way out) and starts a new one on the same file.
Then it lets the last daemon finish, stops it with SIGTERM and checks, per job:
  - the job is done, every realization has taps 0..taps recorded exactly once;
  - every tap's Phi, energies, steps and the positions of every grain are the same bits as the
    uninterrupted run of the same scene (`taplab run`, once, before the trials);
  - PRAGMA integrity_check says ok.
One line per trial goes to the results file as it ends; the summary comes last.
"""
import argparse
import json
import os
import random
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request


def tiny_scene(seed, taps, realizations):
    # The service tests' small scene (tests/http/helpers.hpp): 40 grains on a 4 cm base, the
    # energy rest criterion, a pulse that lifts the pack so that Phi changes from tap to tap.
    return {
        "seed": seed, "realizations": realizations, "grains": {"count": 40},
        "box": {"side": 4.0}, "fluid": {"gamma": 100.0},
        "measure": {"slab_bottom": 0.5, "slab_top": 0.5},
        "protocol": {"taps": taps, "pulse_duration": 0.01, "fluid_velocity": 5.0,
                     "rest_criterion": "energy"},
    }


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http(port, method, path, body=None, timeout=10):
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", method=method,
                                 data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return json.loads(r.read() or b"null")


def start_daemon(binary, db, log, workers, every):
    for _ in range(5):
        port = free_port()
        p = subprocess.Popen([binary, "serve", "--store", db, "--port", str(port), "--workers",
                              str(workers), "--checkpoint-every", str(every), "--lease", "5"],
                             stdout=log, stderr=subprocess.STDOUT)
        deadline = time.time() + 30
        while time.time() < deadline and p.poll() is None:
            try:
                http(port, "GET", "/v1/health", timeout=1)
                return p, port
            except (urllib.error.URLError, ConnectionError, OSError):
                time.sleep(0.05)
        p.kill()
        p.wait()
    raise RuntimeError("taplab serve did not start (see the trial's log)")


def records(db, job):
    """Per (realization, tap): the record's exact values and the positions' bytes."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    rows = con.execute(
        "SELECT t.realization, t.tap, t.phi, t.kinetic_energy, t.rotational_energy, t.max_overlap, "
        "t.pulse_steps, t.settle_steps, t.slab_lo, t.slab_hi, p.data FROM taps t JOIN positions p "
        "USING (job_id, realization, tap) WHERE t.job_id = ? ORDER BY t.realization, t.tap",
        (job,)).fetchall()
    con.close()
    return rows


def integrity(db):
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    ok = con.execute("PRAGMA integrity_check").fetchone()[0]
    con.close()
    return ok


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trials", type=int)
    ap.add_argument("--binary", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=3)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--taps", type=int, default=30)
    ap.add_argument("--realizations", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--checkpoint-every", type=int, default=3)
    ap.add_argument("--max-wait", type=float, default=3.0, help="longest wait before a kill [s]")
    a = ap.parse_args()

    work = tempfile.mkdtemp(prefix="taplab-kill-trials-")
    out = open(a.out, "a", buffering=1)
    scenes = [tiny_scene(100 + j, a.taps, a.realizations) for j in range(a.jobs)]

    # The references: each scene once, uninterrupted, in one process.
    refs = []
    for j, s in enumerate(scenes):
        path = os.path.join(work, f"scene{j}.json")
        with open(path, "w") as f:
            json.dump(s, f)
        ref = os.path.join(work, f"ref{j}.db")
        with open(os.path.join(work, f"ref{j}.log"), "w") as log:
            subprocess.run([a.binary, "run", path, "--db", ref], stdout=log, stderr=subprocess.STDOUT,
                           check=True, timeout=600)
        refs.append(records(ref, 1))
    expected = a.realizations * (a.taps + 1)
    print(f"# kill trials: {a.trials} trials, {a.jobs} jobs of {a.realizations} realizations x "
          f"{a.taps} taps each, {a.kills} SIGKILLs of the daemon per trial at U(0.2, {a.max_wait}) s, "
          f"{a.workers} workers, a checkpoint every {a.checkpoint_every} taps; seed {a.seed}", file=out)

    passed = kills_total = 0
    failures = []
    t_start = time.time()
    for t in range(a.trials):
        rng = random.Random(a.seed * 1000003 + t)
        db = os.path.join(work, f"trial{t}.db")
        log_path = os.path.join(work, f"trial{t}.log")
        problems = []
        kills = 0
        t0 = time.time()
        with open(log_path, "w") as log:
            daemon, port = start_daemon(a.binary, db, log, a.workers, a.checkpoint_every)
            ids = [http(port, "POST", "/v1/jobs", s)["id"] for s in scenes]
            for _ in range(a.kills):
                time.sleep(rng.uniform(0.2, a.max_wait))
                statuses = [http(port, "GET", f"/v1/jobs/{i}")["status"] for i in ids]
                if all(s == "done" for s in statuses):
                    break  # nothing left to interrupt
                daemon.send_signal(signal.SIGKILL)
                daemon.wait()
                kills += 1
                daemon, port = start_daemon(a.binary, db, log, a.workers, a.checkpoint_every)
            deadline = time.time() + 600
            while time.time() < deadline:
                statuses = [http(port, "GET", f"/v1/jobs/{i}")["status"] for i in ids]
                if all(s in ("done", "failed", "cancelled") for s in statuses):
                    break
                time.sleep(0.2)
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(timeout=60)
            except subprocess.TimeoutExpired:
                problems.append("the daemon did not stop within 60 s of SIGTERM")
                daemon.kill()
                daemon.wait()
        for j, (i, st) in enumerate(zip(ids, statuses)):
            if st != "done":
                problems.append(f"job {i} is {st}")
                continue
            got = records(db, i)
            keys = [(r[0], r[1]) for r in got]
            want_keys = [(r, n) for r in range(a.realizations) for n in range(a.taps + 1)]
            if keys != want_keys:
                problems.append(f"job {i}: {len(got)} tap rows, not each of the {expected} once")
                continue
            for g, w in zip(got, refs[j]):
                if g != w:
                    problems.append(f"job {i} realization {g[0]} tap {g[1]}: not the same bits as "
                                    "the uninterrupted run")
                    break
        ic = integrity(db)
        if ic != "ok":
            problems.append(f"integrity_check: {ic}")
        kills_total += kills
        ok = not problems
        passed += ok
        line = (f"trial {t}: {'ok' if ok else 'FAILED'}, {kills} kills survived, "
                f"{time.time() - t0:.1f} s" + ("" if ok else ": " + "; ".join(problems)))
        print(line, file=out)
        print(line, file=sys.stderr)
        if not ok:
            failures.append((t, log_path))
        else:
            for suffix in ("", "-wal", "-shm"):
                if os.path.exists(db + suffix):
                    os.remove(db + suffix)
    summary = (f"# {passed}/{a.trials} trials passed, {kills_total} SIGKILLs of the daemon survived, "
               f"{time.time() - t_start:.0f} s")
    print(summary, file=out)
    print(summary, file=sys.stderr)
    for t, log_path in failures:
        print(f"# trial {t} failed: its store and log are kept in {work} ({log_path})", file=out)
    return 0 if passed == a.trials else 1


if __name__ == "__main__":
    sys.exit(main())
