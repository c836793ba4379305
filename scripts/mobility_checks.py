#!/usr/bin/env python3
"""The thesis's statements about the mobility map checked one by one against the sweeps of
Tables 5.1 and 5.3 (docs/mobility.md, "The thesis's statements").

    scripts/mobility_checks.py [--root DIR] [--plots DIR] > checks.md

Reads data/sweeps/table_5_1/sweep.csv (channel) and data/sweeps/table_5_3/sweep.csv
(capillary) with f from data/mobility_map.csv (scripts/mobility_map.py): the points with f in
the map count, films, speeds and second peaks only from the finished runs. Prints Markdown: per statement, the numbers that
support or contradict it and a verdict (holds / holds mostly / does not hold), so the
document can be regenerated when the sweeps change.
"""
import argparse
import csv
import math
import os
import sys
from collections import defaultdict

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(ROOT, ".venv", "bin", "python")
if os.path.exists(VENV) and os.path.realpath(sys.prefix) != os.path.realpath(os.path.join(ROOT, ".venv")):
    os.execv(VENV, [VENV, os.path.abspath(__file__)] + sys.argv[1:])


import mobility_map  # noqa: E402  (scripts/ is the script's directory)
from mobility_map import number  # noqa: E402


def load(root, name, scene):
    """The points of a sweep that have f in the map (data/mobility_map.csv), axis names without
    their section, f and the peak ΔPmax/ΔPc = 1/f from the map (which leaves out a late jump and
    keeps a failed run's f after its peak had passed); the other columns from the sweep, and
    only from finished runs (a failed run's film and speeds include its failing steps)."""
    path = os.path.join(root, "data", "sweeps", name, "sweep.csv")
    if not os.path.exists(path):
        return []
    with open(path, newline="") as fh:
        rows = [{k.split(".")[-1]: v for k, v in r.items()} for r in csv.DictReader(fh)]
    fixed = next(t[5] for t in mobility_map.TABLES if t[1] == name)
    resolved = {}
    map_path = os.path.join(root, "data", "mobility_map.csv")
    if os.path.exists(map_path):
        with open(map_path, newline="") as fh:
            resolved = {mobility_map.key(m): number(m["f"]) for m in csv.DictReader(fh)
                        if m["scene"] == scene and m["status"] == "ok"}
    out = []
    for r in rows:
        for k, v in fixed.items():
            r.setdefault(k, v)
        f = resolved.get(mobility_map.key(r)) if resolved else number(r.get("mobility_f"))
        if f is None or (not resolved and r["status"] != "done"):
            continue
        r["mobility_f"], r["dp_peak_ratio"] = repr(f), repr(1.0 / f)
        if r["status"] != "done":
            for col in ("h_min", "t_dp_peak2", "u_cg_max_over_v"):
                r[col] = ""
        out.append(r)
    return out


def groups(rows, vary, keys):
    """{the other keys' values: [(vary value, row)] sorted}."""
    out = defaultdict(list)
    for r in rows:
        out[tuple(r.get(k, "") for k in keys if k != vary)].append((number(r[vary]), r))
    for g in out.values():
        g.sort(key=lambda p: p[0])
    return out


def share(pairs):
    """(holding, total) over a list of booleans."""
    return sum(pairs), len(pairs)


def verdict(k, n):
    if n == 0:
        return "not checked (no finished pairs)"
    return "holds" if k == n else ("holds mostly" if k >= 0.75 * n else "does not hold")


def monotone_in(rows, vary, keys, col, rising):
    """Consecutive pairs along `vary` (others fixed) where `col` rises (or falls)."""
    checks = []
    for g in groups(rows, vary, keys).values():
        for (_, a), (_, b) in zip(g, g[1:]):
            va, vb = number(a[col]), number(b[col])
            if va is not None and vb is not None:
                checks.append(vb > va if rising else vb < va)
    return share(checks)


def line(title, k, n, detail):
    print(f"- **{title}**: {k} of {n} pairs; {verdict(k, n)}. {detail}")


def fit_exponent(rows, col, scale_col):
    """Least-squares n of col/scale = C Ca_s^n over all finished rows, with the per-family spread."""
    fams = defaultdict(list)
    for r in rows:
        v, s, c = number(r.get(col)), number(r.get(scale_col)), number(r["ca_s"])
        if v and s and c and v > 0:
            fams[tuple(r.get(k) for k in ("radius_ratio", "preinflation", "beta", "law"))].append((math.log(c), math.log(v / s)))
    slopes = []
    for pts in fams.values():
        if len(pts) >= 3:
            mx = sum(p[0] for p in pts) / len(pts)
            my = sum(p[1] for p in pts) / len(pts)
            sxx = sum((p[0] - mx) ** 2 for p in pts)
            slopes.append(sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx)
    return slopes


def film_exponent(rows, title):
    """The film's power law fitted per family over all finished points and over Ca_s ≥ 0.02
    (the range of the thesis's runs)."""
    parts = []
    for label, sel in (("Ca_s 0.005-1", rows), ("Ca_s ≥ 0.02", [r for r in rows if number(r["ca_s"]) >= 0.02])):
        slopes = sorted(fit_exponent(sel, "h_min", "inlet_half_height"))
        if slopes:
            parts.append(f"{label}: median {slopes[len(slopes) // 2]:.3f} over {len(slopes)} families, range [{slopes[0]:.3f}, {slopes[-1]:.3f}]")
    if parts:
        print(f"- **{title}**: fitted exponents, " + "; ".join(parts) + ".")


def stiffness_and_size(rows, keys):
    """The two statements both scenes share: f falls as Ca_s falls, larger ā gives lower f."""
    k, n = monotone_in(rows, "ca_s", keys, "mobility_f", True)
    line("f falls as Ca_s falls", k, n, "Pairs: neighbouring Ca_s, the other axes fixed.")
    k, n = monotone_in(rows, "radius_ratio", keys, "mobility_f", False)
    line("larger ā gives lower f", k, n, "Pairs: neighbouring ā, the other axes fixed.")


def channel(rows):
    keys = ["radius_ratio", "preinflation", "beta", "ca_s"]
    print("\n### Channel (Table 5.1, Hooke)\n")
    stiffness_and_size(rows, keys)
    k, n = monotone_in(rows, "preinflation", keys, "mobility_f", False)
    dp = [abs(number(b["mobility_f"]) / number(a["mobility_f"]) - 1) for g in groups(rows, "preinflation", keys).values() for (_, a), (_, b) in zip(g, g[1:])]
    line("f falls slightly as α rises", k, n, f"Median |change of f| per α step {sorted(dp)[len(dp) // 2]:.2%}." if dp else "")
    k, n = monotone_in(rows, "preinflation", keys, "dp_peak_ratio", True)
    line("the peak ΔPmax/ΔPc rises with α (fig. 5.17)", k, n, "")
    similar(rows)
    film_exponent(rows, "h_min/H_s ∝ Ca_s^0.33")


def similar(rows):
    """(ā = 1.86, β = 0.43) against (ā = 2.33, β = 0.30): peaks at equal α and Ca_s."""
    by = {(r["radius_ratio"], r["beta"], r["preinflation"], r["ca_s"]): number(r["dp_peak_ratio"]) for r in rows}
    diffs = []
    for (a, b, al, c), v in by.items():
        if (number(a), number(b)) == (1.86, 0.43):
            w = by.get(("2.33", "0.3", al, c))
            if v and w:
                diffs.append(abs(w / v - 1))
    if diffs:
        print(f"- **(ā = 1.86, β = 0.43) and (ā = 2.33, β = 0.30) give similar peaks**: {len(diffs)} pairs at equal α and Ca_s, median relative difference {sorted(diffs)[len(diffs) // 2]:.1%}, largest {max(diffs):.1%}.")


def capillary(rows):
    keys = ["radius_ratio", "preinflation", "ca_s", "law"]
    print("\n### Capillary (Table 5.3, β = 0.43)\n")
    stiffness_and_size(rows, keys)
    dp = [abs(number(b["mobility_f"]) / number(a["mobility_f"]) - 1) for g in groups(rows, "preinflation", keys).values() for (_, a), (_, b) in zip(g, g[1:])]
    if dp:
        print(f"- **f depends weakly on α**: median |change of f| per α step {sorted(dp)[len(dp) // 2]:.2%}, largest {max(dp):.2%} ({len(dp)} pairs).")
    by = defaultdict(dict)
    for r in rows:
        by[(r["radius_ratio"], r["preinflation"], r["ca_s"])][r["law"]] = number(r["mobility_f"])
    pairs = [v["skalak"] < v["hooke"] for v in by.values() if "skalak" in v and "hooke" in v]
    line("Skalak blocks more than Hooke at equal Ca_s (f_Skalak < f_Hooke)", *share(pairs), "")
    film_exponent(rows, "h_min/R_s ∝ Ca_s^0.60")
    k, n = monotone_in([r for r in rows if number(r.get("t_dp_peak2"))], "ca_s", keys, "t_dp_peak2", True)
    line("the second peak comes later as Ca_s grows", k, n, "Only points with a second peak (sweep.csv `t_dp_peak2`).")
    hooke = [r for r in rows if r["law"] == "hooke"]
    nonmono = 0
    fams = groups(hooke, "ca_s", keys)
    for g in fams.values():
        u = [number(r["u_cg_max_over_v"]) for _, r in g if number(r.get("u_cg_max_over_v"))]
        d = [b > a for a, b in zip(u, u[1:])]
        nonmono += bool(d) and any(d) and not all(d)
    print(f"- **Hooke's largest capsule speed is not monotonic in Ca_s**: non-monotonic in {nonmono} of {len(fams)} Hooke families (u_cg_max/V̄ against Ca_s).")


def map_table(root):
    """The map's f as one Markdown table per scene and law: a row per (ā, α, β), a column per
    Ca_s; ± the error estimate where there is one, `F` a failure, `S` a sealed throat, `·` not
    run yet, `–` excluded by the sweep file (data/mobility_map.csv)."""
    path = os.path.join(root, "data", "mobility_map.csv")
    if not os.path.exists(path):
        return
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for scene in ("constricted_channel", "constricted_capillary"):
        for law in ("hooke", "skalak"):
            sel = [r for r in rows if r["scene"] == scene and r["law"] == law]
            if not sel:
                continue
            cas = sorted({float(r["ca_s"]) for r in sel})
            print(f"\n#### {scene}, {law}: f (± error estimate)\n")
            print("| ā | α | β | " + " | ".join(f"Ca_s = {c:g}" for c in cas) + " |")
            print("|---|---|---|" + "---|" * len(cas))
            fams = defaultdict(dict)
            for r in sel:
                fams[(float(r["radius_ratio"]), float(r["preinflation"]), float(r["beta"]))][float(r["ca_s"])] = r
            for fam in sorted(fams):
                cells = []
                for c in cas:
                    r = fams[fam].get(c)
                    if r is None or r["status"] == "pending":
                        cells.append("·")
                    elif r["status"] == "ok":
                        e = f" ± {float(r['f_error']):.1g}" if r["f_error"] else ""
                        mark = "*" if r["diagnosis"] else ""
                        cells.append(f"{float(r['f']):.4f}{e}{mark}")
                    else:
                        cells.append({"sealed": "S", "excluded": "–"}.get(r["status"], "F"))
                print(f"| {fam[0]:g} | {fam[1]:g} | {fam[2]:g} | " + " | ".join(cells) + " |")
    print("\n`*`: f of a run that failed after its peak had passed, or whose late jump or bursts of ΔP/ΔPc are left out (the rules in scripts/mobility_map.py; the map's `diagnosis`). `–`: excluded by the sweep file (the capsule is wider than the channel).")


def map_plots(root, out):
    """f against Ca_s from the map, one PNG per scene and law, one line per (ā, α, β) family,
    error bars from f_error; open markers for runs that failed after their peak."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(root, "data", "mobility_map.csv"), newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["status"] == "ok"]
    os.makedirs(out, exist_ok=True)
    for scene in ("constricted_channel", "constricted_capillary"):
        for law in ("hooke", "skalak"):
            fams = defaultdict(list)
            for r in rows:
                if r["scene"] == scene and r["law"] == law:
                    fams[(r["radius_ratio"], r["preinflation"], r["beta"])].append(r)
            if not fams:
                continue
            fig, ax = plt.subplots(figsize=(7.5, 5.0))
            for i, fam in enumerate(sorted(fams)):
                rs = sorted(fams[fam], key=lambda r: float(r["ca_s"]))
                x = [float(r["ca_s"]) for r in rs]
                y = [float(r["f"]) for r in rs]
                e = [float(r["f_error"]) if r["f_error"] else 0.0 for r in rs]
                color = plt.cm.tab20(i % 20)
                ax.errorbar(x, y, yerr=e, marker="o", ms=4, capsize=2, lw=1, color=color, label=f"ā {fam[0]}, α {fam[1]}, β {fam[2]}")
                late = [(a, b) for a, b, r in zip(x, y, rs) if r["diagnosis"]]
                if late:
                    ax.plot(*zip(*late), "o", mfc="white", mec=color, ms=7)
            ax.set_xscale("log")
            ax.set_xlabel("Ca_s")
            ax.set_ylabel("f = ΔPc / ΔPmax")
            ax.set_title(f"{scene}, {law} (open: a note in the diagnosis)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6, ncol=2)
            fig.tight_layout()
            path = os.path.join(out, f"f_map__{scene}__{law}.png")
            fig.savefig(path, dpi=110)
            plt.close(fig)
            print(f"wrote {path}", file=sys.stderr)


def pairs_table(root):
    """The error pairs (a table point and its finer rerun) as a Markdown table, with the
    estimate e = |f_h − f_{h/r}| r^p/(r^p − 1) of scripts/mobility_map.py."""
    print("\n| scene | law | ā | α | β | Ca_s | f, table | f, finer | error estimate of the table's f |")
    print("|---|---|---|---|---|---|---|---|---|")
    spread = []
    for scene, table_name, error_name, ratio, order, fixed in mobility_map.TABLES:
        dirs = [os.path.join(root, "data", "sweeps", n) for n in (table_name, error_name)]
        table = mobility_map.read_sweep(os.path.join(dirs[0], "sweep.csv"), fixed)
        finer = mobility_map.read_sweep(os.path.join(dirs[1], "sweep.csv"), fixed)
        gain = ratio ** order
        for k in sorted(finer, key=lambda k: (k[4], k[0], k[3])):
            rc = mobility_map.resolved(table[k], dirs[0]) if k in table else ("missing", None)
            rf = mobility_map.resolved(finer[k], dirs[1])
            (fc, ff) = (rc[1], rf[1])
            cell = lambda r: r[0] if r[1] is None else f"{r[1]:.4f}"
            est = "–"
            if fc and ff:
                e = abs(fc - ff) * gain / (gain - 1.0) / fc
                spread.append(e)
                est = f"{e:.2%}"
            print(f"| {scene.split('_')[1]} | {k[4]} | {k[0]:g} | {k[1]:g} | {k[2]:g} | {k[3]:g} | {cell(rc)} | {cell(rf)} | {est} |")
    if spread:
        spread.sort()
        print(f"\n{len(spread)} pairs: relative error estimates from {spread[0]:.2%} to {spread[-1]:.2%}, median {spread[len(spread) // 2]:.2%}.")


# f of the thesis-mesh runs in docs/results.md (channel 27×243, capillary 29×261, Δt = 1e-4 s;
# ā = 1.63, α = 0.1, β = 0.43): (scene, law, Ca_s) -> f
THESIS_MESH = {
    ("constricted_channel", "hooke", 0.02): 0.5704, ("constricted_channel", "hooke", 0.06): 0.7181,
    ("constricted_channel", "hooke", 0.1): 0.7708,
    ("constricted_capillary", "hooke", 0.02): 0.4527, ("constricted_capillary", "hooke", 0.06): 0.6288,
    ("constricted_capillary", "hooke", 0.1): 0.6991,
    ("constricted_capillary", "skalak", 0.02): 0.3420, ("constricted_capillary", "skalak", 0.06): 0.4966,
    ("constricted_capillary", "skalak", 0.1): 0.5632,
}


def thesis_mesh_check(root):
    """The map's nodes at ā = 1.63, α = 0.1, β = 0.43 against the thesis-mesh runs: is the
    difference within the node's error estimate?"""
    with open(os.path.join(root, "data", "mobility_map.csv"), newline="") as fh:
        rows = {(r["scene"], r["law"], float(r["ca_s"])): r for r in csv.DictReader(fh)
                if (float(r["radius_ratio"]), float(r["preinflation"]), float(r["beta"])) == (1.63, 0.1, 0.43)}
    print("\n| scene | law | Ca_s | f, map | its error estimate | f, thesis mesh | difference | within the estimate |")
    print("|---|---|---|---|---|---|---|---|")
    within = total = 0
    for (scene, law, ca), ref in THESIS_MESH.items():
        r = rows.get((scene, law, ca))
        if r is None or r["status"] != "ok":
            print(f"| {scene.split('_')[1]} | {law} | {ca:g} | {r['status'] if r else 'missing'} | | {ref:.4f} | | |")
            continue
        f, e = float(r["f"]), float(r["f_error"]) if r["f_error"] else None
        ok = e is not None and abs(f - ref) <= e
        within, total = within + ok, total + 1
        es = f"{e:.4f}" if e is not None else "–"
        print(f"| {scene.split('_')[1]} | {law} | {ca:g} | {f:.4f} | {es} | {ref:.4f} | {f - ref:+.4f} ({(f - ref) / ref:+.2%}) | {'yes' if ok else 'no'} |")
    print(f"\n{within} of {total} within the estimate.")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=ROOT)
    ap.add_argument("--plots", help="also draw f against Ca_s from the map into this directory")
    a = ap.parse_args()
    if a.plots:
        map_plots(a.root, a.plots)
    ch, ca = load(a.root, "table_5_1", "constricted_channel"), load(a.root, "table_5_3", "constricted_capillary")
    print(f"Points with f in the map: channel {len(ch)}, capillary {len(ca)} (scripts/mobility_checks.py; "
          "f from the map, films, speeds and second peaks from the finished runs only).")
    channel(ch)
    capillary(ca)
    pairs_table(a.root)
    thesis_mesh_check(a.root)
    map_table(a.root)


if __name__ == "__main__":
    main()
