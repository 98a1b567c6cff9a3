# Sourced by the training scripts: sets `launch`, the command that runs train.py with the
# virtual environment's Python `py`: plain, or under torchrun with TRAIN_PROCS (default 1)
# data-parallel processes (gloo on CPU, nccl on GPUs).
procs="${TRAIN_PROCS:-1}"
if [[ "$procs" -gt 1 ]]; then
    launch=("$py" -m torch.distributed.run --standalone --nproc_per_node "$procs")
else
    launch=("$py")
fi
