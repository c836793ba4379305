#!/usr/bin/env bash
# Install what capflow needs on Debian 12 when it is missing.
#
#   scripts/setup.sh          what a run needs: PETSc 3.18 (with MUMPS), the OpenMPI HDF5, libclang
#                             for bindgen, pkg-config, OpenMPI and an optimised BLAS
#   scripts/setup.sh --test   also what the test suite needs: ParaView with pvpython and an X server
#                             for off-screen rendering (xvfb, xauth, the Mesa DRI driver), SLURM
#                             with munge, and the project's Python venv .venv (numpy, matplotlib,
#                             scipy, openpnm, pyamg) made from Debian's /usr/bin/python3
#
# Idempotent: packages already installed are not touched, a working .venv is kept, so a second
# call takes about a second. Runs as root, or through sudo otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
for arg in "$@"; do
  case "$arg" in
    --test) want_test=1 ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "setup: unknown argument '$arg' (allowed: --test)" >&2; exit 2 ;;
  esac
done

pkgs=(petsc-dev libhdf5-openmpi-dev libclang-dev pkg-config openmpi-bin libopenblas0-serial procps)
if [ "$want_test" -eq 1 ]; then
  # Rendering without a display: pvpython comes with python3-paraview; xvfb-run needs xauth and
  # pvpython needs the Mesa driver (without it: "vtkXOpenGLRenderWindow: bad X server connection").
  pkgs+=(paraview python3-paraview xvfb xauth libgl1-mesa-dri)
  # The SLURM sweep test: a one-node cluster started by the test itself.
  pkgs+=(slurm-wlm munge)
  # The project venv (Debian's python3 needs python3-venv for `-m venv` with pip).
  pkgs+=(python3 python3-venv)
fi

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

if [ "$want_test" -eq 1 ]; then
  # Debian's interpreter, not whatever python3 is first on PATH (pyenv, conda): the same Python
  # that pvpython embeds, and one whose venv pip installs from PyPI.
  sys_python=/usr/bin/python3
  venv_mods="numpy, matplotlib, scipy, openpnm, pyamg"
  if ! .venv/bin/python -c "import $venv_mods" >/dev/null 2>&1; then
    echo "setup: making the project venv .venv ($venv_mods)"
    [ -x .venv/bin/python ] || "$sys_python" -m venv .venv
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q numpy matplotlib scipy openpnm pyamg
    .venv/bin/python -c "import $venv_mods"
  fi
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install Rust (https://rustup.rs)" >&2
  exit 1
fi
