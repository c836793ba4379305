#!/usr/bin/env bash
# MUMPS LU against the Schur-complement fieldsplit (BoomerAMG on the velocity block, the pressure
# mass matrix for S) on the steady single-phase constricted channel, one mesh after another.
# Prints one markdown row per mesh and solver: dofs, Newton iterations, FGMRES iterations per
# Newton iteration, solve wall time, whole-process wall time and peak memory (GNU time).
# Run it on an idle machine. Each solve's FGMRES residuals go to the run's log
# (target/bench/fieldsplit/MESH-npRANKS-fieldsplit.log: `grep -c KSP` shows the progress).
# Usage: scripts/bench_fieldsplit.sh [-n RANKS] [--max-its N] NEYxNEX...   (e.g. 54x486 108x972)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
ranks=1
max_its=10000
if [ "${1:-}" = "-n" ]; then ranks=$2; shift 2; fi
if [ "${1:-}" = "--max-its" ]; then max_its=$2; shift 2; fi
[ $# -gt 0 ] || { echo "usage: scripts/bench_fieldsplit.sh [-n RANKS] [--max-its N] NEYxNEX..." >&2; exit 2; }
cargo build --release --bins
bin=target/release/capflow
fieldsplit=(-ksp_type fgmres -ksp_gmres_restart 200 -ksp_rtol 1e-6 -pc_type fieldsplit
  -pc_fieldsplit_type schur -pc_fieldsplit_schur_fact_type upper
  -fieldsplit_u_ksp_type preonly -fieldsplit_u_pc_type hypre -fieldsplit_u_pc_hypre_type boomeramg
  -fieldsplit_u_pc_hypre_boomeramg_coarsen_type HMIS -fieldsplit_u_pc_hypre_boomeramg_interp_type ext+i
  -fieldsplit_u_pc_hypre_boomeramg_strong_threshold 0.5
  -fieldsplit_p_ksp_type preonly -fieldsplit_p_pc_type jacobi -ksp_converged_reason
  -ksp_monitor -ksp_max_it "$max_its")
out=target/bench/fieldsplit
mkdir -p $out
launch=()
[ "$ranks" = 1 ] || launch=(mpirun -n "$ranks" --bind-to none)
echo "| mesh | ranks | solver | dofs | Newton its | FGMRES its per Newton it | solve (s) | process (s) | peak memory per rank (GB) | ΔPc (Pa) |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for mesh in "$@"; do
  ney=${mesh%x*}; nex=${mesh#*x}
  for solver in mumps fieldsplit; do
    opts=()
    [ $solver = mumps ] || opts=("${fieldsplit[@]}")
    log=$out/$mesh-np$ranks-$solver.log
    /usr/bin/time -f "time: %e s %M kB" "${launch[@]}" $bin run cases/constricted_channel.toml \
      --set capsule=none --set time=none --set mesh.ney="$ney" --set mesh.nex="$nex" \
      --out "$out/$mesh-np$ranks-$solver" -- "${opts[@]}" > "$log" 2>&1 || { echo "| $mesh | $ranks | $solver | failed: see $log |"; continue; }
    python3 - "$log" "$mesh" "$ranks" "$solver" <<'PY'
import re, sys
log, mesh, ranks, solver = sys.argv[1:]
text = open(log).read()
dofs = re.search(r"(\d+) dofs", text).group(1)
m = re.search(r"ΔPc = (\S+) Pa.*\((\d+) Newton its, ([\d.]+) s\)", text)
its = [int(i) for i in re.findall(r"CONVERGED_\w+ iterations (\d+)", text)]
wall, kb = re.findall(r"time: ([\d.]+) s (\d+) kB", text)[-1]
span = f"{min(its)}–{max(its)}" if its else "–"
print(f"| {mesh} | {ranks} | {solver} | {int(dofs):,} | {m.group(2)} | {span} | {m.group(3)} | {wall} | {int(kb) / 1e6:.2f} | {m.group(1)} |".replace(",", " "))
PY
  done
done
