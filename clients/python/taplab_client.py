#!/usr/bin/env python3
"""A client of the taplab daemon's HTTP API (docs/API.md), on the Python 3 standard library only.

    from taplab_client import Client, TaplabError
    lab = Client()                       # $TAPLAB_SERVER, else http://127.0.0.1:8080; $TAPLAB_TOKEN
    job = lab.submit({"grains": {"count": 40}, "protocol": {"taps": 4}}, realizations=2)
    lab.wait(job["id"], on_tap=lambda t: print(t["realization"], t["tap"], t["phi"]))
    print(lab.phi(job["id"])["mean"]["phi"])

Every answer other than 2xx raises TaplabError(status, title, detail) built from the service's
error body {error, detail, field?, errors?}; a daemon that cannot be reached raises
TaplabConnectionError (a TaplabError with status None) naming the URL.

As a command: python3 taplab_client.py submit scene.json [--wait] | job ID | phi ID | cancel ID.
"""

import http.client
import json
import os
import socket
import sys
import time
import urllib.parse

DEFAULT_SERVER = "http://127.0.0.1:8080"  # the C++ CLI's default (server/cli/main.cpp)
ENDED = ("done", "failed", "cancelled")


class TaplabError(Exception):
    """An error answer of the service: HTTP status, its `error` (title) and `detail`; for an
    invalid scene or sweep also `field` (the JSON pointer of the first problem) and `errors`
    (every problem)."""

    def __init__(self, status, title, detail, field=None, errors=None):
        self.status = status
        self.title = title
        self.detail = detail
        self.field = field
        self.errors = errors or []
        text = f"{status} {title}: {detail}" if status is not None else f"{title}: {detail}"
        if field:
            text += f" (field {field})"
        super().__init__(text)


class TaplabConnectionError(TaplabError):
    """The daemon did not answer at all (refused, unreachable, reset)."""

    def __init__(self, url, reason):
        super().__init__(None, "cannot reach " + url,
                         f"{reason} (is `taplab serve` running there? the client takes "
                         "Client(base_url), else $TAPLAB_SERVER, else " + DEFAULT_SERVER + ")")
        self.url = url


def _error_from(status, body):
    try:
        problem = json.loads(body)
    except ValueError:
        problem = None
    if not isinstance(problem, dict):
        text = body.decode("utf-8", "replace").strip() if isinstance(body, bytes) else str(body)
        return TaplabError(status, http.client.responses.get(status, "error"), text)
    return TaplabError(status, problem.get("error", ""), problem.get("detail", ""),
                       problem.get("field"), problem.get("errors"))


def sse_events(readline):
    """The Server-Sent Events of a stream, as (event, data, id) tuples. `readline()` returns the
    next line as bytes (b"" at the end). Follows the text/event-stream format: comment lines
    (":...", keep-alives) are skipped, one space after the colon is dropped, several data lines
    join with "\\n", a blank line dispatches, an event with no data is not dispatched."""
    event, data, last_id = "", [], None
    while True:
        raw = readline()
        if not raw:
            return
        line = raw.decode("utf-8").rstrip("\r\n")
        if not line:
            if data:
                yield (event or "message", "\n".join(data), last_id)
            event, data = "", []
            continue
        if line.startswith(":"):
            continue
        name, _, value = line.partition(":")
        if value.startswith(" "):
            value = value[1:]
        if name == "event":
            event = value
        elif name == "data":
            data.append(value)
        elif name == "id" and "\0" not in value:
            last_id = value


class Client:
    """One daemon. `base_url` defaults to $TAPLAB_SERVER, then http://127.0.0.1:8080; `token` to
    $TAPLAB_TOKEN, sent as `Authorization: Bearer <token>` (a daemon started with --auth)."""

    def __init__(self, base_url=None, token=None, timeout=60.0):
        url = base_url or os.environ.get("TAPLAB_SERVER") or DEFAULT_SERVER
        if "://" not in url:
            url = "http://" + url
        parts = urllib.parse.urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"not an http(s) URL: {url!r}")
        self.base_url = url.rstrip("/")
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        self._port = parts.port or (443 if self._https else 80)
        self._prefix = parts.path.rstrip("/")  # a daemon behind a reverse proxy's path
        self.token = token if token is not None else (os.environ.get("TAPLAB_TOKEN") or None)
        self.timeout = timeout

    # ---- jobs

    def submit(self, scene, realizations=None):
        """POST /v1/jobs: the scene is the body; `realizations` overrides the scene's. Returns the
        job (201) with its resolved scene and predicted cost."""
        body = dict(scene)
        if realizations is not None:
            body["realizations"] = realizations
        return self._json("POST", "/v1/jobs", body)

    def job(self, job_id):
        return self._json("GET", f"/v1/jobs/{int(job_id)}")

    def jobs(self, status=None, limit=None, offset=None):
        """GET /v1/jobs: {jobs, total, limit, offset}, newest first."""
        return self._json("GET", "/v1/jobs", query={"status": status, "limit": limit, "offset": offset})

    def cancel(self, job_id):
        """DELETE /v1/jobs/{id}: the job (202); a running job stops within one tap."""
        return self._json("DELETE", f"/v1/jobs/{int(job_id)}")

    def phi(self, job_id):
        """Φ(n) per realization and the mean with its standard error per tap (tap 0 included)."""
        return self._json("GET", f"/v1/jobs/{int(job_id)}/phi")

    def taps(self, job_id, realization=None, first=None, last=None):
        """The tap records, by realization then tap; `first`, `last` inclusive."""
        return self._json("GET", f"/v1/jobs/{int(job_id)}/taps",
                          query={"realization": realization, "from": first, "to": last})["taps"]

    def fit(self, job_id, first=None, last=None, c=None):
        """GET /v1/jobs/{id}/fit: the stretched-exponential fit of the mean Φ(n) over taps
        [first, last]; `c` fixes the exponent."""
        return self._json("GET", f"/v1/jobs/{int(job_id)}/fit",
                          query={"from": first, "to": last, "c": c})

    def positions(self, job_id, tap, realization=0, format="xyz"):
        """The grains after `tap` of `realization` as text: extended XYZ, a LAMMPS dump frame
        ("lammps") or "csv". tap="all" gives every stored tap, one frame after another."""
        query = {"realization": realization, "format": format}
        query["taps" if tap == "all" else "tap"] = tap
        return self._request("GET", f"/v1/jobs/{int(job_id)}/positions", query=query).decode("utf-8")

    def events(self, job_id, timeout=None, last_event_id=None):
        """The job's event stream (GET /v1/jobs/{id}/events) as (event, data dict) pairs until the
        server ends it; `timeout` bounds each wait for the next bytes (socket.timeout)."""
        headers = {"Accept": "text/event-stream"}
        if last_event_id is not None:
            headers["Last-Event-ID"] = last_event_id
        conn, resp = self._open("GET", f"/v1/jobs/{int(job_id)}/events", headers=headers,
                                timeout=timeout)
        try:
            for event, data, event_id in sse_events(resp.readline):
                yield event, json.loads(data), event_id
        finally:
            conn.close()

    def wait(self, job_id, on_tap=None, timeout=None):
        """Follows the job's events until it ends and returns the final job. `on_tap(record)` is
        called once per tap record (realization, tap, phi, ...), in the order they were recorded.
        The stream is reopened when it breaks or stays silent (a long tap): the daemon sends no
        event ids, so it replays the recorded taps, and those already seen are skipped. With too
        many streams open (503) it polls /taps instead. `timeout` [s] bounds the whole wait
        (TimeoutError)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        seen = set()
        last_id = None

        def announce(record):
            key = (record["realization"], record["tap"])
            if key not in seen:
                seen.add(key)
                if on_tap:
                    on_tap(record)

        def remaining():
            if deadline is None:
                return 30.0
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"job {job_id} did not end within {timeout} s")
            return min(left, 30.0)

        while True:
            try:
                for event, data, event_id in self.events(job_id, timeout=remaining(),
                                                         last_event_id=last_id):
                    last_id = event_id or last_id
                    if deadline is not None and time.monotonic() >= deadline:
                        break  # a stream that never goes quiet: the checks below end the wait
                    if event == "tap":
                        announce(data)
                    elif event == "status" and data.get("status") in ENDED:
                        return self.job(job_id)
            except TaplabError as e:
                if e.status != 503:
                    raise
                for record in self.taps(job_id):
                    announce(record)
                job = self.job(job_id)
                if job["status"] in ENDED:
                    return job
                time.sleep(min(1.0, remaining()))
                continue
            except (socket.timeout, ConnectionError, http.client.HTTPException):
                pass  # silent or broken stream: reopen it, after the checks below
            job = self.job(job_id)
            if job["status"] in ENDED:
                for record in self.taps(job_id):  # taps recorded while no stream was open
                    announce(record)
                return job
            remaining()
            time.sleep(0.2)

    # ---- sweeps

    def submit_sweep(self, scene, axes):
        """POST /v1/sweeps: one job per point of the axes ({"/protocol/fluid_velocity": [..]})."""
        return self._json("POST", "/v1/sweeps", {"scene": scene, "axes": axes})

    def sweep(self, sweep_id):
        return self._json("GET", f"/v1/sweeps/{int(sweep_id)}")

    def sweep_summary(self, sweep_id, first=None, last=None, c=None):
        return self._json("GET", f"/v1/sweeps/{int(sweep_id)}/summary",
                          query={"from": first, "to": last, "c": c})

    def cancel_sweep(self, sweep_id):
        return self._json("DELETE", f"/v1/sweeps/{int(sweep_id)}")

    def health(self):
        return self._json("GET", "/v1/health")

    # ---- transport

    def _path(self, path, query=None):
        full = self._prefix + path
        if query:
            pairs = [(k, v) for k, v in query.items() if v is not None]
            if pairs:
                full += "?" + urllib.parse.urlencode(pairs)
        return full

    def _open(self, method, path, body=None, headers=None, query=None, timeout=None):
        """Sends one request and returns (connection, response) once the status is 2xx;
        raises TaplabError for any other status."""
        url = self.base_url + path
        kind = http.client.HTTPSConnection if self._https else http.client.HTTPConnection
        conn = kind(self._host, self._port, timeout=timeout or self.timeout)
        sent = {"Accept": "application/json", **(headers or {})}
        if self.token:
            sent["Authorization"] = "Bearer " + self.token
        data = None
        if body is not None:
            data = json.dumps(body).encode("utf-8")
            sent["Content-Type"] = "application/json"
        try:
            conn.request(method, self._path(path, query), body=data, headers=sent)
            resp = conn.getresponse()
        except (ConnectionError, socket.timeout, socket.gaierror, OSError) as e:
            conn.close()
            raise TaplabConnectionError(url, f"{type(e).__name__}: {e}") from e
        if not 200 <= resp.status < 300:
            try:
                raise _error_from(resp.status, resp.read())
            finally:
                conn.close()
        return conn, resp

    def _request(self, method, path, body=None, query=None):
        conn, resp = self._open(method, path, body=body, query=query)
        try:
            return resp.read()
        finally:
            conn.close()

    def _json(self, method, path, body=None, query=None):
        return json.loads(self._request(method, path, body=body, query=query))


# ---- the command line

def _print_phi(phi):
    mean = phi["mean"]
    print(f"# job {phi['job']}: bulk volume fraction after each tap (tap 0 = prepared pack)")
    print("# tap  phi_mean   std_error  realizations")
    for n, value, error, count in zip(mean["tap"], mean["phi"], mean["standard_error"], mean["count"]):
        shown = "-" if error is None else f"{error:.6f}"
        print(f"{n:5d}  {value:.6f}  {shown:>8}  {count}")


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="taplab_client.py", description="a taplab daemon, from Python")
    parser.add_argument("--server", help=f"the daemon (default $TAPLAB_SERVER, else {DEFAULT_SERVER})")
    commands = parser.add_subparsers(dest="command", required=True)
    submit = commands.add_parser("submit", help="submit a scene file")
    submit.add_argument("scene")
    submit.add_argument("--realizations", type=int)
    submit.add_argument("--wait", action="store_true", help="follow the job's taps, then print phi(n)")
    for name in ("job", "phi", "cancel"):
        commands.add_parser(name).add_argument("id", type=int)
    args = parser.parse_args(argv)

    lab = Client(args.server)
    try:
        if args.command == "submit":
            with open(args.scene, encoding="utf-8") as f:
                job = lab.submit(json.load(f), realizations=args.realizations)
            if not args.wait:
                print(json.dumps(job, indent=2))
                return 0
            print(f"submitted job {job['id']} ({job['grains']} grains, {job['realizations']} "
                  f"realization(s), {job['taps']} taps)", file=sys.stderr)
            end = lab.wait(job["id"], on_tap=lambda t: print(
                f"r{t['realization']} tap {t['tap']}  phi = {t['phi']:.5f}  settle {t['settle_time']:.3f} s",
                file=sys.stderr))
            print(f"job {end['id']} {end['status']}" + (f": {end['error']}" if end.get("error") else ""),
                  file=sys.stderr)
            _print_phi(lab.phi(end["id"]))
            return 0 if end["status"] == "done" else 1
        if args.command == "phi":
            _print_phi(lab.phi(args.id))
        else:
            print(json.dumps(getattr(lab, args.command)(args.id), indent=2))
        return 0
    except TaplabError as e:
        print(f"taplab_client: {e}", file=sys.stderr)
        for problem in e.errors:
            print(f"  {problem.get('field', '')}: {problem.get('detail', '')}", file=sys.stderr)
        return 2 if e.status in (400, 422) else 1


if __name__ == "__main__":
    sys.exit(main())
