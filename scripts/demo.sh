#!/usr/bin/env bash
# Quick start: install what a run needs when it is missing (scripts/setup.sh, without the test
# packages), build, run the default scene (cases/constricted_channel_coarse.toml), say where
# the output is.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
cargo build --release --bins
./target/release/capflow run --out out/default "$@"
echo
echo "demo: output in $PWD/out/default (summary.json, series.csv, fields.xdmf + fields.h5 for ParaView)"
