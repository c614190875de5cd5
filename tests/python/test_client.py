"""Checks clients/python/taplab_client.py against a real daemon (started by test_client.sh).

usage: python3 tests/python/test_client.py BASE_URL   (TAPLAB_TOKEN: a token the daemon takes)
"""

import io
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "clients", "python"))
from taplab_client import Client, TaplabConnectionError, TaplabError, sse_events  # noqa: E402

TAPS, REALIZATIONS, GRAINS = 2, 2, 40

# tests/http/helpers.hpp's tiny_scene: 40 grains on a 4 cm base, a pulse that lifts the pack, the
# energy rest criterion (a tap ends several times sooner than under "jammed").
TINY = {
    "seed": 1,
    "grains": {"count": GRAINS},
    "box": {"side": 4.0},
    "fluid": {"gamma": 100.0},
    "measure": {"slab_bottom": 0.5, "slab_top": 0.5},
    "protocol": {"taps": TAPS, "pulse_duration": 0.01, "fluid_velocity": 5.0, "rest_criterion": "energy"},
}

failures = []


def check(condition, what):
    print(("ok   " if condition else "FAIL ") + what)
    if not condition:
        failures.append(what)


def raises(call, status):
    try:
        call()
    except TaplabError as e:
        return e if e.status == status else None
    return None


def main(base_url):
    # The stream parser on the format's corner cases: comments, CRLF, several data lines.
    stream = io.BytesIO(b": keep-alive\r\nevent: tap\r\ndata: {}\r\n\r\ndata: a\ndata:b\nid: 3\n\n: bye\n\n")
    check(list(sse_events(stream.readline)) == [("tap", "{}", None), ("message", "a\nb", "3")],
          "sse_events: comments skipped, CRLF and multi-line data read")

    lab = Client(base_url)  # the token from $TAPLAB_TOKEN
    check(lab.health()["status"] == "ok", "GET /v1/health")

    job = lab.submit(TINY, realizations=REALIZATIONS)
    check(job["realizations"] == REALIZATIONS and job["grains"] == GRAINS and job["status"] == "queued",
          f"submit: job {job['id']} queued with {REALIZATIONS} realizations (the argument over the scene)")

    seen = []
    final = lab.wait(job["id"], on_tap=seen.append, timeout=45)
    check(final["status"] == "done", f"wait: job {job['id']} ended {final['status']}")
    expected = {(r, n) for r in range(REALIZATIONS) for n in range(TAPS + 1)}
    check(sorted((t["realization"], t["tap"]) for t in seen) == sorted(expected),
          f"wait: on_tap called once per record ({len(seen)} of {len(expected)})")
    check(all(0.0 < t["phi"] < 0.75 for t in seen), "wait: every tap's phi is a packing fraction")

    phi = lab.phi(job["id"])
    check(phi["mean"]["tap"] == list(range(TAPS + 1)) and len(phi["mean"]["phi"]) == TAPS + 1,
          "phi: one mean entry per tap, tap 0 to the last")
    check(len(phi["realizations"]) == REALIZATIONS and
          all(len(r["phi"]) == TAPS + 1 for r in phi["realizations"]),
          "phi: one entry per tap in every realization")
    by_record = {(t["realization"], t["tap"]): t["phi"] for t in seen}
    check(all(by_record[(r["realization"], n)] == value
              for r in phi["realizations"] for n, value in zip(r["tap"], r["phi"])),
          "phi: the same values the event stream carried")

    xyz = lab.positions(job["id"], TAPS).splitlines()
    check(int(xyz[0]) == GRAINS and len(xyz) == GRAINS + 2 and f"tap={TAPS}" in xyz[1],
          f"positions xyz: {GRAINS} grains after tap {TAPS}")
    csv = lab.positions(job["id"], 0, realization=1, format="csv").splitlines()
    check(csv[0] == "grain,x,y,z" and len(csv) == GRAINS + 1, "positions csv: realization 1, tap 0")
    e = raises(lambda: lab.positions(job["id"], TAPS + 5), 400)
    check(e is not None and e.title == "bad parameter", "positions: a tap past the last is 400 bad parameter")

    try:
        fit = lab.fit(job["id"], c=1)
        check(isinstance(fit, dict), "fit: an answer (converged or saying why not)")
    except TaplabError as err:
        check(err.status in (400, 409, 422), f"fit: refused as an error body ({err})")

    bad = raises(lambda: lab.submit({"grains": {"count": -5}}), 422)
    check(bad is not None and bad.title == "invalid scene" and bad.field == "/grains/count"
          and "/grains/count" in str(bad) and bad.errors, "a bad scene: TaplabError 422 naming /grains/count")
    missing = raises(lambda: lab.job(999999), 404)
    check(missing is not None and missing.title == "no such job", "an unknown job: TaplabError 404")
    check(raises(lambda: lab.cancel(job["id"]), 409) is not None, "cancelling a job that ended: 409")

    # A job far longer than the wait: TimeoutError, then cancel, then wait sees it cancelled.
    long = lab.submit(dict(TINY, protocol=dict(TINY["protocol"], taps=1000)), realizations=1)
    try:
        lab.wait(long["id"], timeout=1.0)
        check(False, "wait(timeout=1) on a 1000-tap job raises TimeoutError")
    except TimeoutError:
        check(True, "wait(timeout=1) on a 1000-tap job raises TimeoutError")
    check(lab.cancel(long["id"])["id"] == long["id"], "cancel: 202 with the job")
    check(lab.wait(long["id"], timeout=30)["status"] == "cancelled", "wait: a cancelled job ends cancelled")

    sweep = lab.submit_sweep(TINY, {"/seed": [1, 2]})
    check(sweep["children"] == 2, "submit_sweep: one job per point")
    check(lab.sweep(sweep["id"])["id"] == sweep["id"], "sweep: read back")
    check(lab.cancel_sweep(sweep["id"])["id"] == sweep["id"], "cancel_sweep")

    unauthorized = raises(lambda: Client(base_url, token="not-a-token").jobs(), 401)
    check(unauthorized is not None, "a wrong token: TaplabError 401")
    port = int(base_url.rsplit(":", 1)[1])
    try:
        Client(f"http://127.0.0.1:{port + 1 if port < 65535 else port - 1}").health()
        check(False, "no daemon: TaplabConnectionError")
    except TaplabConnectionError as err:
        check("http://127.0.0.1:" in str(err) and "taplab serve" in str(err),
              "no daemon: TaplabConnectionError naming the URL, with a hint")
    except TaplabError:
        check(True, "(something else answers on the next port; connection check skipped)")

    print(f"{len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
