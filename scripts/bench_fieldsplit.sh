#!/usr/bin/env bash
# MUMPS LU against the Schur-complement fieldsplit (BoomerAMG on the velocity block of block size
# 2, the exact block inverse of the pressure mass matrix for S) on the steady single-phase
# constricted channel, one mesh after another. Prints one markdown row per mesh and solver: dofs,
# Newton iterations, FGMRES iterations per Newton iteration, the median over REPEATS runs of the
# solve wall time and of the whole-process wall time, and peak memory (GNU time).
# Run it on an idle machine. Each solve's FGMRES residuals go to the run's log
# (target/bench/fieldsplit/MESH-npRANKS-fieldsplit-K.log: `grep -c KSP` shows the progress).
# Usage: scripts/bench_fieldsplit.sh [-n RANKS] [-r REPEATS] [--max-its N] NEYxNEX...
#   (e.g. -r 3 27x243 54x486, then 108x972)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
ranks=1
max_its=10000
repeats=1
if [ "${1:-}" = "-n" ]; then ranks=$2; shift 2; fi
if [ "${1:-}" = "-r" ]; then repeats=$2; shift 2; fi
if [ "${1:-}" = "--max-its" ]; then max_its=$2; shift 2; fi
[ $# -gt 0 ] || { echo "usage: scripts/bench_fieldsplit.sh [-n RANKS] [-r REPEATS] [--max-its N] NEYxNEX..." >&2; exit 2; }
cargo build --release --bins
bin=target/release/capflow
fieldsplit=(-ksp_type fgmres -ksp_gmres_restart 200 -ksp_rtol 1e-6 -pc_type fieldsplit
  -pc_fieldsplit_type schur -pc_fieldsplit_schur_fact_type upper
  -fieldsplit_u_ksp_type preonly -fieldsplit_u_pc_type hypre -fieldsplit_u_pc_hypre_type boomeramg
  -fieldsplit_u_pc_hypre_boomeramg_coarsen_type HMIS -fieldsplit_u_pc_hypre_boomeramg_interp_type ext+i
  -fieldsplit_u_pc_hypre_boomeramg_strong_threshold 0.5
  -fieldsplit_p_ksp_type preonly -fieldsplit_p_pc_type pbjacobi -ksp_converged_reason
  -ksp_monitor -ksp_max_it "$max_its")
out=target/bench/fieldsplit
mkdir -p $out
launch=()
[ "$ranks" = 1 ] || launch=(mpirun -n "$ranks" --bind-to none)
echo "| mesh | ranks | solver | dofs | Newton its | FGMRES its per Newton it | median solve (s) | median process (s) | runs | peak memory per rank (GB) | ΔPc (Pa) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for mesh in "$@"; do
  ney=${mesh%x*}; nex=${mesh#*x}
  for solver in mumps fieldsplit; do
    opts=()
    [ $solver = mumps ] || opts=("${fieldsplit[@]}")
    logs=()
    for k in $(seq "$repeats"); do
      log=$out/$mesh-np$ranks-$solver-$k.log
      /usr/bin/time -f "time: %e s %M kB" "${launch[@]}" $bin run cases/constricted_channel.toml \
        --set capsule=none --set time=none --set mesh.ney="$ney" --set mesh.nex="$nex" \
        --out "$out/$mesh-np$ranks-$solver" -- "${opts[@]}" > "$log" 2>&1 && logs+=("$log") || break
    done
    [ ${#logs[@]} = "$repeats" ] || { echo "| $mesh | $ranks | $solver | failed: see $log |"; continue; }
    python3 - "$mesh" "$ranks" "$solver" "${logs[@]}" <<'PY'
import re, statistics, sys
mesh, ranks, solver, *logs = sys.argv[1:]
texts = [open(log).read() for log in logs]
text = texts[0]
dofs = re.search(r"(\d+) dofs", text).group(1)
m = re.search(r"ΔPc = (\S+) Pa.*\((\d+) Newton its, ([\d.]+) s\)", text)
its = [int(i) for i in re.findall(r"CONVERGED_\w+ iterations (\d+)", text)]
solve = statistics.median(float(re.search(r"Newton its, ([\d.]+) s\)", t).group(1)) for t in texts)
times = [re.findall(r"time: ([\d.]+) s (\d+) kB", t)[-1] for t in texts]
wall = statistics.median(float(w) for w, _ in times)
kb = max(int(k) for _, k in times)
span = f"{min(its)}–{max(its)}" if its else "–"
print(f"| {mesh} | {ranks} | {solver} | {int(dofs):,} | {m.group(2)} | {span} | {solve:.2f} | {wall:.2f} | {len(texts)} | {kb / 1e6:.2f} | {m.group(1)} |".replace(",", " "))
PY
  done
done
