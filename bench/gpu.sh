#!/usr/bin/env bash
# The GPU path: install the CUDA builds (torch, gsplat, Open3D's CUDA wheel) into their own venv, then map
# ICL-NUIM living room 1 with gsplat optimising online during ingest and write the CLI's metrics.json.
#
#   bench/gpu.sh                         # default: ../shared/data/icl_livingroom1_micro, out/gpu/
#   DATA=/path/to/redwood OUT=out/gpu2 bench/gpu.sh
#   WHEELHOUSE=/path/to/wheels bench/gpu.sh   # offline machine: install from pre-downloaded wheels only
#
# Fails fast (exit 2, before installing anything) on a machine without an NVIDIA GPU; the CLI's
# `--device cuda` fails fast again (exit 2, ConfigError naming what is missing) if the installed torch
# sees no CUDA device or gsplat does not import. gsplat 1.5.3 from PyPI compiles its CUDA kernels on first
# use (needs nvcc from a CUDA toolkit matching torch's, and ninja): the first run spends minutes there.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="${DATA:-$ROOT/../shared/data/icl_livingroom1_micro}"
OUT="${OUT:-$ROOT/out/gpu}"
VENV="${VENV:-$ROOT/.venv-gpu}"
PYTHON="${PYTHON:-python3}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.13.0}"
TORCH_INDEX="${TORCH_INDEX:-https://download.pytorch.org/whl/cu128}"
GSPLAT_SPEC="${GSPLAT_SPEC:-gsplat==1.5.3}"
OPEN3D_SPEC="${OPEN3D_SPEC:-open3d==0.20.0}"   # the PyPI `open3d` wheel is the CUDA build; `open3d-cpu` is not
OPTIMISE_S="${OPTIMISE_S:-60}"

die() { echo "bench/gpu.sh: $*" >&2; exit 2; }

if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L >/dev/null 2>&1; then
    die "no NVIDIA GPU on this machine (nvidia-smi is missing or lists no device); nothing installed or run. The CPU path is 'cogreal map ... --preset icl'."
fi
[ -d "$DATA" ] || die "dataset $DATA is absent (set DATA=...)"
mkdir -p "$OUT"
nvidia-smi > "$OUT/nvidia-smi.txt" 2>&1 || true

PIP_SRC=()
if [ -n "${WHEELHOUSE:-}" ]; then
    PIP_SRC=(--no-index --find-links "$WHEELHOUSE")
fi
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
PY="$VENV/bin/python"
if [ -n "${WHEELHOUSE:-}" ]; then
    "$PY" -m pip install "${PIP_SRC[@]}" "$TORCH_SPEC"
else
    "$PY" -m pip install "$TORCH_SPEC" --index-url "$TORCH_INDEX"
fi
"$PY" -m pip install "${PIP_SRC[@]}" -e "$ROOT"
# the project depends on open3d-cpu (CI has no GPU); both wheels ship the `open3d` package: swap them
"$PY" -m pip uninstall -y open3d-cpu >/dev/null 2>&1 || true
"$PY" -m pip install "${PIP_SRC[@]}" "$OPEN3D_SPEC" "$GSPLAT_SPEC" ninja

"$PY" - <<'PY'
from mapper._device import probe_devices
print(probe_devices().model_dump_json(indent=2))
PY

cd "$ROOT"
START=$(date +%s)
# realtime: the paper's mode, gsplat optimising in its thread during ingest (SCHEDULE=recording: every view
# taken in with a fixed number of steps, the load-independent schedule the CPU numbers use)
"$PY" -m server.cli map "$DATA" --preset icl --pose-source external --device cuda \
    --schedule "${SCHEDULE:-realtime}" --optimise-seconds "$OPTIMISE_S" --no-progress --out "$OUT"
echo "wall $(( $(date +%s) - START )) s; metrics: $OUT/metrics.json"
