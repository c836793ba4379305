#!/usr/bin/env python3
"""Refinement study: run a case at N mesh levels (each doubling NEX, NEY and the membrane
points; optionally halving Δt too) and report, per quantity of interest, the value at each
level, the error against the finest level and against Richardson extrapolation, the observed
order, wall time and dofs. Writes study.csv, study.md and study.png (error against run time,
log-log, one line per quantity).

    scripts/refine.py cases/constricted_channel_coarse.toml --levels 3 --out out/refine_channel
    scripts/refine.py CASE --levels 3 --ranks 2 --compare-serial --refine-dt --set time.t_end=1.0

Needs target/release/capflow (scripts/test.sh or cargo build --release builds it) and, for the
PNG, matplotlib (pip install matplotlib); without it the table and CSV are still written.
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("CAPFLOW_BIN") or os.path.join(ROOT, "target", "release", "capflow")

QUANTITIES = {
    "dp_peak_ratio": lambda s: s["dp_max"] / s["dp_c"] if s.get("dp_c") else None,
    "mobility_f": lambda s: s.get("mobility_f"),
    "u_cg_max": lambda s: s.get("u_cg_max"),
    "h_min": lambda s: s.get("h_min"),
    "volume_change_max": lambda s: abs(s["volume_change_max"]) if "volume_change_max" in s else None,
    "d_xy_final": lambda s: s.get("d_xy_final"),
    "theta_final": lambda s: s.get("theta_final"),
    "dp_c": lambda s: s.get("dp_c"),
}

# quantities that mean something in each scene
SCENE_QUANTITIES = {
    "shear_box": ["d_xy_final", "theta_final", "h_min"],
    "constricted_channel": ["dp_peak_ratio", "mobility_f", "u_cg_max", "h_min", "volume_change_max", "dp_c"],
    "constricted_capillary": ["dp_peak_ratio", "mobility_f", "u_cg_max", "h_min", "volume_change_max", "dp_c"],
}


def run(case, ranks, sets, out, log):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", HDF5_USE_FILE_LOCKING="FALSE")
    cmd = ([] if ranks == 1 else ["mpirun", "-n", str(ranks), "--oversubscribe", "--bind-to", "none"])
    cmd += [BIN, "run", case, "--out", out]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.time()
    with open(log, "w") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    wall = time.time() - t0
    if rc != 0:
        sys.exit(f"refine: {' '.join(cmd)} failed with exit {rc}; see {log}")
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f), wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--ranks", type=int, default=1, help="ranks for every level")
    ap.add_argument("--refine-dt", action="store_true", help="halve Δt with each mesh level")
    ap.add_argument("--compare-serial", action="store_true", help="rerun the finest level serially")
    ap.add_argument("--set", action="append", default=[], help="extra --set for every run")
    ap.add_argument("--base-mesh", help="coarsest mesh as NEYxNEX (default: the case's)")
    ap.add_argument("--base-points", type=int, help="membrane points at the coarsest level (default: the case's)")
    ap.add_argument("--reuse", action="store_true", help="reuse levels already in --out (tables and plot only)")
    ap.add_argument("--out", default="out/refine")
    a = ap.parse_args()
    if a.levels < 2:
        sys.exit("refine: --levels must be at least 2")
    with open(a.case, "rb") as f:
        case = tomllib.load(f)
    nex, ney = case["mesh"]["nex"], case["mesh"]["ney"]
    if a.base_mesh:
        ney, nex = (int(v) for v in a.base_mesh.split("x"))
    pts = a.base_points or case.get("capsule", {}).get("points")
    dt = case.get("time", {}).get("dt")
    os.makedirs(a.out, exist_ok=True)
    levels = []
    for k in range(a.levels):
        f = 2 ** k
        sets = list(a.set) + [f"mesh.nex={nex * f}", f"mesh.ney={ney * f}", "output.fields_every=100000",
                              "output.checkpoint_every=0"]
        if pts:
            sets.append(f"capsule.points={pts * f}")
        if a.refine_dt and dt:
            sets.append(f"time.dt={dt / f!r}")
        d = os.path.join(a.out, f"level_{k}")
        print(f"refine: level {k}: {nex * f}×{ney * f} on {a.ranks} rank(s) ...", flush=True)
        if a.reuse and os.path.exists(os.path.join(d, "summary.json")):
            with open(os.path.join(d, "summary.json")) as fh:
                s = json.load(fh)
            wall = s["wall_s"]
        else:
            s, wall = run(a.case, a.ranks, sets, d, d + ".log")
        levels.append({"level": k, "nex": nex * f, "ney": ney * f, "ndofs": s["ndofs"], "wall_s": wall,
                       "values": {q: fn(s) for q, fn in QUANTITIES.items()}, "sets": sets})
    wanted = SCENE_QUANTITIES.get(case.get("scene"), list(QUANTITIES))
    # leave out what is missing, and round-off (e.g. the area change with the correction on)
    names = [q for q in wanted if all(l["values"][q] is not None for l in levels)
             and max(abs(l["values"][q]) for l in levels) > 1e-9]
    # Richardson extrapolation from the three finest levels (refinement ratio 2)
    rich, order = {}, {}
    for q in names:
        v = [l["values"][q] for l in levels]
        order[q] = None
        rich[q] = None
        if len(v) >= 3:
            d1, d2 = v[-3] - v[-2], v[-2] - v[-1]
            if d1 != 0 and d2 != 0 and d1 / d2 > 0:
                p = math.log(d1 / d2) / math.log(2)
                order[q] = p
                # extrapolate only from a converging sequence
                if 0.2 < p < 10:
                    rich[q] = v[-1] + (v[-1] - v[-2]) / (2 ** p - 1)
    rows = []
    for l in levels:
        for q in names:
            v = l["values"][q]
            fin = levels[-1]["values"][q]
            e_fin = abs(v - fin) / abs(fin) if fin else abs(v - fin)
            e_rich = abs(v - rich[q]) / abs(rich[q]) if rich[q] else None
            rows.append({"level": l["level"], "nex": l["nex"], "ney": l["ney"], "ndofs": l["ndofs"],
                         "wall_s": round(l["wall_s"], 3), "quantity": q, "value": v,
                         "error_vs_finest": e_fin, "error_vs_richardson": e_rich,
                         "observed_order": order[q], "richardson": rich[q]})
    with open(os.path.join(a.out, "study.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    md = [f"Refinement study of `{os.path.relpath(a.case, ROOT)}`, {a.levels} levels on {a.ranks} rank(s)"
          + (", Δt halved with the mesh" if a.refine_dt else ", Δt fixed") + ":", "",
          "| quantity | level | mesh | dofs | wall (s) | value | rel. error vs finest | rel. error vs Richardson | observed order |",
          "|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda x: "–" if x is None else f"{x:.4g}"
    for r in rows:
        md.append(f"| {r['quantity']} | {r['level']} | {r['ney']}×{r['nex']} | {r['ndofs']} | {r['wall_s']:.1f} | "
                  f"{r['value']:.6g} | {fmt(r['error_vs_finest'])} | {fmt(r['error_vs_richardson'])} | {fmt(r['observed_order'])} |")
    if a.compare_serial and a.ranks > 1:
        fin = levels[-1]
        d = os.path.join(a.out, "finest_serial")
        print("refine: finest level serially ...", flush=True)
        if a.reuse and os.path.exists(os.path.join(d, "summary.json")):
            with open(os.path.join(d, "summary.json")) as fh:
                s = json.load(fh)
            wall = s["wall_s"]
        else:
            s, wall = run(a.case, 1, fin["sets"], d, d + ".log")
        md += ["", f"Finest level ({fin['ney']}×{fin['nex']}) on {a.ranks} ranks ({fin['wall_s']:.1f} s) against 1 rank ({wall:.1f} s):", "",
               "| quantity | parallel | serial | relative difference |", "|---|---|---|---|"]
        for q in names:
            p, v = fin["values"][q], QUANTITIES[q](s)
            md.append(f"| {q} | {p:.10g} | {v:.10g} | {abs(p - v) / max(abs(v), 1e-300):.3e} |")
    text = "\n".join(md) + "\n"
    with open(os.path.join(a.out, "study.md"), "w") as f:
        f.write(text)
    print(text)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 5))
        for q in names:
            pts_ = [(r["wall_s"], r["error_vs_richardson"] if r["error_vs_richardson"] else r["error_vs_finest"])
                    for r in rows if r["quantity"] == q and r["level"] < a.levels - 1]
            pts_ = [p for p in pts_ if p[1] and p[1] > 0]
            if pts_:
                ax.loglog([p[0] for p in pts_], [p[1] for p in pts_], "o-", label=q)
        ax.set_xlabel("wall time of the run (s)")
        ax.set_ylabel("relative error (vs Richardson, else vs finest)")
        ax.set_title(os.path.basename(a.case))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "study.png"), dpi=120)
        print(f"refine: wrote {a.out}/study.csv, study.md, study.png")
    except ImportError:
        print(f"refine: matplotlib missing, no PNG (pip install matplotlib); wrote {a.out}/study.csv, study.md")


if __name__ == "__main__":
    main()
