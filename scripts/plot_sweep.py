#!/usr/bin/env python3
"""Plots of a capflow sweep directory, as PNGs in DIR/plots (or --out):

- f_vs_ca_s.png: the mobility factor f = dPc/dPmax against Ca_s, one curve per family
  (the other axes fixed; figs. 5.20, 5.47);
- dp_history__FAMILY.png: dP/dPc against t for every Ca_s of a family (figs. 5.15, 5.17,
  5.18, 5.41), from each point's series.csv (columns read by name);
- h_min_vs_ca_s.png: the minimum film h_min/Hs against Ca_s (log-log) with the power law
  h_min/Hs = C Ca_s^n fitted per family, printed too (eqs. 5-3, 5-5); the film through the
  throat (sweep.csv's h_min_throat) is fitted and printed as well;
- u_cg_max_vs_ca_s.png: the largest capsule speed u_cg/V against Ca_s (figs. 5.19, 5.45-5.46).

A family is one combination of the axes other than Ca_s (the x axis; without a ca_s axis,
the first axis). Only finished points are plotted; failed ones are listed.

Usage: scripts/plot_sweep.py DIR [--out PLOTDIR]
Runs under the project's .venv/bin/python when that exists (numpy, matplotlib).
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(os.path.dirname(HERE), ".venv", "bin", "python")
if os.path.exists(VENV) and os.path.realpath(sys.prefix) != os.path.realpath(os.path.dirname(os.path.dirname(VENV))):
    os.execv(VENV, [VENV, os.path.abspath(__file__)] + sys.argv[1:])

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def number(text):
    """A CSV cell as a float, or None when empty or not a number."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def load(sweep_dir):
    """sweep.json's axis columns and sweep.csv's rows."""
    with open(os.path.join(sweep_dir, "sweep.json")) as f:
        columns = json.load(f)["columns"]
    with open(os.path.join(sweep_dir, "sweep.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    return columns, rows


def families(columns, rows):
    """{family label: rows sorted by x}, the x column, and the family columns."""
    x = "ca_s" if "ca_s" in columns else columns[0]
    fam_cols = [c for c in columns if c != x]
    out = {}
    for r in rows:
        if r["status"] != "done":
            continue
        label = ", ".join(f"{c} = {r[c]}" for c in fam_cols) or "all points"
        out.setdefault(label, []).append(r)
    for label in out:
        out[label].sort(key=lambda r: number(r[x]) if number(r[x]) is not None else math.inf)
    return out, x


def curve(ax, fams, x, y, scale=lambda r, v: v):
    """One line per family: y (a sweep.csv column, scaled) against x."""
    for label, rs in fams.items():
        pts = [(number(r[x]), scale(r, number(r[y]))) for r in rs]
        pts = [(a, b) for a, b in pts if a is not None and b is not None and math.isfinite(a)]
        if pts:
            ax.plot(*zip(*pts), "o-", label=label)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


def power_law(pts):
    """(C, n) of y = C x^n fitted in log-log (least squares), or None below 2 points."""
    pts = [(a, b) for a, b in pts if a and b and a > 0 and b > 0 and math.isfinite(a)]
    if len(pts) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    n, logc = np.polyfit(lx, ly, 1)
    return math.exp(logc), n


def film_plot(fams, x, out):
    """h_min/Hs against Ca_s with the fitted power laws (printed)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for label, rs in fams.items():
        for col, name, style in (("h_min_over_hs", "h_min/Hs", "o-"), ("h_min_throat", "h_min_throat/Hs", "s--")):
            pts = []
            for r in rs:
                v, hs = number(r[col]), number(r["inlet_half_height"])
                if col == "h_min_throat" and v is not None and hs:
                    v = v / hs
                pts.append((number(r[x]), v))
            fit = power_law(pts)
            good = [(a, b) for a, b in pts if a and b and b > 0 and math.isfinite(a)]
            if not good:
                continue
            text = f"{name} = {fit[0]:.4g} Ca_s^{fit[1]:.3f}" if fit else f"{name}: too few points to fit"
            print(f"{label}: {text} ({len(good)} points)")
            ax.loglog(*zip(*good), style, label=f"{label}: {text}")
    ax.set_xlabel(x)
    ax.set_ylabel("h_min / Hs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    save(fig, os.path.join(out, "h_min_vs_ca_s.png"))


def series(path):
    """(t, dp_over_dpc) columns of a series.csv, by name."""
    t, r = [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            a, b = number(row.get("t")), number(row.get("dp_over_dpc"))
            if a is None or b is None:
                break
            t.append(a)
            r.append(b)
    return t, r


def histories(sweep_dir, fams, x, out):
    """One dP/dPc history plot per family."""
    for label, rs in fams.items():
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        for r in rs:
            path = os.path.join(sweep_dir, r["dir"], "series.csv")
            if os.path.exists(path):
                t, v = series(path)
                f = number(r["mobility_f"])
                ax.plot(t, v, label=f"{x} = {r[x]}" + (f", f = {f:.4f}" if f is not None else ""))
        ax.set_xlabel("t (s)")
        ax.set_ylabel("ΔP / ΔPc")
        ax.set_title(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        slug = re.sub(r"[^A-Za-z0-9.+-]+", "_", label).strip("_")
        save(fig, os.path.join(out, f"dp_history__{slug}.png"))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="sweep directory (holds sweep.csv and sweep.json)")
    p.add_argument("--out", help="where the PNGs go (default DIR/plots)")
    a = p.parse_args()
    columns, rows = load(a.dir)
    out = a.out or os.path.join(a.dir, "plots")
    os.makedirs(out, exist_ok=True)
    fams, x = families(columns, rows)
    for r in rows:
        if r["status"] != "done":
            print(f"not plotted: {r['id']} ({r['status']}{': ' + r['reason'] if r['reason'] else ''})")
    if not fams:
        sys.exit("no finished point to plot")
    logx = all((number(r[x]) or 0) > 0 for rs in fams.values() for r in rs)
    for name, col, ylabel, scale in (
        ("f_vs_ca_s.png", "mobility_f", "f = ΔPc / ΔPmax", lambda r, v: v),
        ("u_cg_max_vs_ca_s.png", "u_cg_max_over_v", "max u_cg / V̄", lambda r, v: v),
    ):
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        curve(ax, fams, x, col, scale)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(ylabel)
        save(fig, os.path.join(out, name))
    film_plot(fams, x, out)
    histories(a.dir, fams, x, out)


if __name__ == "__main__":
    main()
