#!/usr/bin/env bash
# Smoke test of data-parallel training: the smoke run of smoke.sh under torchrun with two
# processes (DistributedDataParallel over gloo, on CPU), exported and checked as usual.
#   training/smoke_ddp.sh DATA_DIR OUT_DIR
set -euo pipefail
if [[ $# -ne 2 ]]; then echo "usage: $0 DATA_DIR OUT_DIR" >&2; exit 2; fi
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
data="$1"; out="$2"
venv="$("$here/setup_venv.sh" | tail -n 1)"
py="$venv/bin/python"
mkdir -p "$out"
"$py" -m torch.distributed.run --standalone --nproc_per_node 2 "$here/train.py" "$data" \
    --out "$out" --device cpu --threads 1 --layers 1 --hidden 8 --epochs 1 --batch 8 \
    --train-limit 48 --val-limit 24 --fixture-sequences 3 --fixture-steps 300 --quiet \
    2>&1 | tee "$out/train.log"
grep -q "processes: 2 (gloo)" "$out/train.log" || { echo "smoke_ddp: not a 2-process gloo run" >&2; exit 1; }
"$py" "$here/check_export.py" "$out/lstm.onnx" --fixture "$out/fixture.json"
