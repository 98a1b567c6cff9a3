"""Export a trained checkpoint (best.pt from train.py) to ONNX for single-step inference with
explicit recurrent state, write its metadata JSON beside it, the native LSTM's weights blob
(lstm.bin, for the Rust estimator without ONNX Runtime; see native_blob.py) for the residual
and gated architectures, and optionally a parity fixture.

    python export.py OUT_DIR/best.pt --out OUT_DIR/lstm.onnx [--data DATA_DIR]
                     [--fixture OUT_DIR/fixture.json --fixture-sequences 3 --fixture-steps 300]

ONNX I/O (fixed shapes, L layers, H hidden):
    inputs   features [1,1,13] f32, lsm_n_per_mm [1,1,1] f32, h0 [L,1,H] f32, c0 [L,1,H] f32
    outputs  stiffness_n_per_mm [1,1,1] f32, hn [L,1,H] f32, cn [L,1,H] f32
Start a sequence with h0 = c0 = 0 and feed hn/cn back as the next step's h0/c0.

The export is verified: onnx.checker, then ONNX Runtime run step by step over a whole validation
sequence (state fed back) against PyTorch's whole-sequence output, max relative error <= 1e-5.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

import numpy as np
import onnx
import onnxruntime as ort
import torch

import common
import native_blob

PARITY_RTOL = 1e-5


def load_checkpoint(path):
    ckpt = torch.load(path, weights_only=False, map_location="cpu")
    model = common.model_from_architecture(ckpt["architecture"])
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return ckpt, model


def io_shapes(layers, hidden):
    state = [layers, 1, hidden]
    return (
        {"features": [1, 1, common.N_FEATURES], "lsm_n_per_mm": [1, 1, 1], "h0": state, "c0": state},
        {"stiffness_n_per_mm": [1, 1, 1], "hn": state, "cn": state},
    )


def ort_session(path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


def ort_run_sequence(sess, z, lsm, layers, hidden):
    """Run the ONNX model one step at a time; z [T,F] f32, lsm [T] f32 -> k [T] f32."""
    h = np.zeros((layers, 1, hidden), np.float32)
    c = np.zeros((layers, 1, hidden), np.float32)
    out = np.empty(len(lsm), np.float32)
    for t in range(len(lsm)):
        k, h, c = sess.run(None, {
            "features": np.ascontiguousarray(z[t].reshape(1, 1, -1), dtype=np.float32),
            "lsm_n_per_mm": np.full((1, 1, 1), lsm[t], np.float32),
            "h0": h,
            "c0": c,
        })
        out[t] = k.reshape(())
    return out


def val_sequences(ckpt, data_dir, n, steps=None):
    """First n validation sequences: (split, standardized features [n, T, F] f32)."""
    manifest = common.load_manifest(data_dir)
    val = common.load_split(data_dir, "val", manifest).head(n)
    if steps is not None:
        val = val.first_steps(steps)
    z = common.standardized_features(val, np.asarray(ckpt["feature_mean"]), np.asarray(ckpt["feature_std"]))
    return val, z


def export_checkpoint(ckpt_path, onnx_path, data_dir=None, opset=common.ONNX_OPSET):
    ckpt, model = load_checkpoint(ckpt_path)
    arch = ckpt["architecture"]
    L, H = arch["layers"], arch["hidden"]
    step = common.StepModel(model).eval()
    args = (
        torch.zeros(1, 1, common.N_FEATURES),
        torch.ones(1, 1, 1),
        torch.zeros(L, 1, H),
        torch.zeros(L, 1, H),
    )
    os.makedirs(os.path.dirname(os.path.abspath(onnx_path)), exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(step, args, onnx_path, input_names=common.INPUT_NAMES,
                          output_names=common.OUTPUT_NAMES, opset_version=opset, dynamo=False,
                          do_constant_folding=True)
    m = onnx.load(onnx_path)
    m.ir_version = common.ONNX_IR_VERSION  # ONNX Runtime 1.31 reads IR <= 13
    m.producer_name = "adaptigrip-training"
    onnx.checker.check_model(m, full_check=True)
    onnx.save(m, onnx_path)

    inputs, outputs = io_shapes(L, H)
    sess = ort_session(onnx_path)
    got_in = {i.name: i.shape for i in sess.get_inputs()}
    got_out = {o.name: o.shape for o in sess.get_outputs()}
    if got_in != inputs or got_out != outputs:
        raise RuntimeError(f"ONNX I/O mismatch: inputs {got_in} outputs {got_out}")

    # Numerical parity over one whole validation sequence (or a random one without data).
    data_dir = data_dir or ckpt.get("data_dir")
    if data_dir and os.path.exists(os.path.join(data_dir, "manifest.json")):
        val, z = val_sequences(ckpt, data_dir, 1)
        z0, lsm0 = z[0], np.array(val.lsm_n_per_mm[0], np.float32)
        source = "first validation sequence"
    else:
        g = np.random.default_rng(0)
        T = 2000
        z0 = g.normal(size=(T, common.N_FEATURES)).astype(np.float32)
        lsm0 = np.exp(g.uniform(np.log(0.05), np.log(8), T)).astype(np.float32)
        source = "random sequence (no dataset found)"
    with torch.no_grad():
        ref, _ = model(torch.from_numpy(z0)[None], torch.from_numpy(lsm0)[None, :, None])
    ref = ref.numpy().reshape(-1)
    got = ort_run_sequence(sess, z0, lsm0, L, H)
    rel = float(np.max(np.abs(got.astype(np.float64) - ref) / np.abs(ref)))
    print(f"export: {onnx_path}: ONNX step-by-step vs PyTorch sequence over {len(ref)} steps "
          f"({source}): max relative error {rel:.3g}")
    if not rel <= PARITY_RTOL:
        raise RuntimeError(f"ONNX parity failed: max relative error {rel:.3g} > {PARITY_RTOL}")

    inputs, outputs = io_shapes(L, H)
    meta = {
        "format": common.MODEL_FORMAT,
        "model_file": os.path.basename(onnx_path),
        "model_sha256": common.sha256_file(onnx_path),
        "feature_version": common.FEATURE_VERSION,
        "features": common.FEATURES,
        "feature_mean": [float(v) for v in ckpt["feature_mean"]],
        "feature_std": [float(v) for v in ckpt["feature_std"]],
        "inputs": inputs,
        "outputs": outputs,
        "state": "h0 = c0 = 0 at the start of a sequence; feed hn, cn back as the next h0, c0",
        "architecture": arch,
        "parameters": int(ckpt["parameters"]),
        "training": ckpt.get("training", {"best_epoch": ckpt.get("epoch")}),
        "dataset": ckpt["manifest"],
        "validation": ckpt["validation"],
        "onnx": {
            "opset": opset,
            "ir_version": common.ONNX_IR_VERSION,
            "exporter": f"torch.onnx.export(dynamo=False), torch {torch.__version__}",
            "parity_max_rel_error": rel,
            "parity_steps": len(ref),
        },
        "stiffness_bounds_n_per_mm": common.STIFFNESS_BOUNDS,
    }
    meta_path = os.path.splitext(onnx_path)[0] + ".json"
    common.write_json(meta_path, meta)
    print(f"export: wrote {onnx_path} and {meta_path}")
    if arch["arch"] in native_blob.HEADS:
        bin_path = os.path.splitext(onnx_path)[0] + ".bin"
        tensors = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
        size = native_blob.write_blob(bin_path, tensors, meta, meta["model_sha256"])
        print(f"export: wrote {bin_path} ({size} bytes, the native LSTM's weights)")
    else:
        print(f"export: no native blob for the {arch['arch']} architecture (residual and gated only)")
    return meta


def write_fixture(ckpt_path, onnx_path, fixture_path, data_dir=None, sequences=3, steps=300):
    """Parity fixture for the Rust side: raw inputs of the first validation sequences and
    PyTorch's step-by-step output."""
    ckpt, model = load_checkpoint(ckpt_path)
    data_dir = data_dir or ckpt["data_dir"]
    L, H = ckpt["architecture"]["layers"], ckpt["architecture"]["hidden"]
    val, z = val_sequences(ckpt, data_dir, sequences, steps)
    step = common.StepModel(model).eval()
    seqs = []
    for s in range(val.sequences):
        h = torch.zeros(L, 1, H)
        c = torch.zeros(L, 1, H)
        out = []
        with torch.no_grad():
            for t in range(val.steps):
                k, h, c = step(torch.from_numpy(z[s, t]).view(1, 1, -1),
                               torch.tensor(float(val.lsm_n_per_mm[s, t])).view(1, 1, 1), h, c)
                out.append(float(k.reshape(())))
        seqs.append({
            "index": s,
            "force_n": [float(v) for v in val.force_n[s]],
            "position_mm": [float(v) for v in val.position_mm[s]],
            "lsm_n_per_mm": [float(v) for v in val.lsm_n_per_mm[s]],
            "stiffness_true_n_per_mm": [float(v) for v in val.stiffness_n_per_mm[s]],
            "features": [[float(v) for v in row] for row in z[s]],
            "stiffness_n_per_mm": out,
        })
    fixture = {
        "format": "adaptigrip-lstm-fixture-v1",
        "model_file": os.path.basename(onnx_path),
        "model_sha256": common.sha256_file(onnx_path),
        "feature_version": common.FEATURE_VERSION,
        "dataset_seed": ckpt["manifest"].get("seed"),
        "split": "val",
        "sequences": len(seqs),
        "steps": int(val.steps),
        "rtol": 1e-4,
        "note": "stiffness_n_per_mm is PyTorch's step-by-step output from h0 = c0 = 0; "
                "features are the float32 standardized inputs it was fed",
        "data": seqs,
    }
    common.write_json(fixture_path, fixture)
    print(f"export: wrote fixture {fixture_path} ({len(seqs)} sequences x {val.steps} steps)")
    return fixture


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--out", help="ONNX path (default: lstm.onnx beside the checkpoint)")
    ap.add_argument("--data", help="dataset dir (default: the one recorded in the checkpoint)")
    ap.add_argument("--opset", type=int, default=common.ONNX_OPSET)
    ap.add_argument("--fixture", help="also write a parity fixture JSON here")
    ap.add_argument("--fixture-sequences", type=int, default=3)
    ap.add_argument("--fixture-steps", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    out = a.out or os.path.join(os.path.dirname(os.path.abspath(a.checkpoint)), "lstm.onnx")
    try:
        export_checkpoint(a.checkpoint, out, a.data, a.opset)
        if a.fixture:
            write_fixture(a.checkpoint, out, a.fixture, a.data, a.fixture_sequences, a.fixture_steps)
    except RuntimeError as e:
        sys.exit(f"export.py: {e}")


if __name__ == "__main__":
    main()
