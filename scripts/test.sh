#!/usr/bin/env bash
# The test suite: installs what is missing (scripts/setup.sh --test: the run's packages plus
# ParaView/xvfb/Mesa for the render test, SLURM/munge, the project venv .venv), builds, runs
# unit and integration tests (the integration tests run capflow serially and under
# `mpirun -n 2`). Extra arguments go to the test binaries (e.g. a test name filter).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh --test
source scripts/env.sh
# the project's Python (numpy, matplotlib, scipy, openpnm) first on PATH for the scripts the
# tests start; pvpython embeds Debian's interpreter either way
export PATH="$PWD/.venv/bin:$PATH"
cargo build --release --bins
CAPFLOW_BIN="$PWD/target/release/capflow" cargo test --release --no-fail-fast -- --test-threads=1 "$@"
