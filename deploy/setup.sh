#!/usr/bin/env bash
# Install what pegtwin needs on a Debian/Ubuntu machine: system packages (when missing) and the package itself.
# Idempotent: a second run installs nothing new.
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive PIP_DISABLE_PIP_VERSION_CHECK=1
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"

# mosquitto (broker for the demo and the tests), Mesa for offscreen pyrender (EGL and OSMesa),
# Chromium for the browser test.
pkgs=(mosquitto libosmesa6 libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 chromium chromium-driver)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: apt-get install ${missing[*]}"
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
$PY -m pip install -q -e ".[test]"
# pyrender pins PyOpenGL 3.1.0, whose OSMesa binding is broken; 3.1.10 works (see shared notes).
$PY -m pip install -q --no-deps "PyOpenGL==3.1.10"
# Compile the numba kernels into numba's cache now, not at a service's first request.
$PY -m pegtwin.precompile
echo "setup: pegtwin $($PY -c 'import pegtwin; print(pegtwin.__version__)') installed"
