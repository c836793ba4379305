#!/usr/bin/env python3
"""Whole-run costs of the thesis-mesh cases in back-solve units.

Runs the thesis-mesh constricted channel (27x243) and capillary (29x261) with error-controlled
time steps (time.tolerance = 1e-3, semi-implicit membrane update), reads each run's
summary.json and prints, as Markdown, the per-step breakdown (fluid, coupling, membrane,
output) and the whole run's wall time divided by the back-solve of the same mesh that
`capflow bench` measured in the same script (--bench, its JSON). Called by
`scripts/bench.sh --whole-run`; standard library only.

    python3 scripts/bench_runs.py --bin target/release/capflow --bench target/bench/np1.json --out target/bench
"""
import argparse
import json
import pathlib
import subprocess
import sys

# (label, case, mesh of the bench back-solve, fixed-Δt reference f and ΔPmax/ΔPc of docs/results.md)
RUNS = [
    ("channel 27×243, 238 points", "cases/constricted_channel.toml", "27x243", 0.71809, 1.3926),
    ("capillary 29×261, 256 points", "cases/constricted_capillary.toml", "29x261", 0.6288, 1.5904),
]
SETS = ["time.tolerance=1e-3", 'time.membrane_update="semi-implicit"']


def back_solves(bench_json):
    """{mesh: back-solve seconds} of `capflow bench --json` (a list, one object per mesh)."""
    return {r["mesh"]: r["back_solve_s"] for r in json.load(open(bench_json))}


def run(binary, case, out):
    cmd = [binary, "run", case, "--out", str(out)]
    for s in SETS:
        cmd += ["--set", s]
    print("bench_runs: " + " ".join(cmd), file=sys.stderr)
    with open(out.parent / (out.name + ".log"), "w") as log:
        subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=False)
    return json.load(open(out / "summary.json"))


def cost_row(label, s, solve_s, f_ref, ratio_ref):
    wall = s["wall_s"]
    ms = lambda k: 1e3 * (s.get(k) or 0.0)
    return (f"| {label} | {s['steps']} | {s.get('linear_solves', 0)} | {s.get('residual_assemblies', 0)} "
            f"| {s.get('jacobian_assemblies', 0)} | {ms('fluid_s_per_step'):.2f} | {ms('coupling_s_per_step'):.3f} "
            f"| {ms('membrane_s_per_step'):.2f} | {ms('output_s_per_step'):.3f} | {wall:.1f} | {1e3 * solve_s:.2f} "
            f"| {wall / solve_s:.0f} | {s.get('mobility_f', float('nan')):.6f} ({s.get('mobility_f', 0) / f_ref - 1:+.1e}) "
            f"| {s.get('dp_max_over_dpc', float('nan')):.5f} ({s.get('dp_max_over_dpc', 0) / ratio_ref - 1:+.1e}) |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/release/capflow")
    ap.add_argument("--bench", required=True, help="capflow bench --json output with the 27x243 and 29x261 meshes")
    ap.add_argument("--out", default="target/bench")
    a = ap.parse_args()
    solves = back_solves(a.bench)
    rows = []
    for label, case, mesh, f_ref, ratio_ref in RUNS:
        if mesh not in solves:
            sys.exit(f"bench_runs: {a.bench} has no back-solve at mesh {mesh}: run capflow bench --mesh {mesh}")
        s = run(a.bin, case, pathlib.Path(a.out) / pathlib.Path(case).stem)
        rows.append(cost_row(label, s, solves[mesh], f_ref, ratio_ref))
    print("### Whole runs in back-solve units (thesis meshes, error-controlled Δt, 1 rank)")
    print()
    print("`capflow run CASE --set time.tolerance=1e-3 --set 'time.membrane_update=\"semi-implicit\"'`, "
          "one run each beside nothing else; f and ΔPmax/ΔPc against the fixed Δt = 1e-4 s runs of docs/results.md.")
    print()
    print("| case | steps | linear solves | residuals | Jacobians | fluid (ms/step) | coupling (ms/step) "
          "| membrane (ms/step) | output (ms/step) | wall (s) | back-solve (ms) | wall / back-solve | f (against fixed) "
          "| ΔPmax/ΔPc (against fixed) |")
    print("|" + "---|" * 14)
    print("\n".join(rows))


if __name__ == "__main__":
    main()
