#!/usr/bin/env python3
"""The paper's quantitative claims beside what a taplab sweep measured.

Usage:
    python3 scripts/reproduce_table.py --server http://127.0.0.1:8123 --sweep ID [--json OUT.json]

Reads a running taplab daemon's REST API (docs/API.md, docs/OBSERVABLES.md): the sweep
(GET /v1/sweeps/ID), its summary (GET /v1/sweeps/ID/summary, once with the exponent c free and once
with c = 1), and for every child job Φ(n) (/v1/jobs/J/phi), the stored observables
(/v1/jobs/J/observables, /v1/jobs/J/observables/NAME?tap=N, pooled over the realizations) and the
msd (/v1/jobs/J/observables/msd). It prints a markdown table with one row per claim of Pica
Ciamarra, Nicodemi and Coniglio, PRE 73 (2006) (docs/PHYSICS.md names it), the value taplab measured with
its uncertainty and which tap / V it comes from, and a status: "resolved", or "not resolved: why,
and what size / taps / V would resolve it". --json OUT.json also writes every number collected.

Python 3 standard library only. A missing or null value never stops the script: its cell reads
"—" with the reason. Exit code: 0 when the table was printed, 2 when the sweep itself could not be
read (the reason is printed).
"""

import argparse
import json
import math
import sys
import urllib.error
import urllib.parse
import urllib.request

# ---------------------------------------------------------------------------------------------
# The paper's numbers (paper/granular-packs-under-vertical-tapping.tex; misprints fixed as in
# docs/PHYSICS.md §5).

PAPER_V = 0.2        # cm/s: Secs. IV-V, Figs. 6, 7, 11-17 are at this V
PAPER_TAU0 = 0.03    # s
PAPER_N = 1600       # grains
PAPER_REALIZATIONS = 32
# Φ after n taps at V = 0.2 cm/s, τ0 = 0.03 s (captions of Figs. 14 and 16, text of Sec. V.C).
PAPER_PHI = {1: 0.576, 10: 0.596, 100: 0.612, 300: 0.616}
PAPER_BETA = (1.17, 0.04)
PAPER_TAU_AT_02 = 100.0  # "n0 = 100 correspond to the compaction time" (Sec. V.B), V = 0.2 cm/s
PAPER_ALPHA2_H = (2.8, 0.1)
PAPER_ALPHA2_Z = (4.3, 0.2)
PAPER_XI_PLATEAU = (0.5, 1.5)
PAPER_XI_CUTOFF = 1.2    # d
PAPER_SLOPE = 0.05       # cm^-2: ∂Δ/∂v ≈ 0.01/0.2 (Sec. V.D)
PAPER_CAGE = 0.05        # d
PAPER_FORCE_SLAB = (8.0, 10.0)  # cm
SQRT3 = math.sqrt(3.0)

# What "resolved" asks of a measurement (the thresholds are this script's, stated in the rows).
PHI_SE_MAX = 0.005       # the paper's Φ values are 0.004-0.02 apart
C_ERR_MAX = 0.3          # enough to tell c ≈ 1 from 0.5 or 2
BETA_ERR_MAX = 0.2       # against the paper's 1.17 ± 0.04
D_REL_ERR_MAX = 0.5
ALPHA2_H_ERR_MAX = 0.3
ALPHA2_Z_ERR_MAX = 0.6
XI_ERR_MAX = 0.3
XI_MIN_NP = 10           # fastest grains per realization for ξ_p to mean something
SLOPE_ERR_MAX = 0.02     # cm^-2
MIN_HIST_SAMPLES = 200
MIN_VORONOI_SAMPLES = 500
MIN_FORCE_SAMPLES = 300
MIN_PHI_CHANGE = 0.01    # the paper's P(v), P(f) span Φ = 0.576-0.616
MAX_TAPS_FETCHED = 60    # per observable and child (evenly spread over the late taps)

DASH = "—"


# ---------------------------------------------------------------------------------------------
# Numbers

def num(x):
    """A finite float, or None (null, NaN, a string, a missing key...)."""
    if isinstance(x, bool) or x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def dig(obj, *keys):
    """obj[k0][k1]... or None when any step is missing."""
    for k in keys:
        if isinstance(obj, dict):
            obj = obj.get(k)
        elif isinstance(obj, list) and isinstance(k, int) and -len(obj) <= k < len(obj):
            obj = obj[k]
        else:
            return None
    return obj


def sig(v, n=3):
    v = num(v)
    if v is None:
        return DASH
    return "%.*g" % (n, v)


def pm(v, e=None):
    """v ± e with e to two significant digits; "—" for a missing v."""
    v, e = num(v), num(e)
    if v is None:
        return DASH
    if e is None or e <= 0:
        return sig(v, 4)
    if (v != 0 and abs(v) < 1e-3) or abs(v) >= 1e5:
        exponent = int(math.floor(math.log10(abs(v) if v != 0 else e)))
        scale = 10.0 ** exponent
        return "(%s)e%d" % (pm(v / scale, e / scale), exponent)
    decimals = 1 - int(math.floor(math.log10(e)))
    if decimals <= 0:  # an error of 10 or more: the value to two significant digits at least
        return "%s ± %.0f" % ("%.0f" % v if abs(v) >= 10 else sig(v, 2), e)
    decimals = min(decimals, 8)
    return "%.*f ± %.*f" % (decimals, v, decimals, e)


def sigmas_apart(a, ea, b, eb=0.0):
    a, b, ea, eb = num(a), num(b), num(ea), num(eb) or 0.0
    if a is None or b is None or ea is None:
        return None
    s = math.sqrt(ea * ea + eb * eb)
    return abs(a - b) / s if s > 0 else None


def mean_se(values):
    xs = [v for v in (num(x) for x in values) if v is not None]
    if not xs:
        return None, None, 0
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return m, None, len(xs)
    var = sum((x - m) ** 2 for x in xs) / (len(xs) - 1)
    return m, math.sqrt(var / len(xs)), len(xs)


def weighted_line(xs, ys, es):
    """Weighted least squares y = a + b x; returns (b, σ_b) or (None, None)."""
    pts = [(x, y, e) for x, y, e in zip(xs, ys, es)
           if num(x) is not None and num(y) is not None and num(e) is not None and e > 0]
    if len(pts) < 2:
        return None, None
    w = [1.0 / (e * e) for _, _, e in pts]
    sw = sum(w)
    mx = sum(wi * x for wi, (x, _, _) in zip(w, pts)) / sw
    my = sum(wi * y for wi, (_, y, _) in zip(w, pts)) / sw
    sxx = sum(wi * (x - mx) ** 2 for wi, (x, _, _) in zip(w, pts))
    if sxx <= 0:
        return None, None
    sxy = sum(wi * (x - mx) * (y - my) for wi, (x, y, _) in zip(w, pts))
    return sxy / sxx, math.sqrt(1.0 / sxx)


def power_law(xs, ys, sigmas):
    """ln y = ln a + k ln x, weighted by (y/σ)² as the server's fit_power_law (fallback only)."""
    pts = [(x, y, s) for x, y, s in zip(xs, ys, sigmas) if num(x) and num(y) and x > 0 and y > 0]
    if len(set(p[0] for p in pts)) < 2:
        return None
    weighted = all(num(s) is not None and s > 0 for _, _, s in pts)
    s0 = sx = sy = sxx = sxy = 0.0
    rows = []
    for x, y, s in pts:
        a, b = math.log(x), math.log(y)
        rel = s / y if weighted else 1.0
        wi = 1.0 / (rel * rel)
        s0 += wi; sx += wi * a; sy += wi * b; sxx += wi * a * a; sxy += wi * a * b
        rows.append((a, b, wi))
    delta = s0 * sxx - sx * sx
    if delta <= 0:
        return None
    slope = (s0 * sxy - sx * sy) / delta
    intercept = (sxx * sy - sx * sxy) / delta
    chi2 = sum(wi * (b - intercept - slope * a) ** 2 for a, b, wi in rows)
    dof = len(rows) - 2
    scale = 1.0 if weighted else (chi2 / dof if dof > 0 else float("nan"))
    err = math.sqrt(s0 / delta * scale) if math.isfinite(scale) else None
    return {"exponent": slope, "error": err, "points": len(rows), "weighted": weighted,
            "chi2_per_dof": chi2 / dof if dof > 0 else None}


def merge_comoments(parts):
    """Pébay's pairwise merge of {n, mean_x, mean_y, cxx, cxy, cyy}."""
    tot = None
    for c in parts:
        n = num(dig(c, "n"))
        if not n:
            continue
        c = {k: num(c.get(k)) for k in ("mean_x", "mean_y", "cxx", "cxy", "cyy")}
        if any(v is None for v in c.values()):
            continue
        c["n"] = n
        if tot is None:
            tot = dict(c)
            continue
        na, nb = tot["n"], n
        nn = na + nb
        dx, dy = c["mean_x"] - tot["mean_x"], c["mean_y"] - tot["mean_y"]
        f = na * nb / nn
        tot = {"n": nn,
               "mean_x": tot["mean_x"] + dx * nb / nn,
               "mean_y": tot["mean_y"] + dy * nb / nn,
               "cxx": tot["cxx"] + c["cxx"] + dx * dx * f,
               "cxy": tot["cxy"] + c["cxy"] + dx * dy * f,
               "cyy": tot["cyy"] + c["cyy"] + dy * dy * f}
    return tot


def ols_slope(c):
    """Least-squares slope of pooled comoments and its standard error."""
    if not c or c["n"] < 3 or not c["cxx"] > 0:
        return None, None
    b = c["cxy"] / c["cxx"]
    resid = max(c["cyy"] - c["cxy"] ** 2 / c["cxx"], 0.0)
    return b, math.sqrt(resid / (c["n"] - 2) / c["cxx"])


# ---------------------------------------------------------------------------------------------
# HTTP

class Client:
    def __init__(self, base, timeout):
        self.base = base.rstrip("/")
        self.timeout = timeout
        self.log = []  # every request: path, outcome

    def get(self, path, params=None):
        """(parsed JSON, None) or (None, the reason)."""
        url = self.base + path
        if params:
            url += "?" + urllib.parse.urlencode(params)
        req = urllib.request.Request(url, headers={"Accept": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                body = r.read()
        except urllib.error.HTTPError as e:
            detail = ""
            try:
                j = json.loads(e.read().decode("utf-8", "replace"))
                detail = "%s: %s" % (j.get("error", ""), j.get("detail", ""))
            except Exception:  # a body that is not JSON
                detail = e.reason if isinstance(e.reason, str) else ""
            why = "GET %s answered %d %s" % (path, e.code, detail.strip(": "))
            self.log.append({"path": url, "error": why})
            return None, why
        except Exception as e:  # URLError, timeout, reset...
            why = "GET %s failed: %s" % (path, getattr(e, "reason", e))
            self.log.append({"path": url, "error": why})
            return None, why
        try:
            obj = json.loads(body.decode("utf-8", "replace"))
        except ValueError as e:
            why = "GET %s: the answer is not JSON (%s)" % (path, e)
            self.log.append({"path": url, "error": why})
            return None, why
        self.log.append({"path": url, "ok": True})
        return obj, None


# ---------------------------------------------------------------------------------------------
# Collecting

def numbers(xs):
    """A list of finite floats, or None if xs is not a list or holds anything else."""
    if not isinstance(xs, list):
        return None
    out = [num(x) for x in xs]
    return None if any(x is None for x in out) else out


def spread(values, cap):
    values = sorted(values)
    if len(values) <= cap:
        return values
    step = (len(values) - 1) / (cap - 1)
    return sorted(set(values[int(round(k * step))] for k in range(cap)))


def late_taps(taps, last, cap):
    """The stored taps in the second half of the run (at least the last stored one)."""
    taps = sorted(t for t in taps if isinstance(t, int))
    if not taps:
        return []
    late = [t for t in taps if t >= last / 2.0] or [taps[-1]]
    return spread(late, cap)


def fit_param(fit, name):
    return num(dig(fit, "parameters", name, "value")), num(dig(fit, "parameters", name, "error"))


def extract_displacements(d):
    rm = d.get("realization_means") or {}
    avail = d.get("cos_alpha_available")
    if isinstance(avail, list):
        avail = bool(avail) and all(bool(a) for a in avail)
    return {"alpha2_h_realization_mean": num(dig(rm, "/alpha2/h", "mean")),
            "alpha2_h_realization_se": num(dig(rm, "/alpha2/h", "standard_error")),
            "alpha2_z_realization_mean": num(dig(rm, "/alpha2/z", "mean")),
            "alpha2_z_realization_se": num(dig(rm, "/alpha2/z", "standard_error")),
            "alpha2_h_pooled": num(dig(d, "alpha2", "h")),
            "alpha2_z_pooled": num(dig(d, "alpha2", "z")),
            "mean_magnitude": num(d.get("mean_magnitude")),
            "mean_dz": num(d.get("mean_dz")),
            "bulk_grains": num(dig(d, "bulk", "grains")),
            "realizations": num(d.get("realizations")),
            "cos_alpha_available": avail,
            "p_cos_alpha": {k: dig(d, "p_cos_alpha", k) for k in ("edges", "counts", "samples", "undefined")}}


def extract_heterogeneity(d):
    rm = d.get("realization_means") or {}
    out = []
    for k, e in enumerate(as_list(d.get("fractions"))):
        out.append({"p": num(dig(e, "p")), "n": num(dig(e, "n")), "n_p": num(dig(e, "n_p")),
                    "s_p": num(dig(e, "s_p")), "s_random": num(dig(e, "s_random")),
                    "xi_pooled": num(dig(e, "xi")),
                    "xi_realization_mean": num(dig(rm, "/fractions/%d/xi" % k, "mean")),
                    "xi_realization_se": num(dig(rm, "/fractions/%d/xi" % k, "standard_error"))})
    return {"cutoff": num(dig(d, "parameters", "cutoff")), "realizations": num(d.get("realizations")),
            "fractions": out}


def extract_correlations(d):
    rm = d.get("realization_means") or {}
    out = {"realizations": num(d.get("realizations"))}
    for name in ("displacement_vs_free_volume", "displacement_vs_compression", "compression_vs_volume"):
        out[name] = {"comoments": dig(d, "fits", name, "comoments"),
                     "slope_pooled": num(dig(d, "fits", name, "slope")),
                     "slope_realization_mean": num(dig(rm, "/fits/%s/slope" % name, "mean")),
                     "slope_realization_se": num(dig(rm, "/fits/%s/slope" % name, "standard_error"))}
    return out


def extract_voronoi(d):
    rm = d.get("realization_means") or {}
    out = {"n": num(dig(d, "moments", "n")), "mean": num(d.get("mean")), "sigma": num(d.get("sigma")),
           "skewness": num(d.get("skewness")), "phi_voronoi": num(d.get("phi_voronoi")),
           "k": {k: num(dig(d, "k", k)) for k in ("aste", "sample_min", "moments")},
           "k_realization": {k: {"mean": num(dig(rm, "/k/" + k, "mean")),
                                 "se": num(dig(rm, "/k/" + k, "standard_error"))}
                             for k in ("aste", "sample_min", "moments")},
           "p_v": {k: dig(d, "p_v", k) for k in ("edges", "counts", "samples", "above", "below")},
           "realizations": num(d.get("realizations"))}
    return out


def extract_forces(d):
    rm = d.get("realization_means") or {}
    return {"p_f": {k: dig(d, "p_f", k) for k in ("edges", "counts", "samples", "above", "below")},
            "mean_force": num(d.get("mean_force")),
            "mean_force_realization_se": num(dig(rm, "/mean_force", "standard_error")),
            "slab": d.get("slab"), "slab_parameter": dig(d, "parameters", "slab"),
            "contacts": num(d.get("contacts")), "realizations": num(d.get("realizations"))}


def extract_gr(d):
    return {k: d.get(k) for k in ("edges", "r", "pairs", "ideal", "g")}


def extract_msd(d):
    a_h, a_z = as_list(dig(d, "alpha2", "h")), as_list(dig(d, "alpha2", "z"))
    return {"t_w": num(d.get("t_w")), "last_tap": num(d.get("last_tap")),
            "lags": len(as_list(d.get("t"))),
            "bulk_grains": num(dig(d, "bulk", "grains")),
            "D": num(dig(d, "diffusion", "D")),
            "D_standard_error": num(dig(d, "diffusion", "standard_error")),
            "D_realization_se": num(dig(d, "realization_means", "/diffusion/D", "standard_error")),
            "alpha2_h": [num(x) for x in a_h], "alpha2_z": [num(x) for x in a_z]}


EXTRACT = {"displacements": extract_displacements, "heterogeneity": extract_heterogeneity,
           "correlations": extract_correlations, "voronoi": extract_voronoi,
           "forces": extract_forces, "gr": extract_gr}


def as_dict(x):
    return x if isinstance(x, dict) else {}


def as_list(x):
    return x if isinstance(x, list) else []


def as_int(x):
    return x if isinstance(x, int) and not isinstance(x, bool) else None


def collect(client, sweep_id, cap):
    data = {"server": client.base, "sweep": sweep_id, "errors": []}
    sweep, err = client.get("/v1/sweeps/%s" % sweep_id)
    if err or not isinstance(sweep, dict):
        data["fatal"] = err or "GET /v1/sweeps/%s: not a sweep object" % sweep_id
        return data
    data["sweep_status"] = sweep.get("status")
    data["axes"] = sweep.get("axes")
    summary, err = client.get("/v1/sweeps/%s/summary" % sweep_id)
    if err:
        data["errors"].append(err)
    summary1, err1 = client.get("/v1/sweeps/%s/summary" % sweep_id, {"c": "1"})
    if err1:
        data["errors"].append(err1)
    data["summary_available"] = isinstance(summary, dict)
    summary, summary1 = as_dict(summary), as_dict(summary1)
    laws = summary.get("power_laws")
    laws1 = summary1.get("power_laws")
    # None: no summary (the script fits the laws itself); a list: the server's laws.
    data["power_laws"] = [l for l in laws if isinstance(l, dict)] if isinstance(laws, list) else None
    data["power_laws_c1"] = [l for l in laws1 if isinstance(l, dict)] if isinstance(laws1, list) else None
    data["power_laws_note"] = summary.get("power_laws_note")
    points = {as_int(p.get("job")): p for p in as_list(summary.get("points")) if isinstance(p, dict)}
    points1 = {as_int(p.get("job")): p for p in as_list(summary1.get("points")) if isinstance(p, dict)}

    children = []
    for entry in as_list(sweep.get("jobs")):
        if not isinstance(entry, dict):
            continue
        c = {"child": entry.get("child"), "job": as_int(entry.get("job")), "point": entry.get("point"),
             "status": entry.get("status"), "notes": [], "phi": {}, "obs": {}, "obs_errors": {},
             "observe": {}, "diameter": 1.0}
        children.append(c)
        try:
            collect_child(client, c, entry, points, points1, cap)
        except Exception as e:  # an answer of an unexpected shape: keep what was read
            c["notes"].append("could not read everything of job %s: %s: %s" % (c["job"], type(e).__name__, e))
    data["children"] = children
    return data


def collect_child(client, c, entry, points, points1, cap):
    job = c["job"]
    jv, err = client.get("/v1/jobs/%s" % job)
    if err:
        c["notes"].append(err)
    jv = as_dict(jv)
    scene = as_dict(jv.get("scene"))
    c["V"] = num(dig(scene, "protocol", "fluid_velocity"))
    if c["V"] is None:
        c["V"] = num(dig(entry, "point", "/protocol/fluid_velocity"))
    if c["V"] is not None and c["V"] <= 0:
        c["V"] = None
    c["tau0"] = num(dig(scene, "protocol", "pulse_duration"))
    c["taps"] = as_int(dig(scene, "protocol", "taps")) or as_int(jv.get("taps"))
    c["grains"] = as_int(dig(scene, "grains", "count")) or as_int(jv.get("grains"))
    c["diameter"] = num(dig(scene, "grains", "diameter")) or 1.0
    c["realizations"] = as_int(jv.get("realizations")) or as_int(scene.get("realizations"))
    c["side"] = num(dig(scene, "box", "side"))
    c["gamma"] = num(dig(scene, "fluid", "gamma"))
    c["observe"] = as_dict(scene.get("observe"))
    c["error"] = jv.get("error")
    if isinstance(jv.get("status"), str):
        c["status"] = jv["status"]

    # Φ(n)
    phi, err = client.get("/v1/jobs/%s/phi" % job)
    if err:
        c["notes"].append(err)
    else:
        m = as_dict(as_dict(phi).get("mean"))
        for k, t in enumerate(as_list(m.get("tap"))):
            if as_int(t) is None:
                continue
            c["phi"][t] = {"phi": num(dig(m, "phi", k)), "se": num(dig(m, "standard_error", k)),
                           "count": dig(m, "count", k)}
    stored_last = max(c["phi"]) if c["phi"] else None
    c["last_tap"] = stored_last

    # Fits and D: the summary, else the job's own routes.
    p, p1 = points.get(job), points1.get(job)
    if p is not None:
        c["fit"] = p.get("fit")
        c["diffusion"] = p.get("diffusion")
        c["diffusion_note"] = p.get("diffusion_note")
        c["tau_times_D"] = p.get("tau_times_D")
        c["phi_first"], c["phi_last"] = p.get("phi_first"), p.get("phi_last")
    if p1 is not None:
        c["fit_c1"] = p1.get("fit")
        c["tau_times_D_c1"] = p1.get("tau_times_D")
    if p is None and c["status"] == "done":
        c["fit"], err = client.get("/v1/jobs/%s/fit" % job)
        if err:
            c["notes"].append(err)
    if p1 is None and c["status"] == "done":
        c["fit_c1"], err = client.get("/v1/jobs/%s/fit" % job, {"c": "1"})
        if err:
            c["notes"].append(err)

    # Observables
    index, err = client.get("/v1/jobs/%s/observables" % job)
    index = as_dict(as_dict(index).get("observables"))
    if err:
        c["notes"].append(err)
    c["stored"] = {k: (v.get("taps") if isinstance(v, dict) and "taps" in v else "from positions")
                   for k, v in index.items()}
    last = c["taps"] if isinstance(c["taps"], int) else (stored_last or 0)
    for name, extract in EXTRACT.items():
        taps = [t for t in as_list(dig(index, name, "taps")) if as_int(t) is not None]
        if not taps:
            c["obs_errors"][name] = ("the scene does not observe %s" % name
                                     if name not in c["observe"] else "no stored results yet")
            continue
        if name in ("voronoi", "forces", "gr"):
            chosen = spread(taps, cap)  # the claims compare early and late taps
        else:
            chosen = late_taps(taps, last, cap)
        got = {}
        for t in chosen:
            d, err = client.get("/v1/jobs/%s/observables/%s" % (job, name), {"tap": t})
            if err:
                c["obs_errors"].setdefault(name, err)
                continue
            if not isinstance(d, dict) or d.get("error"):
                c["obs_errors"].setdefault(name, "tap %s: %s" % (t, as_dict(d).get("error") or "not an object"))
                continue
            try:
                got[t] = extract(d)
            except Exception as e:  # an unexpected shape: keep going
                c["obs_errors"].setdefault(name, "tap %s: unexpected JSON (%s)" % (t, e))
        c["obs"][name] = got
        c["obs"][name + "_taps_stored"] = taps
    if "msd" in index or "msd" in c["observe"]:
        d, err = client.get("/v1/jobs/%s/observables/msd" % job)
        if err or not isinstance(d, dict):
            c["obs_errors"]["msd"] = err or "msd: not an object"
        else:
            c["obs"]["msd"] = extract_msd(d)
            # α₂ per lag of each realization: the pooled sample's mixes realizations of different
            # variances, which inflates its kurtosis.
            per = []
            for r in range(c["realizations"] if isinstance(c.get("realizations"), int) else 0):
                dr, err = client.get("/v1/jobs/%s/observables/msd" % job, {"realization": r})
                if err or not isinstance(dr, dict):
                    c["obs_errors"]["msd_realization"] = err or "msd: not an object"
                    continue
                per.append(extract_msd(dr))
            c["obs"]["msd"]["per_realization"] = [{"alpha2_h": x["alpha2_h"], "alpha2_z": x["alpha2_z"],
                                                    "D": x["D"], "bulk_grains": x["bulk_grains"]} for x in per]
            if p is None and c.get("diffusion") is None and c["obs"]["msd"]["D"] is not None:
                m = c["obs"]["msd"]
                c["diffusion"] = {"D": m["D"], "standard_error": m["D_standard_error"],
                                  "realization_standard_error": m["D_realization_se"], "t_w": m["t_w"]}
    else:
        c["obs_errors"]["msd"] = "the scene does not observe msd"
    if "trajectories" in index:
        d, err = client.get("/v1/jobs/%s/observables/trajectories" % job)
        if err or not isinstance(d, dict):
            c["obs_errors"]["trajectories"] = err or "trajectories: not an object"
        else:
            cages = [num(as_dict(g).get("cage_size")) for r in as_list(d.get("trajectories"))
                     for g in as_list(as_dict(r).get("grains"))]
            c["obs"]["trajectories"] = {"cage_sizes": cages,
                                        "first_tap": dig(d, "trajectories", 0, "first_tap"),
                                        "last_tap": dig(d, "trajectories", 0, "last_tap")}
    else:
        c["obs_errors"]["trajectories"] = "the scene does not observe trajectories"
    data["children"] = children
    return data


# ---------------------------------------------------------------------------------------------
# Judging

class Status:
    def __init__(self):
        self.reasons = []
        self.needs = []

    def no(self, why):
        if why and why not in self.reasons:
            self.reasons.append(why)

    def need(self, what):
        if what and what not in self.needs:
            self.needs.append(what)

    def text(self):
        if not self.reasons:
            return "resolved"
        t = "not resolved: " + "; ".join(self.reasons)
        if self.needs:
            t += "; would need " + "; ".join(self.needs)
        return t


def vlabel(c):
    return "V = %s cm/s" % sig(c.get("V"), 3)


def where(c):
    return "job %s, %s, τ₀ = %s s, %s grains × %s realizations, %s taps" % (
        c.get("job"), vlabel(c), sig(c.get("tau0"), 3), c.get("grains"), c.get("realizations"), c.get("taps"))


def check_paper_conditions(st, c):
    """The paper measured at V = 0.2 cm/s, τ0 = 0.03 s."""
    V, t0 = c.get("V"), c.get("tau0")
    if V is None or abs(V - PAPER_V) > 1e-9 * PAPER_V + 1e-12:
        st.no("measured at %s; the paper at V = 0.2 cm/s" % (vlabel(c) if V is not None else "an unknown V"))
        st.need("a child at V = 0.2 cm/s run ≥ 300 taps (3 × the paper's τ ≈ 100)")
    if t0 is None or abs(t0 - PAPER_TAU0) > 1e-9:
        st.no("τ₀ = %s s; the paper's is 0.03 s" % sig(t0, 3))
        st.need("pulse_duration 0.03 s")


def check_done(st, c):
    if c.get("status") != "done":
        st.no("job %s is %s%s" % (c.get("job"), c.get("status"),
                                  (" (%s)" % c["error"]) if c.get("error") else ""))


def fit_problems(fit, taps):
    if not isinstance(fit, dict):
        return ["no compaction fit (job not done)"]
    if not fit.get("converged"):
        return ["the fit did not converge (%s)" % (fit.get("message") or "no reason given")]
    tau, err = fit_param(fit, "tau")
    probs = []
    if tau is None:
        return ["τ is undefined"]
    if err is None or err > tau:
        probs.append("τ = %s taps: its error exceeds its value" % pm(tau, err))
    if isinstance(taps, int) and tau > 3 * taps:
        probs.append("τ = %s taps > 3 × the %d taps run" % (sig(tau), taps))
    if tau < 1:
        probs.append("τ = %s < 1 tap: compaction is over within the first tap" % sig(tau))
    return probs


def tau_estimate(c):
    """(τ, how it was found, whether it is a fit that resolves τ)."""
    for key, label in (("fit", "the fit with c free"), ("fit_c1", "the fit with c = 1")):
        f = c.get(key)
        if isinstance(f, dict) and f.get("converged") and not fit_problems(f, c.get("taps")):
            return fit_param(f, "tau")[0], label, True
    for key, label in (("fit", "c free"), ("fit_c1", "c = 1")):
        f = c.get(key)
        tau, err = fit_param(f, "tau")
        if isinstance(f, dict) and f.get("converged") and tau is not None and tau > 0:
            upper = tau + (err or 0)
            return upper, "τ + σ_τ of the poorly determined fit (%s: %s)" % (label, pm(tau, err)), False
    V = c.get("V")
    if V:
        return (PAPER_TAU_AT_02 * (V / PAPER_V) ** (-PAPER_BETA[0]),
                "the paper's scale τ ≈ 100 taps at 0.2 cm/s, ∝ V^−1.17 (no usable fit here)", False)
    return None, "no fit and no V", False


def taps_needed_text(c):
    tau, how, _ = tau_estimate(c)
    if tau is None:
        return "a τ to go by (%s)" % how
    return "≈ 3τ ≈ %d taps at %s (τ ≈ %s from %s)" % (int(math.ceil(3 * tau)), vlabel(c), sig(tau), how)


def realizations_for(se, target, have):
    if se is None or not have:
        return None
    return int(math.ceil(have * (se / target) ** 2))


# ---------------------------------------------------------------------------------------------
# Rows

def row(claim, value, status, data=None):
    return {"claim": claim, "taplab": value, "status": status, "data": data or {}}


def missing_row(claim, why):
    return row(claim, "%s (%s)" % (DASH, why), "not resolved: " + why)


def done_children(data):
    return [c for c in data.get("children") or [] if c.get("status") == "done"]


def reference_child(data):
    """The child nearest the paper's V = 0.2 cm/s (in ln V), then τ0 = 0.03 s; done ones first."""
    kids = [c for c in data.get("children") or [] if c.get("V")]
    if not kids:
        return None

    def key(c):
        return (c.get("status") != "done", abs(math.log(c["V"] / PAPER_V)),
                abs((c.get("tau0") or 0) - PAPER_TAU0))
    return sorted(kids, key=key)[0]


def rows_phi(data, ref):
    out = []
    for n, paper in sorted(PAPER_PHI.items()):
        claim = "Φ after %d tap%s ≈ %.3f (V = 0.2 cm/s, τ₀ = 0.03 s; Figs. 14, 16, Sec. V.C)" % (
            n, "" if n == 1 else "s", paper)
        if ref is None:
            out.append(missing_row(claim, "the sweep has no child with a fluid velocity"))
            continue
        st = Status()
        check_paper_conditions(st, ref)
        rec = ref["phi"].get(n)
        taps = ref.get("taps")
        if rec is None or rec.get("phi") is None:
            if isinstance(taps, int) and taps < n:
                why = "the job runs %d taps" % taps
                st.need("≥ %d taps" % n)
            else:
                why = "tap %d not recorded (job %s is %s)" % (n, ref.get("job"), ref.get("status"))
            st.no(why)
            out.append(row(claim, "%s (%s)" % (DASH, why), st.text(), {"job": ref.get("job"), "tap": n}))
            continue
        phi, se, k = rec["phi"], rec.get("se"), rec.get("count")
        dev = sigmas_apart(phi, se, paper)
        value = "%s at tap %d (mean ± s.e. over %s realizations; %s)%s" % (
            pm(phi, se), n, k, where(ref),
            "; %+.3f from the paper = %.1fσ" % (phi - paper, dev) if dev is not None else "")
        if se is None:
            st.no("no standard error (one realization)")
            st.need("≥ 2 realizations")
        elif se > PHI_SE_MAX:
            st.no("standard error %s > %s" % (sig(se, 2), PHI_SE_MAX))
            r = realizations_for(se, PHI_SE_MAX, k)
            st.need("≈ %d realizations (the paper averages 32)" % r if r else "more realizations")
        out.append(row(claim, value, st.text(), {"job": ref.get("job"), "tap": n, "phi": phi, "se": se,
                                                  "paper": paper}))
    return out


def rows_fit_per_v(data):
    out = []
    kids = sorted(data.get("children") or [], key=lambda c: (c.get("V") or 0))
    for c in kids:
        claim = "Φ(n) = Φ∞ − (Φ∞ − Φ₀) exp[−(n/τ)^c] with c ≈ 1 (Eq. 1), at %s" % vlabel(c)
        st = Status()
        check_done(st, c)
        f = c.get("fit")
        cv, ce = fit_param(f, "c")
        tau, te = fit_param(f, "tau")
        pinf, pe = fit_param(f, "phi_inf")
        for p in fit_problems(f, c.get("taps")):
            st.no(p)
        if isinstance(f, dict) and f.get("converged") and (ce is None or ce > C_ERR_MAX):
            st.no("c's error %s > %s" % (sig(ce, 2), C_ERR_MAX))
        if st.reasons and c.get("status") == "done":
            st.need(taps_needed_text(c))
        if isinstance(f, dict):
            value = "c = %s, τ = %s taps, Φ∞ = %s (fit of taps %s, c free, %s; χ²/dof = %s%s)" % (
                pm(cv, ce), pm(tau, te), pm(pinf, pe), "–".join(str(x) for x in as_list(f.get("taps"))),
                "converged" if f.get("converged") else "not converged", sig(f.get("chi2_per_dof"), 2),
                "; errors scaled by χ²" if f.get("errors_scaled_by_chi2") else "")
        else:
            value = "%s (no fit: job %s is %s)" % (DASH, c.get("job"), c.get("status"))
        value += "; %s" % where(c)
        out.append(row(claim, value, st.text(), {"job": c.get("job"), "V": c.get("V"), "fit": f}))
    return out


def row_tau_at_ref(data, ref):
    claim = "compaction time τ ≈ 100 taps at V = 0.2 cm/s (\"n₀ = 100 correspond to the compaction time\", Sec. V.B)"
    if ref is None:
        return missing_row(claim, "no child with a fluid velocity")
    st = Status()
    check_paper_conditions(st, ref)
    check_done(st, ref)
    parts = []
    for key, label in (("fit", "c free"), ("fit_c1", "c = 1")):
        tau, te = fit_param(ref.get(key), "tau")
        conv = dig(ref, key, "converged")
        parts.append("τ = %s taps (%s%s)" % (pm(tau, te), label, "" if conv else ", not converged"))
    probs_free = fit_problems(ref.get("fit"), ref.get("taps"))
    probs_c1 = fit_problems(ref.get("fit_c1"), ref.get("taps"))
    if probs_free and probs_c1:
        for p in probs_free:
            st.no("c free: " + p)
        for p in probs_c1:
            st.no("c = 1: " + p)
        st.need(taps_needed_text(ref))
    return row(claim, "; ".join(parts) + "; " + where(ref), st.text(),
               {"job": ref.get("job"), "fit": ref.get("fit"), "fit_c1": ref.get("fit_c1")})


def law_children(data, law):
    ids = [j for j in as_list(law.get("jobs")) if as_int(j) is not None]
    return [c for c in data.get("children") or [] if c.get("job") in ids]


def fallback_laws(data, key):
    """The server's laws when the summary is missing: one group of every done child."""
    kids = done_children(data)
    xs, ys, ss, jobs = [], [], [], []
    for c in kids:
        f = c.get(key)
        tau, te = fit_param(f, "tau")
        if isinstance(f, dict) and f.get("converged") and tau and tau > 0 and c.get("V"):
            xs.append(c["V"]); ys.append(tau); ss.append(te); jobs.append(c["job"])
    law = {"axes_held": {}, "jobs": [c["job"] for c in kids], "computed_by": "reproduce_table.py"}
    p = power_law(xs, ys, ss)
    law["tau"] = ({"beta": {"value": -p["exponent"], "error": p["error"]}, "points": p["points"]}
                  if p else None)
    if not p:
        law["tau_note"] = "fewer than two fluid velocities with a converged compaction fit"
    xs, ys, ss = [], [], []
    for c in kids:
        d = as_dict(c.get("diffusion"))
        D = num(d.get("D"))
        e = num(d.get("realization_standard_error")) or num(d.get("standard_error"))
        if D and D > 0 and c.get("V"):
            xs.append(c["V"]); ys.append(D); ss.append(e)
    p = power_law(xs, ys, ss)
    law["diffusion"] = ({"beta": {"value": p["exponent"], "error": p["error"]}, "points": p["points"]}
                        if p else None)
    if not p:
        law["diffusion_note"] = "fewer than two fluid velocities with D"
    return [law] if kids else []


def rows_beta(data):
    out = []
    for key, laws_key, label in (("fit", "power_laws", "c free"), ("fit_c1", "power_laws_c1", "c fixed at 1")):
        laws = data.get(laws_key)
        if laws is None:
            laws = fallback_laws(data, key)
        claim = "τ ∝ V^−β with β = 1.17 ± 0.04 (Eq. 2, Fig. 4, τ₀ = 0.03 s); fits with %s" % label
        if not laws:
            out.append(missing_row(claim, data.get("power_laws_note") or "no child is done"))
            continue
        for law in laws:
            held = law.get("axes_held") or {}
            cl = claim + ("" if not held else " [held: %s]" % json.dumps(held, ensure_ascii=False))
            kids = law_children(data, law)
            st = Status()
            for c in kids:
                for p in fit_problems(c.get(key), c.get("taps")):
                    st.no("%s: %s" % (vlabel(c), p))
            tau_law = law.get("tau")
            if not isinstance(tau_law, dict):
                why = law.get("tau_note") or "no law"
                st.no(why)
                value = "%s (%s)" % (DASH, why)
            else:
                b, be = num(dig(tau_law, "beta", "value")), num(dig(tau_law, "beta", "error"))
                npts = dig(tau_law, "points")
                dev = sigmas_apart(b, be, *PAPER_BETA)
                value = "β = %s from %s velocities (%s)%s" % (
                    pm(b, be), npts, ", ".join("%s: τ = %s" % (vlabel(c), pm(*fit_param(c.get(key), "tau")))
                                               for c in sorted(kids, key=lambda c: c.get("V") or 0)),
                    "; %.1fσ from 1.17" % dev if dev is not None else "")
                if be is None or be > BETA_ERR_MAX:
                    st.no("β's error %s > %s" % (sig(be, 2), BETA_ERR_MAX))
                if npts == 2:
                    value += "; two points: no test of the power law itself"
            t0s = sorted(set(sig(c.get("tau0"), 3) for c in kids))
            if t0s and t0s != ["0.03"]:
                value += "; τ₀ = %s s (the paper: 0.03 s, and the same law for other τ₀)" % ", ".join(t0s)
            if st.reasons:
                for c in kids:
                    if c.get("status") == "done" and fit_problems(c.get(key), c.get("taps")):
                        st.need(taps_needed_text(c))
                if len(kids) < 3:
                    st.need("≥ 3 velocities (the paper spans 0.1–2 cm/s)")
            out.append(row(cl, value, st.text(), {"law": law, "fit": key}))
    return out


def d_problems(c):
    """Why D of this child is not the paper's stationary D."""
    probs, needs = [], []
    d = c.get("diffusion")
    if not isinstance(d, dict) or num(d.get("D")) is None:
        probs.append("%s: no D (%s)" % (vlabel(c), c.get("diffusion_note") or c.get("obs_errors", {}).get("msd")
                                         or "job not done"))
        return probs, needs
    D = num(d.get("D"))
    e = num(d.get("realization_standard_error")) or num(d.get("standard_error"))
    if e is None or D <= 0 or e / D > D_REL_ERR_MAX:
        probs.append("%s: D = %s, relative error > %d%%" % (vlabel(c), pm(D, e), 100 * D_REL_ERR_MAX))
    t_w = num(d.get("t_w"))
    tau, how, good = tau_estimate(c)
    if t_w is not None and tau is not None:
        if not good:
            probs.append("%s: τ unresolved, so whether t_w = %d is stationary (t_w ≈ 3τ) is unknown" % (
                vlabel(c), t_w))
        elif t_w < 3 * tau:
            probs.append("%s: t_w = %d < 3τ ≈ %d: not stationary" % (vlabel(c), t_w, 3 * tau))
        if not good or t_w < 3 * tau:
            needs.append("t_w ≈ 3τ ≈ %d and ≥ 50 lags after it (≈ %d taps) at %s (τ ≈ %s from %s)" % (
                math.ceil(3 * tau), math.ceil(3 * tau) + 50, vlabel(c), sig(tau), how))
    return probs, needs


def rows_diffusion(data):
    out = []
    laws = data.get("power_laws")
    if laws is None:
        laws = fallback_laws(data, "fit")
    claim = "D ∝ V^β with the same β as τ (Fig. 5 right; D from ⟨r²⟩ = 6Dt after t_w ≈ 3τ)"
    if not laws:
        return [missing_row(claim, data.get("power_laws_note") or "no child is done")]
    for law in laws:
        kids = sorted(law_children(data, law), key=lambda c: c.get("V") or 0)
        st = Status()
        for c in kids:
            probs, needs = d_problems(c)
            for p in probs:
                st.no(p)
            for n in needs:
                st.need(n)
        dl = law.get("diffusion")
        per = ", ".join("%s: D = %s d²/tap (t_w = %s, %s lags)" % (
            vlabel(c), pm(num(dig(c, "diffusion", "D")),
                          num(dig(c, "diffusion", "realization_standard_error"))
                          or num(dig(c, "diffusion", "standard_error"))),
            sig(dig(c, "diffusion", "t_w")), dig(c, "obs", "msd", "lags") if dig(c, "obs", "msd") else DASH)
            for c in kids)
        if not isinstance(dl, dict):
            why = law.get("diffusion_note") or "no law"
            st.no(why)
            value = "%s (%s); %s" % (DASH, why, per)
        else:
            b, be = num(dig(dl, "beta", "value")), num(dig(dl, "beta", "error"))
            bt, bte = num(dig(law, "tau", "beta", "value")), num(dig(law, "tau", "beta", "error"))
            dev_tau = sigmas_apart(b, be, bt, bte)
            dev_paper = sigmas_apart(b, be, *PAPER_BETA)
            value = "β_D = %s (%s velocities); β_τ = %s%s%s; %s" % (
                pm(b, be), dig(dl, "points"), pm(bt, bte),
                "; β_D − β_τ = %.1fσ" % dev_tau if dev_tau is not None else "",
                "; %.1fσ from 1.17" % dev_paper if dev_paper is not None else "", per)
            if be is None or be > BETA_ERR_MAX:
                st.no("β_D's error %s > %s" % (sig(be, 2), BETA_ERR_MAX))
        out.append(row(claim, value, st.text(), {"law": law}))
    return out


def rows_tau_d(data):
    out = []
    laws = data.get("power_laws")
    if laws is None:
        laws = fallback_laws(data, "fit")
    claim = "τ ∝ 1/D: τ·D the same at every V (Fig. 5 inset)"
    if not laws:
        return [missing_row(claim, "no child is done")]
    for law in laws:
        kids = sorted(law_children(data, law), key=lambda c: c.get("V") or 0)
        st = Status()
        xs, es = [], []
        for c in kids:
            for p in fit_problems(c.get("fit"), c.get("taps")):
                st.no("%s: %s" % (vlabel(c), p))
            probs, needs = d_problems(c)
            for p in probs:
                st.no(p)
            for n in needs:
                st.need(n)
            td = c.get("tau_times_D")
            v, e = num(dig(td, "value")), num(dig(td, "error"))
            if v is None:
                st.no("%s: no τ·D" % vlabel(c))
            else:
                xs.append(v)
                es.append(e)
                if e is None or e > D_REL_ERR_MAX * abs(v):
                    st.no("%s: τ·D's relative error > %d%%" % (vlabel(c), 100 * D_REL_ERR_MAX))
        per = ", ".join("%s: %s" % (vlabel(c), pm(num(dig(c, "tau_times_D", "value")),
                                                  num(dig(c, "tau_times_D", "error")))) for c in kids)
        good = [(x, e) for x, e in zip(xs, es) if e and e > 0]
        chi = ""
        if len(good) >= 2:
            w = [1 / (e * e) for _, e in good]
            m = sum(wi * x for wi, (x, _) in zip(w, good)) / sum(w)
            chi2 = sum(wi * (x - m) ** 2 for wi, (x, _) in zip(w, good))
            chi = "; weighted mean %s d², χ²/dof = %s against a constant" % (
                pm(m, math.sqrt(1 / sum(w))), sig(chi2 / (len(good) - 1), 2))
        if len(xs) < 2:
            st.no("fewer than two velocities with τ·D")
        spread_ = num(dig(law, "tau_times_D", "relative_spread"))
        value = "τ·D [d²] per V: %s%s%s" % (per or DASH, chi,
                                           "; relative spread %s" % sig(spread_, 2) if spread_ is not None else "")
        out.append(row(claim, value, st.text(), {"law_tau_times_D": law.get("tau_times_D")}))
    return out


def row_phi_inf(data):
    claim = "Φ∞ decreases as V increases (Fig. 3; \"when the tapping intensity decreases the system compactifies more\")"
    kids = sorted(done_children(data), key=lambda c: c.get("V") or 0)
    if not kids:
        return missing_row(claim, "no child is done")
    st = Status()
    xs, ys, es, parts, last = [], [], [], [], []
    for c in kids:
        v, e = fit_param(c.get("fit"), "phi_inf")
        probs = fit_problems(c.get("fit"), c.get("taps"))
        for p in probs:
            st.no("%s: %s" % (vlabel(c), p))
        if probs:
            st.need(taps_needed_text(c))
        parts.append("%s: Φ∞ = %s" % (vlabel(c), pm(v, e)))
        if v is not None and e is not None and c.get("V"):
            xs.append(math.log(c["V"])); ys.append(v); es.append(e)
        lp = c["phi"].get(c.get("last_tap"), {}) if c.get("last_tap") is not None else {}
        last.append("%s: %s" % (vlabel(c), pm(lp.get("phi"), lp.get("se"))))
    b, be = weighted_line(xs, ys, es)
    if b is None:
        st.no("fewer than two velocities with Φ∞ and its error")
        trend = "%s (no trend: fewer than two Φ∞ with errors)" % DASH
    else:
        z = abs(b) / be if be else None
        trend = "dΦ∞/d ln V = %s (%s%s)" % (pm(b, be), "decreasing" if b < 0 else "increasing",
                                           ", %.1fσ" % z if z is not None else "")
        if z is None or z < 2:
            st.no("the trend is not significant (< 2σ)")
    value = "%s; %s (fits with c free); Φ at the last tap (not Φ∞ unless taps ≥ 3τ): %s" % (
        trend, "; ".join(parts), "; ".join(last))
    return row(claim, value, st.text(), {"slope_dphi_inf_dlnV": b, "error": be})


def late_text(taps):
    if not taps:
        return "no taps"
    return "tap %d" % taps[0] if len(taps) == 1 else "%d taps %d–%d" % (len(taps), taps[0], taps[-1])


def rows_alpha2(data, ref):
    out = []
    for comp, paper, tol in (("h", PAPER_ALPHA2_H, ALPHA2_H_ERR_MAX), ("z", PAPER_ALPHA2_Z, ALPHA2_Z_ERR_MAX)):
        claim = ("single-tap excess kurtosis α₂%s = %.1f ± %.1f, mean over taps (Sec. V.B; "
                 "α₂ = ⟨δ⁴⟩/(3⟨δ²⟩²) − 1, PHYSICS.md fixes the paper's inverted formula)") % (
                     "ʰ" if comp == "h" else "ᶻ", paper[0], paper[1])
        if ref is None:
            out.append(missing_row(claim, "no child"))
            continue
        disp = dig(ref, "obs", "displacements") or {}
        if not disp:
            out.append(missing_row(claim, "%s (job %s)" % (ref["obs_errors"].get("displacements", "no results"),
                                                         ref.get("job"))))
            continue
        st = Status()
        check_paper_conditions(st, ref)
        taps = sorted(disp)
        per_tap = [disp[t]["alpha2_%s_realization_mean" % comp] for t in taps]
        m, se, n = mean_se(per_tap)
        lt = taps[-1]
        last = disp[lt]
        value = ("%s: mean over %s of the per-tap realization means, ± s.e. over the taps; "
                 "tap %d alone: %s (± s.e. over %s realizations), pooled sample %s; %s") % (
            pm(m, se), late_text(taps), lt, pm(last["alpha2_%s_realization_mean" % comp],
                                               last["alpha2_%s_realization_se" % comp]),
            sig(last.get("realizations")), sig(last["alpha2_%s_pooled" % comp]), where(ref))
        dev = sigmas_apart(m, se, *paper)
        if dev is not None:
            value += "; %.1fσ from %.1f" % (dev, paper[0])
        if m is None:
            st.no("α₂ undefined at every tap")
        elif se is None or se > tol:
            st.no("error %s > %s" % (sig(se, 2), tol))
            st.need("more taps in the late range or more realizations")
        bulk, reals = num(last.get("bulk_grains")), num(last.get("realizations"))
        if bulk and reals and bulk / reals < 100:
            st.no("only %d bulk grains per realization: a sample's α₂ is biased low and bounded by its size" %
                  (bulk / reals))
            st.need("≥ 100 bulk grains per realization (the paper: N = 1600)")
        out.append(row(claim, value, st.text(), {"job": ref.get("job"), "taps": taps, "per_tap": per_tap,
                                                  "mean": m, "se": se}))
    return out


def cos_stats(disp, taps):
    """P(cos α) summed over the taps: mode, mean ± s.e. (bin centres), fractions near ±1."""
    counts, edges = None, None
    for t in taps:
        h = disp[t].get("p_cos_alpha") or {}
        if disp[t].get("cos_alpha_available") is False:
            continue
        e, c = numbers(h.get("edges")), numbers(h.get("counts"))
        if e is None or c is None or len(e) != len(c) + 1:
            continue
        if counts is None:
            counts, edges = [0] * len(c), e
        if e != edges:
            continue
        counts = [a + (num(b) or 0) for a, b in zip(counts, c)]
    if not counts or sum(counts) == 0:
        return None
    centres = [(edges[k] + edges[k + 1]) / 2 for k in range(len(counts))]
    n = sum(counts)
    mean = sum(x * w for x, w in zip(centres, counts)) / n
    var = sum(w * (x - mean) ** 2 for x, w in zip(centres, counts)) / max(n - 1, 1)
    mode = centres[max(range(len(counts)), key=lambda k: counts[k])]
    hi = sum(w for x, w in zip(centres, counts) if x > 0.5) / n
    lo = sum(w for x, w in zip(centres, counts) if x < -0.5) / n
    return {"samples": n, "mean": mean, "se": math.sqrt(var / n), "mode": mode,
            "fraction_above_0.5": hi, "fraction_below_-0.5": lo,
            "fraction_se": math.sqrt(max(hi * (1 - hi), 1e-12) / n)}


def rows_cos(data, ref):
    claim = "P(cos α) of consecutive displacements strongly peaked near +1 (Fig. 11)"
    out = []
    if ref is None or not dig(ref, "obs", "displacements"):
        why = ref["obs_errors"].get("displacements", "no results") if ref else "no child"
        return [missing_row(claim, why)]
    st = Status()
    check_paper_conditions(st, ref)
    disp = ref["obs"]["displacements"]
    taps = sorted(disp)
    s = cos_stats(disp, taps)
    if s is None:
        st.no("no cos α in the stored taps (cos_alpha_available false, or every displacement zero)")
        value = "%s (no cos α samples in %s)" % (DASH, late_text(taps))
    else:
        value = ("mode at cos α = %s, ⟨cos α⟩ = %s, P(cos α > 0.5) = %s, P(cos α < −0.5) = %s; "
                 "%d pairs of consecutive displacements, bulk grains of %s pooled over realizations; %s") % (
            sig(s["mode"], 3), pm(s["mean"], s["se"]), pm(s["fraction_above_0.5"], s["fraction_se"]),
            sig(s["fraction_below_-0.5"], 2), s["samples"], late_text(taps), where(ref))
        if s["samples"] < MIN_HIST_SAMPLES:
            st.no("only %d samples (< %d)" % (s["samples"], MIN_HIST_SAMPLES))
            st.need("more bulk grains or more taps")
    out.append(row(claim, value, st.text(), {"job": ref.get("job"), "stats": s}))

    # "this tendency increases as the driving intensity decreases"
    claim2 = "the peak of P(cos α) near +1 grows as V decreases (Fig. 11 caption)"
    kids = sorted([c for c in done_children(data) if dig(c, "obs", "displacements")], key=lambda c: c["V"] or 0)
    st2 = Status()
    pts = []
    for c in kids:
        d = c["obs"]["displacements"]
        s = cos_stats(d, sorted(d))
        if s:
            pts.append((c, s))
            if s["samples"] < MIN_HIST_SAMPLES:
                st2.no("%s: only %d samples" % (vlabel(c), s["samples"]))
    if len(pts) < 2:
        st2.no("fewer than two velocities with cos α")
        out.append(row(claim2, "%s (fewer than two velocities with cos α)" % DASH, st2.text()))
        return out
    xs = [math.log(c["V"]) for c, _ in pts]
    b, be = weighted_line(xs, [s["mean"] for _, s in pts], [s["se"] for _, s in pts])
    value = "⟨cos α⟩ (late taps): %s; d⟨cos α⟩/d ln V = %s" % (
        ", ".join("%s: %s" % (vlabel(c), pm(s["mean"], s["se"])) for c, s in pts), pm(b, be))
    if b is None or be is None or abs(b) < 2 * be:
        st2.no("the trend is not significant (< 2σ)")
    out.append(row(claim2, value, st2.text(), {"points": [(c["V"], s) for c, s in pts], "slope": b}))
    return out


def row_xi(data, ref):
    claim = "ξ_p plateaus between 0.5 and 1.5 (p = 1, 2, 5, 10 %%; pairs closer than %.1f d) once compaction stops (Fig. 15)" % PAPER_XI_CUTOFF
    if ref is None or not dig(ref, "obs", "heterogeneity"):
        why = ref["obs_errors"].get("heterogeneity", "no results") if ref else "no child"
        return missing_row(claim, why)
    st = Status()
    check_paper_conditions(st, ref)
    het = ref["obs"]["heterogeneity"]
    taps = sorted(het)
    cutoff = het[taps[-1]].get("cutoff")
    if cutoff is None or abs(cutoff - PAPER_XI_CUTOFF) > 1e-9:
        st.no("cutoff %s d, the paper's 1.2 d" % sig(cutoff))
    reals = num(het[taps[-1]].get("realizations")) or 1
    parts, data_out, small = [], [], []
    for k, e in enumerate(het[taps[-1]].get("fractions") or []):
        vals = [dig(het[t], "fractions", k, "xi_realization_mean") for t in taps]
        m, se, n = mean_se(vals)
        n_p = num(e.get("n_p"))
        n_p_r = n_p / reals if n_p is not None else None
        parts.append("p = %s%%: ξ = %s, tap %d alone %s (n_p = %s per realization)" % (
            sig(100 * (e.get("p") or 0), 2), pm(m, se), taps[-1],
            pm(e.get("xi_realization_mean"), e.get("xi_realization_se")), sig(n_p_r, 3)))
        data_out.append({"p": e.get("p"), "mean": m, "se": se, "taps": n, "n_p_per_realization": n_p_r})
        if m is None:
            st.no("p = %s%%: ξ undefined" % sig(100 * (e.get("p") or 0), 2))
        elif se is None or se > XI_ERR_MAX:
            st.no("p = %s%%: error %s > %s" % (sig(100 * (e.get("p") or 0), 2), sig(se, 2), XI_ERR_MAX))
        if n_p_r is not None and n_p_r < XI_MIN_NP:
            small.append((e.get("p"), n_p_r, (num(e.get("n")) or 0) / reals))
    if small:
        st.no("n_p = %s grains per realization at p = %s (< %d)" % (
            ", ".join(sig(x[1], 3) for x in small), ", ".join("%s%%" % sig(100 * (x[0] or 0), 2) for x in small),
            XI_MIN_NP))
        p_min = min(x[0] for x in small if x[0]) if any(x[0] for x in small) else None
        if p_min:
            st.need("≥ %d bulk grains per realization for n_p ≥ %d at p = %s%% (now %d)" % (
                math.ceil(XI_MIN_NP / p_min), XI_MIN_NP, sig(100 * p_min, 2), small[0][2]))
    tau, how, good = tau_estimate(ref)
    if tau is not None and (not good or taps[0] < 3 * tau):
        st.no("the plateau is the stationary state: taps from %d on are %s" % (
            taps[0], "before 3τ ≈ %d" % (3 * tau) if good else "of unknown stationarity (τ unresolved)"))
        st.need(taps_needed_text(ref))
    value = "%s; ξ: mean over %s of the per-tap realization means ± s.e. over the taps (one tap: ± s.e. over " \
            "realizations); %s" % ("; ".join(parts), late_text(taps), where(ref))
    return row(claim, value, st.text(), {"job": ref.get("job"), "fractions": data_out})


def pdf_bins(hist, n_all):
    e, c = numbers(as_dict(hist).get("edges")), numbers(as_dict(hist).get("counts"))
    if e is None or c is None or len(e) != len(c) + 1 or not n_all or n_all <= 0:
        return None
    out = []
    for k, ck in enumerate(c):
        w = e[k + 1] - e[k]
        ck = num(ck) or 0
        out.append({"centre": (e[k] + e[k + 1]) / 2, "count": ck, "density": ck / (n_all * w),
                    "error": math.sqrt(max(ck, 1.0)) / (n_all * w)})
    return out


def chi2_same(a, b):
    """χ²/dof of two binned densities on the same bins (bins empty in both are skipped)."""
    chi2, n = 0.0, 0
    for x, y in zip(a, b):
        if x["count"] == 0 and y["count"] == 0:
            continue
        chi2 += (x["density"] - y["density"]) ** 2 / (x["error"] ** 2 + y["error"] ** 2)
        n += 1
    return (chi2 / n, n) if n else (None, 0)


def chi2_collapse(a, ma, sa, b, mb, sb):
    """χ²/dof of σ_v P(v) against (v − ⟨v⟩)/σ_v of b, with a interpolated at b's points."""
    xa = [((p["centre"] - ma) / sa, sa * p["density"], sa * p["error"], p["count"]) for p in a]
    chi2, n = 0.0, 0
    for p in b:
        x = (p["centre"] - mb) / sb
        y, ey = sb * p["density"], sb * p["error"]
        for j in range(len(xa) - 1):
            if xa[j][0] <= x <= xa[j + 1][0]:
                f = (x - xa[j][0]) / (xa[j + 1][0] - xa[j][0]) if xa[j + 1][0] > xa[j][0] else 0.0
                ya = xa[j][1] + f * (xa[j + 1][1] - xa[j][1])
                eya = math.sqrt((1 - f) * xa[j][2] ** 2 + f * xa[j + 1][2] ** 2)
                ca = xa[j][3] + xa[j + 1][3]
                if p["count"] == 0 and ca == 0:
                    break
                chi2 += (y - ya) ** 2 / (ey ** 2 + eya ** 2)
                n += 1
                break
    return (chi2 / n, n) if n else (None, 0)


def phi_at(c, t):
    r = c["phi"].get(t) or {}
    return r.get("phi"), r.get("se")


def rows_voronoi(data, ref):
    out = []
    claim = "P(v) collapses: σ_v P(v) against (v − ⟨v⟩)/σ_v is one curve at every Φ (Fig. 7b)"
    claim_k = ("k-Gamma shape k = (⟨v⟩ − v_min)²/σ_v² (the paper gives no value; PHYSICS.md cites Aste & "
               "Di Matteo: k ≈ 12 with v_min = 0.694 d³); the collapse implies the same k at every Φ")
    vor = dig(ref, "obs", "voronoi") if ref else None
    if not vor:
        why = ref["obs_errors"].get("voronoi", "no results") if ref else "no child"
        return [missing_row(claim, why), missing_row(claim_k, why)]
    taps = sorted(vor)
    ta, tb = taps[0], taps[-1]
    A, B = vor[ta], vor[tb]
    pa, pea = phi_at(ref, ta)
    pb, peb = phi_at(ref, tb)
    dphi = (pb - pa) if pa is not None and pb is not None else None

    st = Status()
    check_paper_conditions(st, ref)
    if ta == tb:
        st.no("Voronoi volumes at one tap only (%d)" % ta)
        value = "%s (one tap)" % DASH
        chi_c = chi_r = None
    else:
        na, nb = A.get("n"), B.get("n")
        ha, hb = pdf_bins(A["p_v"], na), pdf_bins(B["p_v"], nb)
        if not ha or not hb or not A.get("sigma") or not B.get("sigma"):
            st.no("P(v) or σ_v missing")
            value = "%s (P(v) or σ_v missing)" % DASH
            chi_c = chi_r = None
        else:
            chi_r, nr = chi2_same(ha, hb)
            chi_c, nc = chi2_collapse(ha, A["mean"], A["sigma"], hb, B["mean"], B["sigma"])
            outside = [((num(X["p_v"].get("above")) or 0) + (num(X["p_v"].get("below")) or 0)) / (X.get("n") or 1)
                       for X in (A, B)]
            value = ("taps %d → %d (Φ = %s → %s): ⟨v⟩ = %s → %s d³, σ_v = %s → %s d³; χ²/dof of the "
                     "collapsed curves %s (%d bins), of P(v) itself %s (%d bins); %d and %d cells, "
                     "%.0f%% and %.0f%% outside the histogram's range; %s") % (
                ta, tb, pm(pa, pea), pm(pb, peb), sig(A["mean"], 4), sig(B["mean"], 4), sig(A["sigma"], 3),
                sig(B["sigma"], 3), sig(chi_c, 3), nc, sig(chi_r, 3), nr, na or 0, nb or 0,
                100 * outside[0], 100 * outside[1], where(ref))
            if min(na or 0, nb or 0) < MIN_VORONOI_SAMPLES:
                st.no("%d and %d cells (< %d per tap)" % (na or 0, nb or 0, MIN_VORONOI_SAMPLES))
                st.need("more bulk grains or realizations")
            if max(outside) > 0.05:
                st.no("%.0f%% of the cells lie outside the histogram range" % (100 * max(outside)))
                st.need("a wider observe.voronoi.range")
            if chi_r is not None and chi_r < 2:
                st.no("P(v) itself hardly changes between the taps (χ²/dof %s), so the collapse is not tested" %
                      sig(chi_r, 2))
            if dphi is None or abs(dphi) < MIN_PHI_CHANGE:
                st.no("Φ changes by %s between the taps (the paper: 0.576 → 0.616)" % sig(dphi, 2))
                st.need("the paper's compaction range: V = 0.2 cm/s and ≥ 300 taps")
    out.append(row(claim, value, st.text(), {"job": ref.get("job"), "taps": [ta, tb], "chi2_collapse": chi_c,
                                              "chi2_raw": chi_r, "dphi": dphi}))

    st = Status()
    check_paper_conditions(st, ref)
    ka, kb = A["k_realization"]["aste"], B["k_realization"]["aste"]
    value = ("tap %d: k = %s (v_min = 0.694 d³, realization mean ± s.e.), k = %s (v_min = the sample's "
             "smallest cell), k = %s (4/skewness²); tap %d: k = %s (v_min = 0.694 d³)") % (
        tb, pm(kb["mean"], kb["se"]), pm(B["k_realization"]["sample_min"]["mean"],
                                         B["k_realization"]["sample_min"]["se"]),
        pm(B["k_realization"]["moments"]["mean"], B["k_realization"]["moments"]["se"]),
        ta, pm(ka["mean"], ka["se"]))
    dev = sigmas_apart(ka["mean"], ka["se"], kb["mean"], kb["se"])
    if dev is not None and ta != tb:
        value += "; change %.1fσ" % dev
    value += "; ⟨v⟩ > 1.0 d³ means loose or surface cells" if (B.get("mean") or 0) > 1.0 else ""
    value += "; %s" % where(ref)
    if kb["mean"] is None:
        st.no("k undefined")
    elif kb["se"] is None or kb["se"] > 0.2 * abs(kb["mean"]):
        st.no("k's error %s > 20%%" % sig(kb["se"], 2))
        st.need("more realizations")
    if min(A.get("n") or 0, B.get("n") or 0) < MIN_VORONOI_SAMPLES:
        st.no("fewer than %d cells per tap" % MIN_VORONOI_SAMPLES)
    out.append(row(claim_k, value, st.text(), {"job": ref.get("job"), "k_first": ka, "k_last": kb}))
    return out


def row_forces(data, ref):
    claim = "P(f/⟨f⟩) does not depend on Φ (Φ = 0.576–0.616, contacts at 8 < z < 10 cm; Fig. 8)"
    frc = dig(ref, "obs", "forces") if ref else None
    if not frc:
        return missing_row(claim, ref["obs_errors"].get("forces", "no results") if ref else "no child")
    taps = sorted(frc)
    ta, tb = taps[0], taps[-1]
    A, B = frc[ta], frc[tb]
    st = Status()
    check_paper_conditions(st, ref)
    pa, pea = phi_at(ref, ta)
    pb, peb = phi_at(ref, tb)
    dphi = (pb - pa) if pa is not None and pb is not None else None
    if ta == tb:
        st.no("forces at one tap only")
        return row(claim, "%s (one tap: %d)" % (DASH, ta), st.text())

    def n_all(X):
        h = X["p_f"]
        return (num(h.get("samples")) or 0) + (num(h.get("above")) or 0) + (num(h.get("below")) or 0)
    ha, hb = pdf_bins(A["p_f"], n_all(A)), pdf_bins(B["p_f"], n_all(B))
    if not ha or not hb:
        st.no("P(f) missing")
        return row(claim, "%s (P(f) missing)" % DASH, st.text())
    chi, nbins = chi2_same(ha, hb)
    slab = A.get("slab_parameter")
    value = ("taps %d → %d (Φ = %s → %s): χ²/dof between the two P(f/⟨f⟩) %s (%d bins); %d and %d "
             "contact forces; ⟨f⟩ = %s → %s m g; slab %s; %s") % (
        ta, tb, pm(pa, pea), pm(pb, peb), sig(chi, 3), nbins, n_all(A), n_all(B), sig(A.get("mean_force"), 3),
        sig(B.get("mean_force"), 3), json.dumps(slab) if slab is not None else DASH, where(ref))
    if min(n_all(A), n_all(B)) < MIN_FORCE_SAMPLES:
        st.no("%d and %d forces (< %d per tap)" % (n_all(A), n_all(B), MIN_FORCE_SAMPLES))
        st.need("more grains or realizations (or a thicker slab)")
    if dphi is None or abs(dphi) < MIN_PHI_CHANGE or (pea and peb and abs(dphi) < 2 * math.hypot(pea, peb)):
        st.no("Φ changes by only %s between the taps, so the independence from Φ is not tested" % sig(dphi, 2))
        st.need("the paper's range Φ = 0.576 → 0.616 (V = 0.2 cm/s, ≥ 300 taps)")
    if chi is not None and chi > 3:
        value += "; the distributions differ"
    return row(claim, value, st.text(), {"job": ref.get("job"), "taps": [ta, tb], "chi2": chi, "dphi": dphi})


def row_slope(data, ref):
    claim = "⟨|Δ|⟩ rises about linearly with the free volume V_F = v − πd³/6, slope ∂Δ/∂v ≈ 0.01/0.2 = 0.05 cm⁻² (Fig. 16)"
    cor = dig(ref, "obs", "correlations") if ref else None
    if not cor:
        return missing_row(claim, ref["obs_errors"].get("correlations", "no results") if ref else "no child")
    st = Status()
    check_paper_conditions(st, ref)
    taps = sorted(cor)
    d = ref.get("diameter") or 1.0
    to_cm = 1.0 / (d * d)  # slope [d / d³] → [cm / cm³]
    merged = merge_comoments([dig(cor[t], "displacement_vs_free_volume", "comoments") for t in taps])
    b, be = ols_slope(merged)
    last = cor[taps[-1]]["displacement_vs_free_volume"]
    bl, bel = last.get("slope_realization_mean"), last.get("slope_realization_se")
    per_tap = [cor[t]["displacement_vs_free_volume"].get("slope_pooled") for t in taps]
    m, se, _ = mean_se(per_tap)
    value = ("%s cm⁻² (least squares over the bulk grains of %s pooled, ± its standard error); per-tap "
             "slopes %s (mean ± s.e. over taps); tap %d: %s (realization mean ± s.e.); %s") % (
        pm(b * to_cm if b is not None else None, be * to_cm if be is not None else None), late_text(taps),
        pm(m * to_cm if m is not None else None, se * to_cm if se is not None else None), taps[-1],
        pm(bl * to_cm if bl is not None else None, bel * to_cm if bel is not None else None), where(ref))
    if b is None:
        st.no("no slope (too few grains)")
    else:
        dev = sigmas_apart(b * to_cm, be * to_cm if be else None, PAPER_SLOPE)
        if dev is not None:
            value += "; %.1fσ from 0.05" % dev
        if be is None or be * to_cm > SLOPE_ERR_MAX:
            st.no("error %s cm⁻² > %s" % (sig(be * to_cm if be else None, 2), SLOPE_ERR_MAX))
            st.need("more bulk grains or taps")
    return row(claim, value, st.text(), {"job": ref.get("job"), "taps": taps, "slope": b, "se": be,
                                          "units": "d/d^3 (×1/d² for cm⁻²)"})


def row_gr(data, ref):
    claim = "g(r): peaks at √3 d and 2 d grow a little as Φ rises 0.576 → 0.616 (Fig. 6)"
    gr = dig(ref, "obs", "gr") if ref else None
    if not gr:
        return missing_row(claim, ref["obs_errors"].get("gr", "no results") if ref else "no child")
    st = Status()
    check_paper_conditions(st, ref)
    taps = sorted(gr)
    ta, tb = taps[0], taps[-1]

    def at(G, r0):
        e = numbers(G.get("edges")) or []
        pairs, ideal = as_list(G.get("pairs")), as_list(G.get("ideal"))
        for k in range(len(e) - 1):
            if e[k] <= r0 < e[k + 1] and k < len(pairs) and k < len(ideal):
                p, i = num(pairs[k]), num(ideal[k])
                if p is None or not i:
                    return None, None
                return p / i, math.sqrt(max(p, 1.0)) / i
        return None, None
    parts, worst = [], 0.0
    for r0, lab in ((SQRT3, "√3 d"), (2.0, "2 d")):
        ga, ea = at(gr[ta], r0)
        gb, eb = at(gr[tb], r0)
        if ga is None or gb is None:
            st.no("g(r) does not reach %s (r_max too small or empty bins)" % lab)
            st.need("r_max ≥ 2.1 d (box side ≥ 4.2 d)")
            parts.append("g(%s): %s" % (lab, DASH))
            continue
        worst = max(worst, ea, eb)
        dev = sigmas_apart(gb, eb, ga, ea)
        parts.append("g(%s) = %s → %s%s" % (lab, pm(ga, ea), pm(gb, eb), " (%.1fσ)" % dev if dev is not None else ""))
    pa, _ = phi_at(ref, ta)
    pb, _ = phi_at(ref, tb)
    if ta == tb:
        st.no("g(r) at one tap only")
    if worst > 0.05:
        st.no("the bins' counting errors reach %s (> 0.05, the size of the paper's increments)" % sig(worst, 2))
        st.need("more bulk grains or realizations")
    if pa is not None and pb is not None and abs(pb - pa) < MIN_PHI_CHANGE:
        st.no("Φ changes by only %s between taps %d and %d" % (sig(pb - pa, 2), ta, tb))
    value = "taps %d → %d (Φ = %s → %s): %s (errors: pair counts); %s" % (
        ta, tb, sig(pa, 4), sig(pb, 4), "; ".join(parts), where(ref))
    return row(claim, value, st.text(), {"job": ref.get("job"), "taps": [ta, tb]})


def row_kurtosis_decay(data, ref):
    claim = "α₂ of the total displacement r(n) − r(n₀) (n₀ = 100) decays monotonically to 0 (Fig. 13)"
    msd = dig(ref, "obs", "msd") if ref else None
    if not msd:
        return missing_row(claim, ref["obs_errors"].get("msd", "no results") if ref else "no child")
    st = Status()
    check_paper_conditions(st, ref)
    parts = []
    per = msd.get("per_realization") or []
    for comp in ("h", "z"):
        lab = "ʰ" if comp == "h" else "ᶻ"
        pooled = [x for x in msd.get("alpha2_" + comp) or [] if x is not None]
        series = [r.get("alpha2_" + comp) or [] for r in per]
        lags = min((len(x) for x in series), default=0)
        a, e = [], []
        for k in range(lags):
            m, se, _ = mean_se([x[k] for x in series])
            a.append(m)
            e.append(se)
        if not a or any(x is None for x in a):
            a, e, src = pooled, [None] * len(pooled), "the pooled sample"
        else:
            src = "mean over %d realizations" % len(series)
        if not a:
            parts.append("α₂%s: %s" % (lab, DASH))
            st.no("α₂%s undefined" % lab)
            continue
        rises = sum(1 for x, y in zip(a, a[1:]) if y > x)
        parts.append("α₂%s = %s at lag 1 → %s at lag %d (%s; %d rises in %d steps; pooled sample %s → %s)" % (
            lab, pm(a[0], e[0]), pm(a[-1], e[-1]), len(a), src, rises, max(len(a) - 1, 0),
            sig(pooled[0] if pooled else None), sig(pooled[-1] if pooled else None)))
    t_w = msd.get("t_w")
    if msd.get("lags", 0) < 20:
        st.no("only %d lags after n₀ = t_w = %s" % (msd.get("lags", 0), sig(t_w)))
        st.need("≥ 20 lags (the paper follows ~200 taps after n₀ = 100)")
    if t_w is not None and abs(t_w - 100) > 0.5:
        parts.append("n₀ = t_w = %s (the paper's 100)" % sig(t_w))
    bulk = msd.get("bulk_grains") or 0
    if bulk < 200:
        st.no("only %d bulk grains (pooled): α₂ of the sample is noisy and biased" % bulk)
        st.need("≥ 200 bulk grains")
    value = "%s; %d bulk grains at t_w (GET …/observables/msd[?realization=R]); %s" % ("; ".join(parts), bulk, where(ref))
    return row(claim, value, st.text(), {"job": ref.get("job"), "msd": msd})


def row_cage(data, ref):
    claim = "cage size ≈ 0.05 d in a 300-tap trajectory (Fig. 10, V = 0.2 cm/s)"
    tr = dig(ref, "obs", "trajectories") if ref else None
    if not tr:
        return missing_row(claim, ref["obs_errors"].get("trajectories", "no results") if ref else "no child")
    st = Status()
    check_paper_conditions(st, ref)
    m, se, n = mean_se(tr.get("cage_sizes") or [])
    value = "rms distance from the mean position %s d over %d grains, taps %s–%s; %s" % (
        pm(m, se), n, tr.get("first_tap"), tr.get("last_tap"), where(ref))
    if n == 0:
        st.no("no grain followed")
    if (ref.get("taps") or 0) < 300:
        st.no("a %s-tap trajectory (the paper: 300)" % ref.get("taps"))
        st.need("300 taps")
    return row(claim, value, st.text(), {"job": ref.get("job"), "cage": m, "se": se})


def build_rows(data):
    ref = reference_child(data)
    builders = [
        lambda: rows_phi(data, ref),
        lambda: rows_fit_per_v(data),
        lambda: [row_tau_at_ref(data, ref)],
        lambda: rows_beta(data),
        lambda: rows_diffusion(data),
        lambda: rows_tau_d(data),
        lambda: [row_phi_inf(data)],
        lambda: rows_alpha2(data, ref),
        lambda: rows_cos(data, ref),
        lambda: [row_xi(data, ref)],
        lambda: rows_voronoi(data, ref),
        lambda: [row_forces(data, ref)],
        lambda: [row_slope(data, ref)],
        lambda: [row_gr(data, ref)],
        lambda: [row_kurtosis_decay(data, ref)],
        lambda: [row_cage(data, ref)],
    ]
    names = ["Φ(n)", "stretched exponential", "τ at 0.2 cm/s", "β", "D", "τ·D", "Φ∞(V)", "α₂", "cos α",
             "ξ_p", "Voronoi", "P(f)", "⟨|Δ|⟩(V_F)", "g(r)", "α₂ since n₀", "cage"]
    rows = []
    for name, b in zip(names, builders):
        try:
            rows.extend(b())
        except Exception as e:  # never stop the table for one claim
            rows.append(missing_row(name, "the script could not evaluate this claim: %s: %s" %
                                    (type(e).__name__, e)))
    return rows, ref


# ---------------------------------------------------------------------------------------------
# Output

def cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def print_table(data, rows, ref, out=None):
    out = out or sys.stdout
    kids = data.get("children") or []
    out.write("# taplab sweep %s against Pica Ciamarra, Nicodemi & Coniglio, PRE 73 (2006)\n\n" % data.get("sweep"))
    out.write("Server %s; sweep status %s; children: %s.\n" % (
        data.get("server"), data.get("sweep_status"),
        ", ".join("job %s (%s, %s)" % (c.get("job"), vlabel(c), c.get("status")) for c in kids) or DASH))
    if ref is not None:
        out.write("Claims the paper makes at V = 0.2 cm/s are read from job %s (%s), the child nearest that V.\n" % (
            ref.get("job"), vlabel(ref)))
    out.write("The paper: %d grains, L = 10 cm, %d realizations, up to 300 taps, τ₀ = 0.03 s.\n" % (
        PAPER_N, PAPER_REALIZATIONS))
    if not data.get("summary_available"):
        out.write("GET /v1/sweeps/%s/summary was not available: fits from /v1/jobs/{id}/fit, power laws computed "
                  "here.\n" % data.get("sweep"))
    for e in data.get("errors") or []:
        out.write("Note: %s\n" % e)
    out.write("\n| claim (paper) | taplab (reduced run) | status |\n|---|---|---|\n")
    for r in rows:
        out.write("| %s | %s | %s |\n" % (cell(r["claim"]), cell(r["taplab"]), cell(r["status"])))


def finite(obj):
    """The document with every NaN / infinity replaced by None (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", required=True, help="the daemon's URL, e.g. http://127.0.0.1:8123")
    ap.add_argument("--sweep", required=True, help="the sweep id")
    ap.add_argument("--json", metavar="OUT.json", help="also write every collected number here")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per request (default 300)")
    ap.add_argument("--max-taps", type=int, default=MAX_TAPS_FETCHED,
                    help="at most this many taps fetched per observable and child (default %d)" % MAX_TAPS_FETCHED)
    args = ap.parse_args(argv)

    client = Client(args.server, args.timeout)
    try:
        data = collect(client, args.sweep, max(2, args.max_taps))
    except Exception as e:  # the last line of defence: say what went wrong instead of a traceback
        data = {"server": client.base, "sweep": args.sweep, "errors": [],
                "fatal": "the answers could not be read: %s: %s" % (type(e).__name__, e)}
    code = 0
    if data.get("fatal"):
        sys.stdout.write("# taplab sweep %s: nothing to tabulate\n\n%s (%s)\n" % (
            args.sweep, DASH, data["fatal"]))
        rows, ref = [], None
        code = 2
    else:
        rows, ref = build_rows(data)
        print_table(data, rows, ref)
    if args.json:
        doc = {"server": args.server, "sweep": args.sweep, "reference_job": ref.get("job") if ref else None,
               "paper": {"V": PAPER_V, "tau0": PAPER_TAU0, "N": PAPER_N, "phi": PAPER_PHI, "beta": PAPER_BETA,
                         "alpha2_h": PAPER_ALPHA2_H, "alpha2_z": PAPER_ALPHA2_Z, "xi_plateau": PAPER_XI_PLATEAU,
                         "slope_cm-2": PAPER_SLOPE},
               "rows": rows, "collected": data, "requests": client.log}
        try:
            with open(args.json, "w", encoding="utf-8") as f:
                json.dump(finite(doc), f, indent=1, ensure_ascii=False, default=str, allow_nan=False)
        except (OSError, ValueError) as e:
            sys.stderr.write("could not write %s: %s\n" % (args.json, e))
            code = code or 1
    return code


if __name__ == "__main__":
    sys.exit(main())
