#!/usr/bin/env bash
# The paper's PointNet recipe on one GPU in one call (Table III: 500 epochs, 2,048 points, AMP, 1 x 4 folds;
# PointNet, then PointNet-TL pre-trained on the PSB's four other categories), run folders under $OUT.
#   python scripts/gpu_check.py prepare --pointnet   # here, where the PSB is: packs the clouds, copies Hydra
#   scripts/gpu_pointnet.sh                          # there (carry .cache/gpu_check); --dry-run: tiny, on the CPU
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY="${PYTHON:-python}"
exec "$PY" scripts/gpu_check.py pointnet "$@"
