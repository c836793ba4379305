#!/usr/bin/env python3
"""Graded against uniform meshes at the mobility map's settings: f, ΔPmax/ΔPc and the film
(in metres and in wall elements at the throat) over three refinement levels per mesh series,
with the observed order, the Richardson value and each level's error against it, and the
cost (linear solves, dofs, their product, wall time). Writes OUT/study.csv, OUT/study.md and
OUT/study.png (error of f against cost, one line per family and mesh series).

    scripts/grading_study.py --out out/grading_study --jobs 2
    scripts/grading_study.py --out out/grading_study --family capillary_hooke_1.63_0.06 --wall-grading 4 --reuse

Each run is `capflow run BASE --set ...` with the overrides of the family's sweep file
(sweeps/table_5_1.toml, table_5_3.toml) and the settings the map's point ran with, the mesh
of its level, no wall-time budget (a budget would make the study depend on the load), and a
step budget of 30 000 (channel) or 20 000 (capillary) steps. The levels scale nex and ney by h_0/h_k (ratios 1 : 1.5 : 2.25
for the channel, 1 : 1.5 : 2 for the capillary); the graded series keeps its grading ratio at
every level, so its levels refine one smooth map. The order p solves
(v1 − v2)/(v2 − v3) = (h1^p − h2^p)/(h2^p − h3^p) and R = v3 + (v3 − v2) h3^p/(h2^p − h3^p);
no order is stated when the differences change sign or p falls outside [0.3, 6].
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("CAPFLOW_BIN") or os.path.join(ROOT, "target", "release", "capflow")

# (ney, nex) of the three levels of each scene, the map's resolution first or second
LEVELS = {
    "channel": [(12, 108), (18, 162), (27, 243)],
    "capillary": [(10, 87), (15, 130), (20, 174)],
}
# step budgets: 2-3× what the map's stiffest points took (12 547 channel, 8 456 capillary steps)
MAX_STEPS = {"channel": 30000, "capillary": 20000}
SWEEP = {"channel": "sweeps/table_5_1.toml", "capillary": "sweeps/table_5_3.toml"}
# the settings the map's points ran with beyond the sweep file (data/sweeps/*/sweep.csv, extra_sets)
MAP_EXTRA = {
    ("capillary", 0.005): ["time.membrane_iterations=3"],
}

FAMILIES = {
    f"{scene}_{law}_{abar}_{ca}": dict(scene=scene, law=law, abar=abar, alpha=0.1, ca=ca)
    for scene, law, abar in [("channel", "hooke", 1.63), ("channel", "hooke", 1.86),
                             ("capillary", "hooke", 1.63), ("capillary", "skalak", 1.63)]
    for ca in [0.005, 0.06, 0.1]
}


def overrides(scene):
    with open(os.path.join(ROOT, SWEEP[scene]), "rb") as f:
        sweep = tomllib.load(f)
    base = os.path.normpath(os.path.join(ROOT, os.path.dirname(SWEEP[scene]), sweep["base"]))
    sets = []
    for k, v in sweep.get("overrides", {}).items():
        if k in ("time.max_wall", "time.max_steps", "output.fields_every"):
            continue
        sets.append(f"{k}={json.dumps(v) if isinstance(v, str) else repr(v).lower() if isinstance(v, bool) else v}")
    return base, sets


def run_sets(fam, series, level):
    scene = fam["scene"]
    _, sets = overrides(scene)
    ney, nex = LEVELS[scene][level]
    sets += [f'capsule.law="{fam["law"]}"', f"capsule.radius_ratio={fam['abar']}", f"capsule.preinflation={fam['alpha']}",
             f"capsule.ca_s={fam['ca']}", f"mesh.nex={nex}", f"mesh.ney={ney}", f"time.max_steps={MAX_STEPS[scene]}",
             "output.fields_every=100000"]
    if scene == "channel":
        sets.append("geometry.beta=0.43")
    sets += MAP_EXTRA.get((scene, fam["ca"]), [])
    if series.startswith("graded"):
        sets.append(f"mesh.wall_grading={series[len('graded'):]}")
    return sets


def run_one(name, fam, series, level, out, reuse, collect=False):
    d = os.path.join(out, name, f"{series}_{level}")
    summary = os.path.join(d, "summary.json")
    if not collect and not (reuse and os.path.exists(summary)):
        base, _ = overrides(fam["scene"])
        cmd = [BIN, "run", base, "--out", d]
        for s in run_sets(fam, series, level):
            cmd += ["--set", s]
        os.makedirs(d, exist_ok=True)
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", HDF5_USE_FILE_LOCKING="FALSE")
        t0 = time.time()
        with open(d + ".log", "w") as log:
            rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        print(f"grading_study: {name} {series} level {level}: exit {rc} in {time.time() - t0:.0f} s", flush=True)
    if not os.path.exists(summary):
        return None
    with open(summary) as f:
        s = json.load(f)
    wall_el = s.get("wall_element_throat")
    film = s.get("h_min")
    return {
        "family": name, "series": series, "level": level, "nex": s["nex"], "ney": s["ney"],
        "ndofs": s["ndofs"], "failure": s.get("failure_kind") or "", "ended": s.get("ended", ""),
        "f": s.get("mobility_f"), "dp_peak_ratio": s.get("dp_max_over_dpc"), "film": film,
        "film_wall_elements": film / wall_el if film and wall_el else None, "wall_element": wall_el,
        "steps": s.get("steps"), "linear_solves": s.get("linear_solves"), "wall_s": s.get("wall_s"),
        "work": (s.get("linear_solves") or 0) * s["ndofs"],
    }


def order_and_richardson(h, v):
    """p from three levels of any ratios, and the Richardson value; (None, None) if not converging."""
    if any(x is None for x in v):
        return None, None
    d1, d2 = v[0] - v[1], v[1] - v[2]
    if d1 == 0 or d2 == 0 or d1 / d2 <= 0:
        return None, None
    target = d1 / d2
    g = lambda p: (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - target
    lo, hi = 0.3, 6.0
    if g(lo) * g(hi) > 0:
        return None, None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(lo) * g(mid) <= 0:
            hi = mid
        else:
            lo = mid
    p = 0.5 * (lo + hi)
    return p, v[2] + (v[2] - v[1]) * h[2] ** p / (h[1] ** p - h[2] ** p)


def analyse(rows):
    out = []
    for name in sorted({r["family"] for r in rows}):
        for series in sorted({r["series"] for r in rows if r["family"] == name}):
            lv = sorted((r for r in rows if r["family"] == name and r["series"] == series), key=lambda r: r["level"])
            if len(lv) < 3:
                out += lv
                continue
            ok = all(not r["failure"] for r in lv)
            h = [1.0 / r["ney"] for r in lv]
            for q in ("f", "dp_peak_ratio", "film"):
                p, rich = order_and_richardson(h, [r[q] for r in lv]) if ok else (None, None)
                for r in lv:
                    r[f"{q}_order"] = p
                    r[f"{q}_richardson"] = rich
                    r[f"{q}_error"] = abs(r[q] - rich) / abs(rich) if rich and r[q] is not None else None
            out += lv
    for name in {r["family"] for r in out}:
        reference(name, [r for r in out if r["family"] == name])
    return out


def reference(name, rows):
    """The family's reference f: the Richardson value of a graded series, else of the uniform
    one, else the finest graded run that ended normally; each row's error against it."""
    graded = [r for r in rows if r["series"] != "uniform"]
    uniform = [r for r in rows if r["series"] == "uniform"]
    ref, kind = None, None
    for series, label in ((graded, "Richardson, graded"), (uniform, "Richardson, uniform")):
        rich = [r.get("f_richardson") for r in series if r.get("f_richardson")]
        if rich and ref is None:
            ref, kind = rich[0], label
    if ref is None:
        done = sorted((r for r in graded if not r["failure"] and r["f"]), key=lambda r: r["ney"])
        if done:
            ref, kind = done[-1]["f"], f"finest graded run ({done[-1]['ney']}×{done[-1]['nex']})"
    for r in rows:
        r["f_reference"], r["f_reference_kind"] = ref, kind
        r["f_error_reference"] = abs(r["f"] - ref) / ref if ref and r["f"] is not None and r["f"] != ref else None


def table(rows):
    fmt = lambda x, f="{:.4g}": "–" if x is None else f.format(x)
    md = ["| family | mesh | rows × columns | dofs | f | order | error vs R | error vs reference | ΔPmax/ΔPc | film (µm) | wall elements in film | linear solves | work (solves × dofs) | wall (s) | end |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['family']} | {r['series']} | {r['ney']}×{r['nex']} | {r['ndofs']} | {fmt(r['f'], '{:.5f}')} | "
                  f"{fmt(r.get('f_order'), '{:.2f}')} | {fmt(r.get('f_error'), '{:.2%}')} | {fmt(r.get('f_error_reference'), '{:.2%}')} | {fmt(r['dp_peak_ratio'], '{:.4f}')} | "
                  f"{fmt(r['film'] and r['film'] * 1e6, '{:.2f}')} | {fmt(r['film_wall_elements'], '{:.2f}')} | {r['linear_solves']} | "
                  f"{fmt(r['work'], '{:.3g}')} | {fmt(r['wall_s'], '{:.0f}')} | {r['failure'] or r['ended']} |")
    return "\n".join(md) + "\n"


def plot(rows, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("grading_study: matplotlib missing, no PNG (scripts/setup.sh --test makes .venv with it)")
        return
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for name in sorted({r["family"] for r in rows}):
        for series in sorted({r["series"] for r in rows if r["family"] == name}):
            style = "o--" if series == "uniform" else "s-"
            pts = [(r["work"], r["f_error_reference"]) for r in rows
                   if r["family"] == name and r["series"] == series and r.get("f_error_reference")]
            if pts:
                ax.loglog([p[0] for p in pts], [p[1] for p in pts], style, label=f"{name} {series}")
    ax.axhline(0.02, color="grey", lw=0.8)
    ax.set_xlabel("work of the run: linear solves × dofs")
    ax.set_ylabel("relative error of f against the family's reference")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/grading_study")
    ap.add_argument("--family", action="append", help=f"one of {', '.join(FAMILIES)} (default: all)")
    ap.add_argument("--wall-grading", type=float, action="append",
                    help="the graded series' mesh.wall_grading (repeatable; default 4)")
    ap.add_argument("--no-uniform", action="store_true", help="run the graded series only")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--reuse", action="store_true", help="keep runs already in --out")
    ap.add_argument("--collect", action="store_true", help="run nothing: tables and plot from the runs in --out")
    a = ap.parse_args()
    names = a.family or list(FAMILIES)
    for n in names:
        if n not in FAMILIES:
            sys.exit(f"grading_study: --family {n}: unknown; allowed {', '.join(FAMILIES)}")
    series = ([] if a.no_uniform else ["uniform"]) + [f"graded{g:g}" for g in (a.wall_grading or [4.0])]
    jobs = [(n, FAMILIES[n], s, k) for n in names for s in series for k in range(3)]
    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        rows = [r for r in pool.map(lambda j: run_one(*j, a.out, a.reuse, a.collect), jobs) if r]
    rows = analyse(rows)
    with open(os.path.join(a.out, "study.csv"), "w", newline="") as f:
        keys = sorted({k for r in rows for k in r})
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    text = table(rows) + "\nReferences: " + "; ".join(
        sorted({f"{r['family']}: f = {r['f_reference']:.5f} ({r['f_reference_kind']})" for r in rows if r.get("f_reference")})) + "\n"
    with open(os.path.join(a.out, "study.md"), "w") as f:
        f.write(text)
    print(text)
    plot(rows, os.path.join(a.out, "study.png"))


if __name__ == "__main__":
    main()
