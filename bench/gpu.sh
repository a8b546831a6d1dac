#!/usr/bin/env bash
# The renderer on a GPU: 1280x720 with shadows on EGL with an NVIDIA device; prints FPS and GPU memory as JSON
# (bench/gpu_render.py, one EGL device at a time until one is NVIDIA's). On a machine without an NVIDIA device it
# says so in one line and exits 0: the figure is left to be measured where there is one.
#
#   bash bench/gpu.sh [SECONDS]      (PYTHONPATH defaults to this checkout's services/)
set -uo pipefail
seconds="${1:-10}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L 2>/dev/null | grep -q '^GPU '; then
  echo "bench/gpu.sh: no NVIDIA device here (nvidia-smi lists none); nothing measured"
  exit 0
fi
export PYTHONPATH="${PYTHONPATH:-$here/services}" PEGTWIN_GL=egl PYOPENGL_PLATFORM=egl
for device in 0 1 2 3 4 5 6 7; do
  out="$(EGL_DEVICE_ID=$device python3 "$here/bench/gpu_render.py" --seconds "$seconds" 2>"${TMPDIR:-/tmp}/gpu-bench.err")"
  code=$?
  if [ "$code" -eq 0 ]; then
    echo "$out"
    exit 0
  fi
  if [ "$code" -eq 4 ]; then
    break
  fi
  if [ "$code" -ne 3 ]; then
    echo "bench/gpu.sh: EGL device $device failed (exit $code): $(tail -n 3 "${TMPDIR:-/tmp}/gpu-bench.err")" >&2
    exit "$code"
  fi
done
echo "bench/gpu.sh: nvidia-smi lists a GPU but no EGL device renders on it; nothing measured"
exit 0
