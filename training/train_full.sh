#!/usr/bin/env bash
# Train the shipped-default estimator and export it.
#   training/train_full.sh DATA_DIR OUT_DIR [extra train.py args, e.g. --epochs 10 --max-minutes 60]
# TRAIN_PROCS=N (default 1) runs N data-parallel processes under torchrun (gloo on CPU, nccl
# on GPUs); --batch is per process, so the global batch is N times it.
# Writes OUT_DIR/{lstm.onnx, lstm.json, fixture.json, loss_curve.svg, history.json, best.pt,
# train.log} and runs check_export.py on the result. Later arguments override the defaults.
set -euo pipefail
if [[ $# -lt 2 ]]; then echo "usage: $0 DATA_DIR OUT_DIR [train.py args...]" >&2; exit 2; fi
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
data="$1"; out="$2"; shift 2
venv="$("$here/setup_venv.sh" | tail -n 1)"
py="$venv/bin/python"
mkdir -p "$out"
source "$here/launch.sh"
"${launch[@]}" "$here/train.py" "$data" --out "$out" --arch gated --layers 2 --hidden 64 \
    --lr 3e-3 --lr-final 0.05 --batch 24 --chunk 500 --epochs 40 --seed 0 --quiet "$@" \
    2>&1 | tee "$out/train.log"
"$py" "$here/check_export.py" "$out/lstm.onnx" --fixture "$out/fixture.json"
