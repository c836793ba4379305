#!/usr/bin/env python3
"""The figure a user chooses a resolution from: error against wall time of f and ΔPmax/ΔPc
for a case at several mesh levels, with fixed Δt (the case's) and with error-controlled Δt
(`time.tolerance`), each error against the Richardson value of the two finest fixed-Δt levels.
Writes DIR/resolution.md (table and the recommendation), DIR/resolution.csv and
DIR/resolution.png.

    scripts/resolution.py cases/constricted_channel_coarse.toml --levels 3 --out out/res_channel
    scripts/resolution.py cases/constricted_capillary_coarse.toml --levels 3 --tolerance 1e-3 --out out/res_capillary

The levels are those of scripts/refine.py (mesh and membrane points doubled per level; Δt is
the case's, the error control starts there). Richardson: R = v_fine + (v_fine − v_mid)/(2^p − 1)
with p the order observed on the three finest fixed levels where it lies in [0.5, 4], else
p = 1 (the immersed boundary's first order), stated in the table. The recommended resolution is
the cheapest run (by wall time) whose f is within 0.5% of R.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
LIMIT = 5e-3  # the f error a recommended resolution stays within


def run_levels(case, levels, out, extra, reuse):
    cmd = [sys.executable, os.path.join(HERE, "refine.py"), case, "--levels", str(levels), "--out", out]
    for s in extra:
        cmd += ["--set", s]
    if reuse:
        cmd.append("--reuse")
    rc = subprocess.call(cmd)
    if rc != 0:
        sys.exit(f"resolution: {' '.join(cmd)} failed with exit {rc}")
    runs = []
    for k in range(levels):
        with open(os.path.join(out, f"level_{k}", "summary.json")) as f:
            s = json.load(f)
        runs.append({"level": k, "mesh": f"{s['ney']}×{s['nex']}", "steps": s.get("steps"), "wall_s": s["wall_s"],
                     "f": s.get("mobility_f"), "peak": s["dp_max"] / s["dp_c"] if s.get("dp_c") else None})
    return runs


def richardson(values):
    """(R, p) from the levels' values (refinement ratio 2)."""
    p = 1.0
    if len(values) >= 3:
        d1, d2 = values[-3] - values[-2], values[-2] - values[-1]
        if d1 != 0 and d2 != 0 and d1 / d2 > 0:
            observed = math.log(d1 / d2) / math.log(2)
            if 0.5 <= observed <= 4:
                p = observed
    return values[-1] + (values[-1] - values[-2]) / (2 ** p - 1), p


def plot(path, title, rows, ref):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("resolution: matplotlib missing (scripts/setup.sh --test installs it into .venv): no PNG")
        return
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, q, label in zip(axes, ["f", "peak"], ["f = ΔPc/ΔPmax", "ΔPmax/ΔPc"]):
        for variant, style in [("fixed Δt", "o-"), ("error-controlled Δt", "s--")]:
            pts = [(r["wall_s"], abs(r[q] / ref[q] - 1)) for r in rows if r["variant"] == variant]
            pts = [p for p in pts if p[1] > 0]
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], style, label=variant)
            for r in rows:
                if r["variant"] == variant and abs(r[q] / ref[q] - 1) > 0:
                    ax.annotate(r["mesh"], (r["wall_s"], abs(r[q] / ref[q] - 1)), fontsize=7)
        ax.axhline(LIMIT, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("wall time of the run (s)")
        ax.set_ylabel(f"relative error of {label} against Richardson")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--tolerance", type=float, default=1e-3, help="time.tolerance of the error-controlled runs")
    ap.add_argument("--set", action="append", default=[], help="extra --set for every run")
    ap.add_argument("--reuse", action="store_true", help="reuse the levels already in --out")
    ap.add_argument("--out", default="out/resolution")
    a = ap.parse_args()
    if a.levels < 2:
        sys.exit("resolution: --levels must be at least 2")
    fixed = run_levels(a.case, a.levels, os.path.join(a.out, "fixed"), a.set, a.reuse)
    error = run_levels(a.case, a.levels, os.path.join(a.out, "error"), a.set + [f"time.tolerance={a.tolerance!r}"], a.reuse)
    ref, order = {}, {}
    for q in ["f", "peak"]:
        ref[q], order[q] = richardson([r[q] for r in fixed])
    rows = [dict(r, variant="fixed Δt") for r in fixed] + [dict(r, variant="error-controlled Δt") for r in error]
    for r in rows:
        r["error_f"] = abs(r["f"] / ref["f"] - 1)
        r["error_peak"] = abs(r["peak"] / ref["peak"] - 1)
    good = [r for r in rows if r["error_f"] < LIMIT]
    best = min(good, key=lambda r: r["wall_s"]) if good else None
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "resolution.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    md = [f"Resolution study of `{os.path.basename(a.case)}` ({a.levels} levels, error control τ = {a.tolerance:g}).",
          f"Richardson values from the two finest fixed-Δt levels: f = {ref['f']:.6f} (order {order['f']:.2f}), "
          f"ΔPmax/ΔPc = {ref['peak']:.6f} (order {order['peak']:.2f}).", "",
          "| Δt | mesh | steps | wall (s) | f | error of f | ΔPmax/ΔPc | error of ΔPmax/ΔPc |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['variant']} | {r['mesh']} | {r['steps']} | {r['wall_s']:.1f} | {r['f']:.6f} | {r['error_f']:.2e} | "
                  f"{r['peak']:.6f} | {r['error_peak']:.2e} |")
    md.append("")
    md.append(f"Recommended (cheapest with f within {LIMIT:.1%} of Richardson): "
              + (f"{best['mesh']}, {best['variant']} ({best['wall_s']:.1f} s, error {best['error_f']:.2e})." if best else "none of these runs."))
    text = "\n".join(md) + "\n"
    with open(os.path.join(a.out, "resolution.md"), "w") as f:
        f.write(text)
    print(text)
    plot(os.path.join(a.out, "resolution.png"), os.path.basename(a.case), rows, ref)


if __name__ == "__main__":
    main()
