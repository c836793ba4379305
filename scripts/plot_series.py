#!/usr/bin/env python3
# Plot the pressure history ΔP/ΔPc(t) (and the capsule speed u_cg/V̄) of one or more capflow
# output directories into one PNG.
#
#   scripts/plot_series.py out/a out/b --label "Hooke 0.02" --label "Hooke 0.06" --png dp.png
#
# Reads DIR/series.csv and DIR/summary.json (for V̄, the peak and f). Needs matplotlib.
import argparse
import csv
import json
import os
import sys


def load(d):
    with open(os.path.join(d, "series.csv")) as f:
        rows = list(csv.DictReader(f))
    with open(os.path.join(d, "summary.json")) as f:
        summary = json.load(f)
    return rows, summary


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dirs", nargs="+", help="capflow output directories")
    ap.add_argument("--label", action="append", default=[], help="legend label, one per directory")
    ap.add_argument("--png", default="series.png")
    ap.add_argument("--title", default="")
    a = ap.parse_args()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        sys.exit("plot_series.py needs matplotlib (pip install matplotlib)")
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 7), sharex=True)
    for k, d in enumerate(a.dirs):
        rows, s = load(d)
        label = a.label[k] if k < len(a.label) else os.path.basename(os.path.normpath(d))
        if s.get("converged", True) is False:
            label += f" (failed at t = {float(rows[-1]['t']):.3f} s)"
        elif "mobility_f" in s:
            label += f" (f = {s['mobility_f']:.3f})"
        t = [float(r["t"]) for r in rows]
        ax1.plot(t, [float(r["dp_over_dpc"]) for r in rows], label=label, lw=1.2)
        v = s.get("mean_speed", 1.0) or 1.0
        ax2.plot(t, [float(r["u_cg"]) / v for r in rows], lw=1.2)
    ax1.set_ylabel("ΔP / ΔPc")
    ax1.axhline(1.0, color="0.6", lw=0.8)
    ax1.legend(fontsize=8)
    ax2.set_ylabel("u_cg / V̄")
    ax2.set_xlabel("t (s)")
    if a.title:
        ax1.set_title(a.title)
    fig.tight_layout()
    fig.savefig(a.png, dpi=110)
    print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
