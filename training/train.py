"""Train the adaptigrip LSTM stiffness estimator on an `adaptigrip-dataset-v3` (or v2) directory.

    python train.py DATA_DIR --out OUT_DIR [--arch gated|residual|paper] [--layers L] [--hidden H]
                    [--epochs N] [--lr LR] [--batch 24] [--max-minutes M] [--device auto|cpu|cuda]

    torchrun --nproc_per_node N train.py DATA_DIR --out OUT_DIR ...   (data parallel)

The same script runs on one CPU, on one GPU (`--device auto` picks CUDA when it is there), and
under torchrun with DistributedDataParallel: gloo on CPU, nccl on GPUs, one process per GPU.
Each process takes its share of every epoch's batches (--batch is per process, so the global
batch is N x --batch; scale --lr with it if you change N); gradients are averaged across the
processes on every optimizer step, and rank 0 alone evaluates, checkpoints and exports.

Writes into OUT_DIR, updated after every epoch: history.json (per-epoch train/val loss),
loss_curve.svg, best.pt (best-by-validation checkpoint). At the end (unless --no-export) the best
checkpoint is exported: lstm.onnx, lstm.json (metadata), lstm.bin (native blob), fixture.json
(Rust parity fixture).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
import torch

import common
from common import eta_loss, eta_loss_np, eta_loss_of, log_eta, stability_penalty

ARCH_DEFAULTS = {
    # arch: (layers, hidden, lr)
    "gated": (2, 64, 3e-3),
    "residual": (2, 64, 3e-3),
    "paper": (5, 512, 1e-4),
}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data_dir")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--arch", choices=sorted(ARCH_DEFAULTS), default="gated")
    ap.add_argument("--layers", type=int, help="LSTM layers (residual 2, paper 5)")
    ap.add_argument("--hidden", type=int, help="LSTM hidden size (residual 64, paper 512)")
    ap.add_argument("--residual-bound", type=float, default=4.0,
                    help="residual, gated: |ln k - ln k_E| <= this before the clamp (default 4)")
    ap.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                    help="auto: CUDA if available (one GPU per process under torchrun), else CPU")
    ap.add_argument("--epochs", type=int, default=300)
    ap.add_argument("--lr", type=float, help="Adam learning rate (residual 3e-3, paper 1e-4)")
    ap.add_argument("--lr-final", type=float, default=0.05,
                    help="cosine decay of the lr to this fraction of --lr at the end of the "
                         "run (the last epoch, or --max-minutes if that comes first); "
                         "1 = constant (default 0.05)")
    ap.add_argument("--batch", type=int, default=24)
    ap.add_argument("--chunk", type=int, default=0,
                    help="truncated BPTT: steps per optimizer step, state carried across chunks "
                         "of a sequence (0 = whole sequence, the default)")
    ap.add_argument("--stability-weight", type=float, default=0.0,
                    help="add this times the stability penalty (ln eta outside the PI's "
                         "stability interval (0.634, 2.366) narrowed by --stability-margin) "
                         "to the training objective; 0 = the paper's loss alone (default). "
                         "Validation and checkpoint choice always use the paper's loss")
    ap.add_argument("--stability-margin", type=float, default=0.15,
                    help="ln-units by which the stability interval is narrowed at both ends "
                         "(default 0.15: eta in (0.74, 2.04))")
    ap.add_argument("--clip", type=float, default=1.0, help="gradient norm clip (default 1)")
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="stop training after this wall time (checked after every batch)")
    ap.add_argument("--train-limit", type=int, default=None, help="use the first N train sequences")
    ap.add_argument("--val-limit", type=int, default=None, help="use the first N val sequences")
    ap.add_argument("--val-batch", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init", metavar="CKPT", default=None,
                    help="start from this best.pt (same architecture) and keep its input "
                         "normalization: fine-tuning, e.g. on noisy data after a clean run")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads per process")
    ap.add_argument("--no-export", action="store_true")
    ap.add_argument("--fixture-sequences", type=int, default=3)
    ap.add_argument("--fixture-steps", type=int, default=300)
    ap.add_argument("--quiet", action="store_true", help="no per-batch progress")
    a = ap.parse_args(argv)
    if not (math.isfinite(a.stability_weight) and a.stability_weight >= 0.0):
        ap.error(f"--stability-weight must be a finite number >= 0, got {a.stability_weight}")
    half = common.ETA_STABLE_LN_HALF_WIDTH
    if not (math.isfinite(a.stability_margin) and 0.0 <= a.stability_margin < half):
        ap.error(f"--stability-margin must be in [0, {half:.3f}) (half the stability "
                 f"interval's width in ln units), got {a.stability_margin}")
    layers, hidden, lr = ARCH_DEFAULTS[a.arch]
    a.layers = a.layers or layers
    a.hidden = a.hidden or hidden
    a.lr = a.lr or lr
    return a


RANK = 0


def log(msg):
    if RANK == 0:
        print(msg, flush=True)


class Distributed:
    """The process group when run under torchrun (WORLD_SIZE set), else a single process."""

    def __init__(self, device_choice: str):
        import torch.distributed as dist
        self.dist = dist
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        cuda = torch.cuda.is_available() and device_choice != "cpu"
        if device_choice == "cuda" and not torch.cuda.is_available():
            sys.exit("train.py: --device cuda, but torch sees no CUDA device")
        self.device = torch.device(f"cuda:{self.local_rank}" if cuda else "cpu")
        if cuda:
            torch.cuda.set_device(self.device)
        self.backend = ("nccl" if cuda else "gloo") if self.world > 1 else None
        if self.world > 1:
            dist.init_process_group(backend=self.backend)

    @property
    def enabled(self) -> bool:
        return self.world > 1

    def all_min(self, flag: bool) -> bool:
        """True on every process iff it is true on all of them."""
        if not self.enabled:
            return flag
        t = torch.tensor([1.0 if flag else 0.0], device=self.device)
        self.dist.all_reduce(t, op=self.dist.ReduceOp.MIN)
        return bool(t.item() > 0.5)

    def all_max(self, value: float) -> float:
        """The largest of the processes' values, on every process."""
        if not self.enabled:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        self.dist.all_reduce(t, op=self.dist.ReduceOp.MAX)
        return float(t.item())

    def all_sum(self, values: list[float]) -> list[float]:
        if not self.enabled:
            return values
        t = torch.tensor(values, dtype=torch.float64, device=self.device)
        self.dist.all_reduce(t, op=self.dist.ReduceOp.SUM)
        return t.tolist()

    def barrier(self):
        if self.enabled:
            self.dist.barrier()

    def close(self):
        if self.enabled:
            self.dist.destroy_process_group()


@torch.no_grad()
def evaluate(model, z, lsm, k, batch, device):
    """Per-sequence mean loss over the steps, float64 [sequences]."""
    model.eval()
    per_seq = []
    for i in range(0, z.shape[0], batch):
        k_hat, _ = model(z[i:i + batch].to(device), lsm[i:i + batch].to(device))
        per_seq.append(eta_loss(k_hat, k[i:i + batch].to(device)).double().mean(dim=(1, 2)).cpu())
    model.train()
    return torch.cat(per_seq).numpy()


def plot_history(history, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history["epochs"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ep, [h["train_loss"] for h in history["epochs"]], label="train", marker=".")
    ax.plot(ep, [h["val_loss"] for h in history["epochs"]], label="validation", marker=".")
    lsm = history.get("lsm_val_mean_loss")
    if lsm is not None and math.isfinite(lsm) and lsm > 0:
        ax.axhline(lsm, color="gray", ls="--", lw=1, label=f"LSM input (val) {lsm:.3g}")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(r"mean loss  $\eta^2 + \eta^{-2} - 2$")
    a = history["args"]
    ax.set_title(f"{a['arch']} {a['layers']}x{a['hidden']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = path + ".tmp.svg"
    fig.savefig(tmp, format="svg")
    plt.close(fig)
    os.replace(tmp, path)


def main(argv=None):
    global RANK
    a = parse_args(argv)
    torch.set_num_threads(a.threads)
    # The same seed on every process: the same initial weights and the same epoch
    # permutations, of which each process takes its share.
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    dd = Distributed(a.device)
    RANK = dd.rank
    os.makedirs(a.out, exist_ok=True)
    t_start = time.monotonic()
    log(f"device: {dd.device}; processes: {dd.world}"
        f"{f' ({dd.backend})' if dd.enabled else ''}")

    manifest = common.load_manifest(a.data_dir)
    train = common.load_split(a.data_dir, "train", manifest).head(a.train_limit)
    val = common.load_split(a.data_dir, "val", manifest).head(a.val_limit)
    if train.sequences == 0 or val.sequences == 0:
        sys.exit("train.py: empty train or val split")
    init = torch.load(a.init, weights_only=False) if a.init else None
    if init is not None:
        # The network's first layer was trained on these statistics; re-standardizing with
        # the new data's would shift every input it has learned to read.
        mean = np.array(init["feature_mean"], dtype=np.float32)
        std = np.array(init["feature_std"], dtype=np.float32)
    else:
        mean, std = common.feature_stats(train)
    log(f"data: {a.data_dir}: train {train.sequences} x {train.steps}, val {val.sequences} x {val.steps}")
    log(f"feature mean {np.array2string(mean, precision=4)} std {np.array2string(std, precision=4)}")

    def tensors(split):
        z = torch.from_numpy(common.standardized_features(split, mean, std))
        lsm = torch.from_numpy(np.array(split.lsm_n_per_mm, dtype=np.float32)).unsqueeze(-1)
        k = torch.from_numpy(np.array(split.stiffness_n_per_mm, dtype=np.float32)).unsqueeze(-1)
        return z, lsm, k

    tz, tl, tk = tensors(train)
    vz, vl, vk = tensors(val)
    lsm_val = eta_loss_np(val.lsm_n_per_mm, val.stiffness_n_per_mm).mean(axis=1)
    lsm_train = eta_loss_np(train.lsm_n_per_mm, train.stiffness_n_per_mm).mean()
    log(f"LSM input: val mean loss {lsm_val.mean():.4g} var {lsm_val.var():.4g}; train mean {lsm_train:.4g}")

    kw = {"residual_bound": a.residual_bound} if a.arch in ("residual", "gated") else {}
    model = common.build_model(a.arch, a.layers, a.hidden, **kw)
    if init is not None:
        if init["architecture"] != model.architecture():
            sys.exit(f"train.py: --init {a.init} has architecture {init['architecture']}, "
                     f"not {model.architecture()}")
        model.load_state_dict(init["state_dict"])
        log(f"initialized from {a.init} (epoch {init['epoch']}, "
            f"val mean loss {init['validation']['mean_loss']:.4g} on its own data)")
    n_params = common.parameter_count(model)
    log(f"model: {a.arch} {a.layers}x{a.hidden}, {n_params} parameters")
    model.to(dd.device)
    core = model  # the module itself: what is evaluated, saved and exported
    if dd.enabled:
        from torch.nn.parallel import DistributedDataParallel
        model = DistributedDataParallel(
            model, device_ids=[dd.local_rank] if dd.device.type == "cuda" else None)
    opt = torch.optim.Adam(model.parameters(), lr=a.lr)

    def lr_at(progress):
        """Cosine from lr to lr * lr_final as the run's progress goes from 0 to 1."""
        frac = min(max(progress, 0.0), 1.0)
        return a.lr * (a.lr_final + (1 - a.lr_final) * 0.5 * (1 + math.cos(math.pi * frac)))

    def progress_at(epoch, batch, batches):
        """How far the run is: the larger of the epochs done and, with --max-minutes, the
        wall time used, so that a run cut by its time budget still ends at the final lr.
        The processes agree on the largest, so that their learning rates are the same."""
        p = (epoch + batch / batches) / a.epochs
        if deadline:
            p = max(p, (time.monotonic() - t_start) / (a.max_minutes * 60))
        return dd.all_max(p)

    history = {
        "args": vars(a),
        "parameters": n_params,
        "train_sequences": train.sequences,
        "val_sequences": val.sequences,
        "lsm_val_mean_loss": float(lsm_val.mean()),
        "lsm_val_var_loss": float(lsm_val.var()),
        "lsm_train_mean_loss": float(lsm_train),
        "epochs": [],
    }
    hist_path = os.path.join(a.out, "history.json")
    curve_path = os.path.join(a.out, "loss_curve.svg")
    ckpt_path = os.path.join(a.out, "best.pt")
    best = (math.inf, None)
    deadline = t_start + a.max_minutes * 60 if a.max_minutes else None
    stopped_early = False
    steps = train.steps
    chunk = a.chunk if 0 < a.chunk < steps else steps
    batch_times = []

    def training_info(epochs_run, best_epoch):
        return {
            "epochs_run": epochs_run,
            "epochs_requested": a.epochs,
            "stopped_by_max_minutes": stopped_early,
            "lr": a.lr,
            "lr_final_fraction": a.lr_final,
            "lr_schedule": "cosine per batch over max(epochs done, wall time / max-minutes)",
            "batch": a.batch,
            "chunk": chunk,
            "grad_clip": a.clip,
            "objective": "eta loss" if a.stability_weight == 0.0 else
                         f"eta loss + {a.stability_weight} * stability penalty "
                         f"(margin {a.stability_margin})",
            "optimizer": "Adam",
            "wall_time_s": time.monotonic() - t_start,
            "seed": a.seed,
            "best_epoch": best_epoch,
            "train_sequences": int(train.sequences),
            "mean_batch_s": float(np.mean(batch_times)) if batch_times else None,
            "threads": a.threads,
            "device": str(dd.device),
            "processes": dd.world,
            "backend": dd.backend,
            "global_batch": a.batch * dd.world,
            "initialized_from": None if init is None else {
                "checkpoint": os.path.abspath(a.init),
                "data_dir": init.get("data_dir"),
                "epoch": init["epoch"],
                "validation": init["validation"],
                "training": init["training"],
            },
            "torch": torch.__version__,
        }

    lr_now = a.lr
    for epoch in range(a.epochs):
        t_ep = time.monotonic()
        perm = rng.permutation(train.sequences)
        total, count, nonfinite = 0.0, 0, 0
        # Every process runs the same number of batches (DDP synchronises each backward
        # pass), so the global batches are cut to a multiple of the process count.
        n_global = (len(perm) + a.batch - 1) // a.batch
        n_batches = max(1, n_global // dd.world) if dd.enabled else n_global
        for bi in range(n_batches):
            tb = time.monotonic()
            lr_now = lr_at(progress_at(epoch, bi, n_batches))
            for group in opt.param_groups:
                group["lr"] = lr_now
            g = bi * dd.world + dd.rank
            idx = torch.from_numpy(np.sort(perm[g * a.batch:(g + 1) * a.batch]))
            z, lsm, k = (t[idx].to(dd.device) for t in (tz, tl, tk))
            state = None
            for c0 in range(0, steps, chunk):
                c1 = min(steps, c0 + chunk)
                k_hat, state = model(z[:, c0:c1], lsm[:, c0:c1], state)
                le = log_eta(k_hat, k[:, c0:c1])
                loss = eta_loss_of(le).mean()
                if a.stability_weight > 0.0:
                    loss = loss + a.stability_weight * stability_penalty(
                        le, a.stability_margin).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                state = tuple(s.detach() for s in state)
                # Skip the step on every process if any saw a non-finite loss, so the
                # replicas never diverge.
                if not dd.all_min(bool(torch.isfinite(loss))):
                    nonfinite += 1
                    continue
                torch.nn.utils.clip_grad_norm_(model.parameters(), a.clip)
                opt.step()
                w = len(idx) * (c1 - c0)
                total += loss.item() * w
                count += w
            batch_times.append(time.monotonic() - tb)
            if not a.quiet and (bi % 20 == 0 or bi == n_batches - 1):
                log(f"  epoch {epoch + 1} batch {bi + 1}/{n_batches} loss {loss.item():.4g} "
                    f"({batch_times[-1]:.2f} s/batch)")
            # Every process stops at the same batch.
            if deadline and not dd.all_min(time.monotonic() <= deadline):
                stopped_early = True
                break
        total, count = dd.all_sum([total, float(count)])
        train_loss = total / max(count, 1)
        t_val = time.monotonic()
        if dd.rank != 0:
            dd.barrier()
            if stopped_early:
                break
            continue
        per_seq = evaluate(core, vz, vl, vk, a.val_batch, dd.device)
        val_mean, val_var = float(per_seq.mean()), float(per_seq.var())
        rec = {
            "epoch": epoch + 1,
            "train_loss": train_loss,
            "val_loss": val_mean,
            "val_var": val_var,
            "lr": lr_now,
            "epoch_s": t_val - t_ep,
            "val_s": time.monotonic() - t_val,
            "wall_s": time.monotonic() - t_start,
            "batches": bi + 1,
            "nonfinite_batches": nonfinite,
        }
        if stopped_early:
            rec["partial"] = True
        history["epochs"].append(rec)
        improved = math.isfinite(val_mean) and val_mean < best[0]
        if improved:
            best = (val_mean, epoch + 1)
            torch.save({
                "state_dict": {k: v.cpu() for k, v in core.state_dict().items()},
                "architecture": core.architecture(),
                "feature_mean": mean.tolist(),
                "feature_std": std.tolist(),
                "manifest": manifest,
                "data_dir": os.path.abspath(a.data_dir),
                "parameters": n_params,
                "epoch": epoch + 1,
                "training": training_info(epoch + 1, epoch + 1),
                "validation": {
                    "mean_loss": val_mean,
                    "var_loss": val_var,
                    "sequences": int(val.sequences),
                    "lsm_mean_loss": float(lsm_val.mean()),
                    "lsm_var_loss": float(lsm_val.var()),
                },
            }, ckpt_path + ".tmp")
            os.replace(ckpt_path + ".tmp", ckpt_path)
        history["best_epoch"] = best[1]
        history["best_val_loss"] = best[0]
        common.write_json(hist_path, history)
        plot_history(history, curve_path)
        log(f"epoch {epoch + 1}/{a.epochs}: train {train_loss:.4g} val {val_mean:.4g} "
            f"(var {val_var:.4g}) lr {lr_now:.3g} {rec['epoch_s']:.1f}+{rec['val_s']:.1f} s"
            f"{' *' if improved else ''}")
        dd.barrier()
        if stopped_early:
            log(f"stopping: --max-minutes {a.max_minutes} reached")
            break

    if dd.rank != 0:
        dd.close()
        return
    wall = time.monotonic() - t_start
    if best[1] is None:
        sys.exit("train.py: no finite validation loss; nothing saved")
    ckpt = torch.load(ckpt_path, weights_only=False)
    ckpt["training"] = training_info(len(history["epochs"]), best[1])
    torch.save(ckpt, ckpt_path)
    history["wall_time_s"] = wall
    history["mean_batch_s"] = ckpt["training"]["mean_batch_s"]
    common.write_json(hist_path, history)
    log(f"best epoch {best[1]}: val mean loss {best[0]:.4g}; wall {wall:.1f} s; "
        f"mean {ckpt['training']['mean_batch_s']:.3f} s per batch of {a.batch}")

    if not a.no_export:
        import export
        onnx_path = os.path.join(a.out, "lstm.onnx")
        export.export_checkpoint(ckpt_path, onnx_path, data_dir=a.data_dir)
        export.write_fixture(ckpt_path, onnx_path, os.path.join(a.out, "fixture.json"),
                             a.data_dir, a.fixture_sequences, a.fixture_steps)
    dd.close()


if __name__ == "__main__":
    main()
