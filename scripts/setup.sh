#!/usr/bin/env bash
# Installs what a fresh Debian machine lacks for building, testing and running this project.
# Idempotent: every step checks first and does nothing when its part is already there.
#   - Debian packages: Ipopt 3.11 (coinor-libipopt-dev, MUMPS), pkg-config, OpenBLAS (serial; it
#     becomes the system libblas.so.3, which only Ipopt's MUMPS uses here)
#   - a Python virtualenv under target/venv with the test oracles (Pinocchio, numpy) and MuJoCo
set -euo pipefail
cd "$(dirname "$0")/.."

# libopenblas0-serial: the BLAS under Ipopt's MUMPS (one gait 0.38 -> 0.25 s against the reference BLAS).
APT_PACKAGES=(coinor-libipopt-dev pkg-config libopenblas0-serial)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

VENV=target/venv
PY_PACKAGES=("pin==4.1.0" "numpy" "mujoco==3.17.0")
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating the Python virtualenv $VENV"
  python3 -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c "import pinocchio, numpy, mujoco; assert pinocchio.__version__ == '4.1.0' and mujoco.__version__ == '3.17.0'" 2>/dev/null; then
  echo "setup: installing ${PY_PACKAGES[*]} into $VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check "${PY_PACKAGES[@]}"
fi

if [ -x scripts/setup-mujoco.sh ]; then
  scripts/setup-mujoco.sh
fi
