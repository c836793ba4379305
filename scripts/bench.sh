#!/usr/bin/env bash
# Cost breakdown of the single-phase constricted channel at 27×243, 29×261 and 54×486 on 1 and
# 2 ranks, written into docs/performance.md between the `bench:begin` / `bench:end` markers.
# With --whole-run, also the thesis-mesh channel and capillary runs with error-controlled Δt,
# their per-step breakdown and their whole-run cost in back-solves of the same mesh measured
# here (scripts/bench_runs.py; about 10 minutes on 2 idle cores). Run it on an idle machine:
# the back-solve is memory-bound and slows 2-3× beside another run.
# Usage: scripts/bench.sh [--whole-run] [extra capflow bench args]
set -euo pipefail
cd "$(dirname "$0")/.."
whole=0
if [ "${1:-}" = "--whole-run" ]; then whole=1; shift; fi
if [ $whole = 1 ]; then scripts/setup.sh --test; else scripts/setup.sh; fi
source scripts/env.sh
cargo build --release --bins
bin=target/release/capflow
mkdir -p target/bench
$bin bench --mesh 27x243 --mesh 29x261 --mesh 54x486 --json target/bench/np1.json "$@" | tee target/bench/np1.md
mpirun -n 2 --bind-to none $bin bench --json target/bench/np2.json "$@" | tee target/bench/np2.md
blas_real=$(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3 2>/dev/null || echo "?")
{
  echo "<!-- bench:begin (written by scripts/bench.sh) -->"
  echo "Made by \`scripts/bench.sh\` on $(date -u +%Y-%m-%d), $(nproc --all) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)), BLAS: $blas_real,"
  echo "load average $(cut -d' ' -f1 /proc/loadavg) at the end."
  echo "Medians over repeated calls; the transient medians leave out the first step (it assembles and factors in both modes)."
  echo "\"step with reuse\" keeps the Jacobian and its MUMPS factorisation across Newton iterations and time steps;"
  echo "\"without reuse\" assembles and factors at every Newton iteration. Transient steps start from rest (the hardest phase)."
  echo
  echo "### 1 rank"
  echo
  grep '^|' target/bench/np1.md
  echo
  echo "### 2 ranks (\`mpirun -n 2\`)"
  echo
  grep '^|' target/bench/np2.md
  if [ $whole = 1 ]; then
    echo
    /usr/bin/python3 scripts/bench_runs.py --bin "$bin" --bench target/bench/np1.json --out target/bench
  fi
  echo "<!-- bench:end -->"
} > target/bench/section.md
/usr/bin/python3 - <<'PY'
import re
doc = open("docs/performance.md").read()
new = open("target/bench/section.md").read().rstrip("\n")
pat = re.compile(r"<!-- bench:begin.*?<!-- bench:end -->", re.S)
if not pat.search(doc):
    raise SystemExit("bench: docs/performance.md has no bench:begin/bench:end markers")
open("docs/performance.md", "w").write(pat.sub(lambda _: new, doc, count=1))
PY
echo "bench: wrote the bench section of docs/performance.md (target/bench/section.md)"
