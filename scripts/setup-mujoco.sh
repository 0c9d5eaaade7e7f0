#!/usr/bin/env bash
# Make MuJoCo 3.17.0 usable from Rust (the `mujoco-rs` 7.0 crate) on a fresh Debian machine.
#
# What it does (idempotent: a second run changes nothing and only checks):
#   1. ensures a Python virtualenv at target/venv (python3 -m venv; installs Debian's python3-venv
#      first when the venv module is missing and we are root);
#   2. installs the PyPI wheel mujoco==3.17.0 into it unless that exact version is already there;
#      the wheel ships the shared library libmujoco.so.3.17.0 (and the C headers);
#   3. makes target/mujoco/lib/ with symlinks into the wheel:
#        libmujoco.so.3.17.0 -> <venv>/.../mujoco/libmujoco.so.3.17.0
#        libmujoco.so        -> libmujoco.so.3.17.0      (mujoco-rs links with -lmujoco)
#      and target/mujoco/include -> the wheel's C headers (handy for FFI work; not needed to build).
#
# The build then needs MUJOCO_DYNAMIC_LINK_DIR=<repo>/target/mujoco/lib (absolute). The workspace's
# .cargo/config.toml sets it; hw-driver's build.rs adds an rpath to that folder so test binaries and
# programs find libmujoco.so at run time without LD_LIBRARY_PATH.
#
# Usage: scripts/setup-mujoco.sh            (from anywhere; paths are relative to the repository)
# Env:   MUJOCO_VENV=/path/to/venv          use another virtualenv (default: <repo>/target/venv)
#        MUJOCO_LIB_DIR=/path/to/lib        put the symlinks elsewhere (default: <repo>/target/mujoco/lib)
# Note: both live under target/, so `cargo clean` removes them; run this script again afterwards.
set -euo pipefail

MUJOCO_VERSION=3.17.0
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${MUJOCO_VENV:-$repo/target/venv}
libdir=${MUJOCO_LIB_DIR:-$repo/target/mujoco/lib}

log() { printf 'setup-mujoco: %s\n' "$*" >&2; }

# 1. The virtualenv.
if [ ! -x "$venv/bin/python" ]; then
  if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      log "python3 venv module missing: installing python3-venv"
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
    else
      log "python3 has no venv/ensurepip module; install python3-venv"; exit 1
    fi
  fi
  log "creating virtualenv $venv"
  mkdir -p "$(dirname "$venv")"
  python3 -m venv "$venv"
fi

# 2. The wheel.
installed=$("$venv/bin/python" -c 'import importlib.metadata as m; print(m.version("mujoco"))' 2>/dev/null || true)
if [ "$installed" != "$MUJOCO_VERSION" ]; then
  log "installing mujoco==$MUJOCO_VERSION into $venv (found: ${installed:-none})"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "mujoco==$MUJOCO_VERSION"
fi

# Locate the package folder without importing it (import pulls numpy etc.; not needed here).
pkgdir=$("$venv/bin/python" - <<'PY'
import importlib.util, os, sys
spec = importlib.util.find_spec("mujoco")
if spec is None or not spec.submodule_search_locations:
    sys.exit("mujoco package not found in the virtualenv")
print(os.path.realpath(list(spec.submodule_search_locations)[0]))
PY
)
so="$pkgdir/libmujoco.so.$MUJOCO_VERSION"
if [ ! -f "$so" ]; then
  log "the wheel has no $so"; ls "$pkgdir" >&2; exit 1
fi

# 3. The link folder (symlinks only; re-pointed if the venv moved).
mkdir -p "$libdir"
ln -sfn "$so" "$libdir/libmujoco.so.$MUJOCO_VERSION"
ln -sfn "libmujoco.so.$MUJOCO_VERSION" "$libdir/libmujoco.so"
if [ -d "$pkgdir/include" ]; then
  ln -sfn "$pkgdir/include" "$(dirname "$libdir")/include"
fi

# Check that the library loads and is the right version.
got=$("$venv/bin/python" - "$libdir/libmujoco.so" <<'PY'
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1])
lib.mj_versionString.restype = ctypes.c_char_p
print(lib.mj_versionString().decode())
PY
)
if [ "$got" != "$MUJOCO_VERSION" ]; then
  log "$libdir/libmujoco.so reports version '$got', expected $MUJOCO_VERSION"; exit 1
fi
log "ok: MuJoCo $got at $libdir (export MUJOCO_DYNAMIC_LINK_DIR=$libdir if .cargo/config.toml does not)"
