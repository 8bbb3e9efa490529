#!/usr/bin/env bash
# Installs toolsynth into ./.venv (CPU PyTorch, MuJoCo, headless Mesa GL) on a Debian-like machine.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! python3 -c "import sys; sys.exit(sys.version_info < (3, 11))"; then
  echo "toolsynth needs Python >= 3.11 (its pinned numpy, scipy and mujoco do); python3 is $(python3 -V 2>&1)" >&2
  exit 1
fi
apt_missing=()
python3 -c "import ctypes.util, sys; sys.exit(not (ctypes.util.find_library('EGL') or ctypes.util.find_library('OSMesa')))" \
  || apt_missing+=(libegl1 libgl1 libosmesa6)
python3 -c "import ensurepip" 2>/dev/null || apt_missing+=(python3-venv)
if [ ${#apt_missing[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && apt-get install -y -qq "${apt_missing[@]}" >/dev/null
  else
    echo "toolsynth needs these system packages: ${apt_missing[*]} (a headless OpenGL library, python3's venv)" >&2
  fi
fi
# a .venv that a failed run left half made is made again
.venv/bin/python -m pip --version >/dev/null 2>&1 || { rm -rf .venv; python3 -m venv .venv; }
. .venv/bin/activate
python -m pip install -q --upgrade pip
# The CPU build of PyTorch first: a plain `torch` requirement could pull a multi-GB CUDA build. Its
# index is tried briefly and quietly (machines that cannot reach it use the registry or a local wheel):
# pip's retry warnings are shown only if the install fails.
pip_log=$(mktemp)
python -m pip install -qq --retries 1 --timeout 20 --extra-index-url https://download.pytorch.org/whl/cpu \
  "torch==2.13.0" 2>"$pip_log" || { cat "$pip_log" >&2; rm -f "$pip_log"; exit 1; }
rm -f "$pip_log"
python -m pip install -q -c scripts/constraints.txt -e ".[test]"
python -c "import torch; torch.version.cuda and print(f'note: a CUDA build of torch {torch.__version__} was installed; toolsynth runs on it, on the CPU too')"
