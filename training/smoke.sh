#!/usr/bin/env bash
# Smoke test of the whole training side: a tiny 1x8 network, 1 epoch on at most 48 train / 24 val
# sequences, export (lstm.onnx + lstm.json), parity fixture and check_export.py.
#   training/smoke.sh DATA_DIR OUT_DIR [extra train.py args]
# TRAIN_PROCS=N runs it as N data-parallel processes under torchrun and checks that it was.
set -euo pipefail
if [[ $# -lt 2 ]]; then echo "usage: $0 DATA_DIR OUT_DIR [train.py args...]" >&2; exit 2; fi
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
data="$1"; out="$2"; shift 2
venv="$("$here/setup_venv.sh" | tail -n 1)"
py="$venv/bin/python"
source "$here/launch.sh"
mkdir -p "$out"
"${launch[@]}" "$here/train.py" "$data" --out "$out" --arch residual --layers 1 --hidden 8 \
    --epochs 1 --train-limit 48 --val-limit 24 --fixture-sequences 3 --fixture-steps 300 \
    --quiet "$@" 2>&1 | tee "$out/train.log"
if [[ "$procs" -gt 1 ]] && ! grep -q "processes: $procs (gloo)" "$out/train.log"; then
    echo "smoke: not a $procs-process gloo run" >&2; exit 1
fi
"$py" "$here/check_export.py" "$out/lstm.onnx" --fixture "$out/fixture.json"
