#!/usr/bin/env bash
# Installs toolsynth into ./.venv (CPU PyTorch, MuJoCo, headless Mesa GL) on a Debian-like machine.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! python3 -c "import ctypes.util, sys; sys.exit(0 if ctypes.util.find_library('EGL') or ctypes.util.find_library('OSMesa') else 1)"; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && apt-get install -y -qq libegl1 libgl1 libosmesa6 >/dev/null
  else
    echo "toolsynth needs a headless OpenGL library: install libegl1 (or libosmesa6)" >&2
  fi
fi
[ -d .venv ] || python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
# The CPU build of PyTorch first: a plain `torch` requirement could pull a multi-GB CUDA build.
python -m pip install -q "torch==2.13.0"
python -m pip install -q -c scripts/constraints.txt -e ".[test]"
