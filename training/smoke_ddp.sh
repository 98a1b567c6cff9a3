#!/usr/bin/env bash
# Smoke test of data-parallel training: the smoke run of smoke.sh with the gated head under
# torchrun with two processes (DistributedDataParallel over gloo, on CPU), exported and
# checked as usual; the objective carries the stability penalty, so that path runs too.
#   training/smoke_ddp.sh DATA_DIR OUT_DIR
set -euo pipefail
if [[ $# -ne 2 ]]; then echo "usage: $0 DATA_DIR OUT_DIR" >&2; exit 2; fi
TRAIN_PROCS=2 exec "$(dirname "${BASH_SOURCE[0]}")/smoke.sh" "$1" "$2" \
    --arch gated --device cpu --threads 1 --batch 8 --stability-weight 5
