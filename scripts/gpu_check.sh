#!/usr/bin/env bash
# GPU check in one call: device tests + benchmarks (render, bish, segmenter, pointnet), JSON under $OUT.
#   scripts/gpu_check.sh                        # --device cuda, results in $OUT (default ./gpu_check_out)
#   scripts/gpu_check.sh --device cpu --dry-run # the same steps, tiny, on the CPU (tests/test_gpu_check.py)
# Installs nothing; PYTHONPATH is the repository. Build the procedural clouds first where trimesh exists:
#   python scripts/gpu_check.py prepare         # writes .cache/gpu_check/ (carry it to the GPU machine)
# See scripts/gpu_check.py for the steps and README.md ("GPU check") for the expected figures.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY="${PYTHON:-python}"
exec "$PY" scripts/gpu_check.py run "$@"
