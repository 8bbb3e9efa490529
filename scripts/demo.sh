#!/usr/bin/env bash
# Installs toolsynth and runs the demo on shipped defaults into ./toolsynth-demo.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
. .venv/bin/activate
toolsynth demo --out toolsynth-demo
echo "open toolsynth-demo/report.md"
