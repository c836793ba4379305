#!/usr/bin/env python3
"""Build data/mobility_map.csv, the mobility map f(scene, law, ā, α, β, Ca_s), from the sweeps
of Tables 5.1 and 5.3 and their error-bar subsets (docs/mobility.md).

    scripts/mobility_map.py [--root DIR] [--out data/mobility_map.csv]

Inputs (each DIR/sweep.csv as `capflow sweep` writes it; a missing error sweep leaves the
estimates empty):
    data/sweeps/table_5_1, data/sweeps/table_5_3    the map's points
    data/sweeps/errors_5_1, data/sweeps/errors_5_3  the same points one level finer

Columns: scene, law, radius_ratio, preinflation, beta, ca_s, status (ok | sealed | failed | pending
| excluded), f, f_error, dp_mean_passage_ratio, h_min_over_hs, diagnosis.

The points the sweep file excludes (sweeps/table_5_1.toml: ā = 2.33 at β = 0.43, a capsule
wider than the channel) are rows too, status `excluded`, with the geometric reason: the grid
is the tables' whole product and nothing is silently missing.

The error estimate. A point of a table at mesh size h and its finer rerun at h/r (r = 1.5 for
the channel, 2 for the capillary; tolerance halved) give, with the order p of f observed in
the scene's resolution study (docs/performance.md: channel 0.98, capillary 1.55), the table
point's error
    e = |f_h − f_{h/r}| · r^p / (r^p − 1)
(Richardson: f_h = f* + C h^p). Each pair's relative error e/f_h is carried to the points of
the same scene and law: a point takes the pairs nearest to it in ln Ca_s (the error grows
most with the stiffness), of those the ones of its ā (of the two pair ā around it where it has
none), and the largest of their relative errors, times its own f. The points with a pair of
their own use it.

A failed point whose peak had clearly passed is kept, status ok, with f = ΔPc/ΔPmax over its
steps before the blow-up (20 steps before the first jump of ΔP/ΔPc by more than 0.1 in a
step or below 1/2, or before the failure) when ΔP/ΔPc at that cut is at least 10% below the peak, and no passage mean; its diagnosis says so. Every other
failure stays in the map as `failed` or `sealed` with its reason, without f; points not run yet
are `pending`. A finished point whose largest ΔP/ΔPc is such a jump after its peak had passed
(the coarse capillary's re-expanding capsule meeting the diverging wall near t_end) takes f
from before the jump, with a note; so does one whose largest ΔP/ΔPc lies in a burst of such
jumps or of changes faster than RATE a second (a stiff membrane at its stability limit: ΔP
swings between −10 and 10 ΔPc within a millisecond), taking f over the steps outside the bursts
(MARGIN steps either side of such a change).
"""
import argparse
import csv
import itertools
import json
import math
import os
import re
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADER = ["scene", "law", "radius_ratio", "preinflation", "beta", "ca_s", "status", "f", "f_error",
          "dp_mean_passage_ratio", "h_min_over_hs", "diagnosis"]
AXES = ["radius_ratio", "preinflation", "beta", "ca_s", "law"]
# a failed run's f counts when ΔP/ΔPc, MARGIN steps before the failure, is FALL below its peak
MARGIN = 20
FALL = 0.1
JUMP = 0.1
# ... or by faster than RATE per second: the capsule changes ΔP/ΔPc by ~10 a second at most
# (a stiff capsule entering the throat); a burst changes it by 1e3-1e4 a second
RATE = 1000.0
# (scene, table sweep, error sweep, refinement ratio r of the error sweep, order p of f in the
# scene's resolution study (docs/performance.md), the fixed values)
TABLES = [
    ("constricted_channel", "table_5_1", "errors_5_1", 1.5, 0.98, {"law": "hooke"}),
    ("constricted_capillary", "table_5_3", "errors_5_3", 2.0, 1.55, {"beta": "0.43"}),
]


def read_sweep(path, fixed):
    """The rows of DIR/sweep.csv keyed by (ā, α, β, Ca_s, law), axis names without the section."""
    rows = {}
    if not os.path.exists(path):
        return rows
    with open(path, newline="") as fh:
        for raw in csv.DictReader(fh):
            row = {k.split(".")[-1]: v for k, v in raw.items()}
            for k, v in fixed.items():
                row.setdefault(k, v)
            rows[key(row)] = row
    return rows


def key(row):
    return tuple(float(row[a]) if a != "law" else row[a] for a in AXES)


def number(text):
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def clean(text):
    return (text or "").replace(",", ";").replace("\n", " ").replace('"', "'")


def series_ratios(row, sweep_dir):
    """(t, ΔP/ΔPc) of a point's series.csv, [] without one."""
    path = os.path.join(sweep_dir, row.get("dir", ""), "series.csv")
    if not row.get("dir") or not os.path.exists(path):
        return []
    with open(path, newline="") as fh:
        pairs = [(number(r.get("t")), number(r.get("dp_over_dpc"))) for r in csv.DictReader(fh)]
    return [p for p in pairs if p[0] is not None and p[1] is not None]


def confirmed_seal(row, ratios):
    """capflow's sealed-throat diagnosis, checked as capflow makes it: ΔP/ΔPc rose
    smoothly (at most 5% a step) over the last 20 steps of `ratios` (the run's (t, ΔP/ΔPc)) and
    the film was not negative."""
    tail = [r for _, r in ratios][-20:]
    smooth = all(abs(b - a) <= 0.05 * max(abs(a), 1.0) for a, b in zip(tail, tail[1:]))
    film = re.search(r"film (-?[0-9.]+) radial elements", row.get("reason", ""))
    return smooth and film is not None and float(film.group(1)) >= 0.0


def failure_kind(reason):
    """A short diagnosis before a failure's own message: where the membrane left the fluid
    (across the symmetry axis, y < 0 in the half domain, or through the wall), a crossing, a
    diverged Newton solve or a spent budget."""
    at = re.search(r"at \((-?[0-9.e+-]+); (-?[0-9.e+-]+)\) m (left the fluid|crossed the symmetry)", reason)
    if at:
        x, y = float(at.group(1)), float(at.group(2))
        where = "across the symmetry axis" if y < 0.0 else "through the wall"
        return f"the membrane left the fluid {where} at x = {x * 1e3:.2f} mm: "
    for key, kind in (("crosses itself", "the membrane crossed itself: "), ("Newton did not converge", "the fluid solve diverged: "),
                      ("budget exhausted", "a budget was spent: "),
                      ("element sizes in one step", "a membrane point jumped at the smallest Δt (the membrane forces blew up): ")):
        if key in reason:
            return kind
    return ""


def status(row, ratios):
    """ok, sealed, failed or pending, and the diagnosis (empty for ok); `ratios` is the run's
    (t, ΔP/ΔPc)."""
    f = number(row.get("mobility_f"))
    if row.get("status") == "done" and f is not None:
        return "ok", ""
    if row.get("status") in ("pending", "incomplete"):
        return "pending", "not run yet (the sweep resumes it)"
    reason = clean(row.get("reason") or row.get("status") or "not run")
    if not reason.startswith("sealed throat"):
        return "failed", failure_kind(reason) + reason
    if confirmed_seal(row, ratios):
        return "sealed", reason
    return "failed", "a blow-up; not a seal (ΔP/ΔPc jumped or the membrane went through the wall): " + reason


def jumps(ratios, rate=None):
    """The rows k (ascending) where ΔP/ΔPc changed by more than JUMP since row k − 1, or, with
    `rate`, faster than `rate` per second."""
    for k in range(1, len(ratios)):
        change = abs(ratios[k][1] - ratios[k - 1][1])
        if change > JUMP or (rate is not None and change > rate * max(ratios[k][0] - ratios[k - 1][0], 1e-300)):
            yield k


def before_jump(ratios):
    """The peak before a run's first jump of ΔP/ΔPc (by more than JUMP in one step, or to a
    value below 1/2; a smooth run moves it by a few 1e-3 a step and stays near or above 1):
    (peak, t_peak, t_cut, ratio at the cut, t_jump) over the rows up to MARGIN before the jump
    (a blow-up grows over a few steps) when ΔP/ΔPc at the cut is at least FALL below that
    peak (the peak had passed), else None; t_jump is None for a run without a jump."""
    low = (k for k in range(1, len(ratios)) if ratios[k][1] < 0.5)
    onset = min((k for k in (next(jumps(ratios), None), next(low, None)) if k is not None), default=None)
    window = ratios[:max(0, (len(ratios) if onset is None else onset) - MARGIN)]
    if not window:
        return None
    t_peak, peak = max(window, key=lambda p: p[1])
    t_cut, last = window[-1]
    if last > (1.0 - FALL) * peak:
        return None
    return peak, t_peak, t_cut, last, None if onset is None else ratios[onset][0]


def peak_passed(row, ratios):
    """A failed run whose ΔP/ΔPc peak had clearly passed before its blow-up: (f, note)."""
    b = before_jump(ratios)
    if b is None:
        return None
    peak, t_peak, t_cut, last, _ = b
    note = (f"the peak ΔP/ΔPc = {peak:.4g} at t = {t_peak:.4g} s had passed (ΔP/ΔPc {last:.4g} at t = {t_cut:.4g} s); "
            f"the run failed later: {clean(row.get('reason'))}")
    return 1.0 / peak, note


def late_jump(ratios, f):
    """A finished run whose largest ΔP/ΔPc is a jump after its real peak had passed (the
    re-expanding capsule meeting the diverging wall of the coarse capillary): (f from before
    the jump, note); None where the run has no jump or its peak was not passed before it."""
    b = before_jump(ratios)
    if b is None or b[4] is None or 1.0 / b[0] <= f * (1.0 + 1e-12):
        return None
    peak, t_peak, _, _, t_jump = b
    return 1.0 / peak, f"a jump of ΔP/ΔPc at t = {t_jump:.4g} s after the peak {peak:.4g} at t = {t_peak:.4g} s is left out (f with it {f:.4g})"


def bursts_left_out(ratios, f):
    """A finished run whose largest ΔP/ΔPc lies in a burst (steps within MARGIN of a change by
    more than JUMP in one step or faster than RATE per second: a stiff membrane near its
    stability limit, Δt cut to 1e-5 s, ΔP swinging between −10 and 10 ΔPc within a
    millisecond): (f over the other steps, note); None where the largest value is outside every
    burst."""
    fast = list(jumps(ratios, RATE))
    if not fast:
        return None
    burst = set()
    for k in fast:
        burst.update(range(max(0, k - MARGIN), min(len(ratios), k + MARGIN + 1)))
    calm = [ratios[k][1] for k in range(len(ratios)) if k not in burst]
    if not calm or 1.0 / max(calm) <= f * (1.0 + 1e-12):
        return None
    t0, t1 = ratios[min(burst)][0], ratios[max(burst)][0]
    top = max(ratios[k][1] for k in burst)
    return 1.0 / max(calm), clean(f"bursts of ΔP/ΔPc (changes of more than {JUMP} a step or {RATE:g} a second) between t = {t0:.4g} and {t1:.4g} s "
                                   f"up to {top:.4g} are left out (f with them {f:.4g})")


def resolved(row, sweep_dir):
    """(status, f, passage mean, diagnosis) of a sweep row with the rules of the module doc; its
    series is read once for all of them."""
    ratios = series_ratios(row, sweep_dir)
    st, diagnosis = status(row, ratios)
    f = number(row.get("mobility_f")) if st == "ok" else None
    mean = row.get("dp_mean_passage_ratio", "") if st == "ok" else ""
    partial = peak_passed(row, ratios) if st in ("failed", "sealed") else None
    if partial:
        st, (f, diagnosis) = "ok", partial
    elif st == "ok":
        jump = late_jump(ratios, f) or bursts_left_out(ratios, f)
        if jump:
            (f, diagnosis), mean = jump, ""
    return st, f, mean, diagnosis


def pair_errors(table, finer, gain, dirs):
    """{key: relative error of the table point} from the pairs whose two points have an f
    (resolved as the map's); gain = r^p."""
    out = {}
    for k, fine in finer.items():
        if k not in table:
            continue
        fc, ff = resolved(table[k], dirs[0])[1], resolved(fine, dirs[1])[1]
        if fc and ff:
            out[k] = abs(fc - ff) * gain / (gain - 1.0) / fc
    return out


def relative_error(k, errors):
    """The rule of the module doc: the point's own pair, else, among the pairs of the same law,
    those nearest in ln Ca_s, and of those the ones of the point's ā (of the two pair ā around
    it where it has none, the nearest one outside their range); the largest of their relative
    errors. (Where every pair Ca_s has a pair at every pair ā, taking ā first gives the same.)"""
    if k in errors:
        return errors[k]
    same = {e: v for e, v in errors.items() if e[4] == k[4]}
    if not same:
        return None
    distance = {e: abs(math.log(e[3] / k[3])) for e in same}
    d = min(distance.values())
    nearest = {e: v for e, v in same.items() if distance[e] <= d + 1e-12}
    sizes = sorted({e[0] for e in nearest})
    below = [a for a in sizes if a <= k[0]]
    above = [a for a in sizes if a >= k[0]]
    near = {below[-1] if below else above[0], above[0] if above else below[-1]}
    return max(v for e, v in nearest.items() if e[0] in near)


def excluded_rows(root, scene, table_name, fixed):
    """The rows of the points the sweep's `exclude` leaves out, with the reason: the capsule
    radius a = ā β Hs against the inlet half height Hs (a capsule at least as wide as the
    channel does not fit; the case validation refuses it). Read from the sweep's own record,
    DIR/sweep.json: the sweep file as run (`sweep_text`) and its base case with the overrides
    applied (`base_resolved`)."""
    path = os.path.join(root, "data", "sweeps", table_name, "sweep.json")
    if not os.path.exists(path):
        return []
    record = json.load(open(path))
    sweep = tomllib.loads(record["sweep_text"])
    base = tomllib.loads(record["base_resolved"])
    half_height = base["geometry"]["inlet_half_height"]
    axes = sweep["axes"]
    rows = []
    for values in itertools.product(*axes.values()):
        point = dict(zip(axes, values))
        if not any(all(point.get(k) == v for k, v in rule.items()) for rule in sweep.get("exclude", [])):
            continue
        short = {k.split(".")[-1]: v for k, v in point.items()}
        beta = float(short.get("beta", fixed.get("beta", base["geometry"]["beta"])))
        radius = short["radius_ratio"] * beta * half_height
        rows.append({
            "scene": scene, "law": short.get("law", base["capsule"]["law"]), "radius_ratio": short["radius_ratio"],
            "preinflation": short["preinflation"], "beta": beta, "ca_s": short["ca_s"], "status": "excluded", "f": "",
            "f_error": "", "dp_mean_passage_ratio": "", "h_min_over_hs": "",
            "diagnosis": f"not run (excluded by sweeps/{table_name}.toml): the capsule radius a = ā β Hs = "
                         f"{radius * 1e3:.3f} mm is not smaller than the inlet half height Hs = {half_height * 1e3:.3f} mm; "
                         "the capsule does not fit the channel (capflow check refuses the case)",
        })
    return rows


def map_rows(root):
    out = []
    for scene, table_name, error_name, ratio, order, fixed in TABLES:
        table = read_sweep(os.path.join(root, "data", "sweeps", table_name, "sweep.csv"), fixed)
        finer = read_sweep(os.path.join(root, "data", "sweeps", error_name, "sweep.csv"), fixed)
        dirs = [os.path.join(root, "data", "sweeps", n) for n in (table_name, error_name)]
        errors = pair_errors(table, finer, ratio ** order, dirs)
        for k in sorted(table, key=lambda k: (k[4], k[0], k[1], k[2], k[3])):
            row = table[k]
            st, f, mean, diagnosis = resolved(row, dirs[0])
            rel = relative_error(k, errors) if f is not None else None
            out.append({
                "scene": scene, "law": k[4], "radius_ratio": k[0], "preinflation": k[1], "beta": k[2],
                "ca_s": k[3], "status": st, "f": "" if f is None else repr(f),
                "f_error": "" if rel is None else f"{rel * f:.3e}",
                "dp_mean_passage_ratio": mean,
                # a failed run's smallest film includes its failing steps: left out
                "h_min_over_hs": row.get("h_min_over_hs", "") if row.get("status") == "done" else "",
                "diagnosis": diagnosis,
            })
        out.extend(excluded_rows(root, scene, table_name, fixed))
    scenes = [t[0] for t in TABLES]
    order = lambda r: (scenes.index(r["scene"]), r["law"], float(r["radius_ratio"]), float(r["preinflation"]), float(r["beta"]), float(r["ca_s"]))
    return sorted(out, key=order)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=ROOT, help="the repository (default: this script's)")
    ap.add_argument("--out", default=None, help="default ROOT/data/mobility_map.csv")
    a = ap.parse_args()
    rows = map_rows(a.root)
    if not rows:
        sys.exit("mobility_map: no sweep.csv under data/sweeps/table_5_1 or table_5_3")
    out = a.out or os.path.join(a.root, "data", "mobility_map.csv")
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=HEADER, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "sealed", "failed", "pending", "excluded")}
    print(f"wrote {out}: {len(rows)} rows, {counts}")


if __name__ == "__main__":
    main()
