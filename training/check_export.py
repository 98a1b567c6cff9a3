"""Python-side self check of an exported model: metadata, ONNX I/O names and shapes, the native
blob beside it (lstm.bin holds the graph's weights, byte for byte), and a
replay of the parity fixture's standardized features through ONNX Runtime step by step against
PyTorch's outputs. The features themselves are checked by `adaptigrip check-model`, which
recomputes them from the fixture's raw force and position with the Rust front end (the one
implementation of the features) and compares the outputs. Exits non-zero on any mismatch.

    python check_export.py OUT_DIR/lstm.onnx [--fixture OUT_DIR/fixture.json] [--rtol 1e-4]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort

import common
import native_blob

REQUIRED_META = ["format", "model_file", "model_sha256", "feature_version", "features", "feature_mean", "feature_std", "inputs",
                 "outputs", "architecture", "parameters", "training", "dataset", "validation",
                 "onnx", "stiffness_bounds_n_per_mm"]


def check(onnx_path, fixture_path, rtol):
    errors = []
    meta_path = os.path.splitext(onnx_path)[0] + ".json"
    with open(meta_path) as f:
        meta = json.load(f)
    for key in REQUIRED_META:
        if key not in meta:
            errors.append(f"metadata lacks {key!r}")
    if meta.get("format") != common.MODEL_FORMAT:
        errors.append(f"metadata format {meta.get('format')!r} != {common.MODEL_FORMAT!r}")
    if meta.get("feature_version") != common.FEATURE_VERSION:
        errors.append(f"feature_version {meta.get('feature_version')!r}")
    if meta.get("features") != common.FEATURES:
        errors.append(f"features {meta.get('features')!r}")
    for key in ("feature_mean", "feature_std"):
        v = meta.get(key, [])
        if len(v) != common.N_FEATURES or not all(isinstance(x, float) and math.isfinite(x) for x in v):
            errors.append(f"{key} must be {common.N_FEATURES} finite floats: {v!r}")
    # The ranges the Rust loaders accept (crates/estimators/src/lstm_features.rs).
    if not all(isinstance(m, float) and abs(m) <= common.FEATURE_MEAN_LIMIT
               for m in meta.get("feature_mean", [0.0])):
        errors.append(f"feature_mean must be within [-{common.FEATURE_MEAN_LIMIT}, {common.FEATURE_MEAN_LIMIT}]")
    lo, hi = common.FEATURE_STD_RANGE
    if not all(isinstance(s, float) and lo <= s <= hi for s in meta.get("feature_std", [1.0])):
        errors.append(f"feature_std must be within [{lo}, {hi}]")
    if meta.get("model_file") != os.path.basename(onnx_path):
        errors.append(f"metadata model_file {meta.get('model_file')!r} is not {os.path.basename(onnx_path)!r}")
    if meta.get("stiffness_bounds_n_per_mm") != common.STIFFNESS_BOUNDS:
        errors.append(f"stiffness_bounds_n_per_mm {meta.get('stiffness_bounds_n_per_mm')!r}")
    sha = common.sha256_file(onnx_path)
    if meta.get("model_sha256") != sha:
        errors.append("metadata model_sha256 differs from the model file")

    m = onnx.load(onnx_path)
    onnx.checker.check_model(m, full_check=True)
    if m.ir_version != meta["onnx"]["ir_version"] or m.ir_version > 13:
        errors.append(f"IR version {m.ir_version} (metadata {meta['onnx']['ir_version']}, ORT 1.31 reads <= 13)")
    opsets = {o.domain: o.version for o in m.opset_import}
    if opsets.get("", opsets.get("ai.onnx")) != meta["onnx"]["opset"]:
        errors.append(f"opset {opsets} != metadata {meta['onnx']['opset']}")

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    L, H = meta["architecture"]["layers"], meta["architecture"]["hidden"]
    want_state = [L, 1, H]
    got_in = {i.name: (i.shape, i.type) for i in sess.get_inputs()}
    got_out = {o.name: (o.shape, o.type) for o in sess.get_outputs()}
    for name, shape in meta["inputs"].items():
        if got_in.get(name) != (shape, "tensor(float)"):
            errors.append(f"input {name}: model has {got_in.get(name)}, metadata {shape}")
    for name, shape in meta["outputs"].items():
        if got_out.get(name) != (shape, "tensor(float)"):
            errors.append(f"output {name}: model has {got_out.get(name)}, metadata {shape}")
    if list(got_in) != common.INPUT_NAMES or list(got_out) != common.OUTPUT_NAMES:
        errors.append(f"I/O names {list(got_in)} -> {list(got_out)}")
    if meta["inputs"].get("h0") != want_state or meta["outputs"].get("cn") != want_state:
        errors.append(f"state shape != {want_state}")
    # The native blob beside the model must hold the graph's weights (residual models).
    bin_path = os.path.splitext(onnx_path)[0] + ".bin"
    arch = meta["architecture"].get("arch")
    if arch in native_blob.HEADS:
        if not os.path.exists(bin_path):
            errors.append(f"{bin_path} missing (export.py writes it for residual and gated models)")
        else:
            with open(bin_path, "rb") as f:
                blob = f.read()
            outputs = native_blob.HEADS[arch][1]
            want = native_blob.blob_bytes(native_blob.tensors_from_onnx(m, L, H, outputs), meta, sha)
            if blob != want:
                errors.append(f"{bin_path} does not hold the weights of {onnx_path}")
    if errors:
        return errors, None

    with open(fixture_path) as f:
        fx = json.load(f)
    if fx["model_sha256"] != sha:
        errors.append(f"fixture was made for another model file (sha256 {fx['model_sha256'][:12]}..., "
                      f"this one {sha[:12]}...)")
    worst = 0.0
    for seq in fx["data"]:
        h = np.zeros(want_state, np.float32)
        c = np.zeros(want_state, np.float32)
        for t, (fo, xo, lsm, ref) in enumerate(zip(seq["force_n"], seq["position_mm"],
                                                    seq["lsm_n_per_mm"], seq["stiffness_n_per_mm"])):
            z = np.asarray(seq["features"][t], np.float32)
            k, h, c = sess.run(None, {"features": z.reshape(1, 1, -1),
                                      "lsm_n_per_mm": np.full((1, 1, 1), lsm, np.float32),
                                      "h0": h, "c0": c})
            k = float(k.reshape(()))
            b0, b1 = common.STIFFNESS_BOUNDS
            if not (b0 * (1 - 1e-6) <= k <= b1 * (1 + 1e-6)):
                errors.append(f"sequence {seq['index']} step {t}: output {k} outside {common.STIFFNESS_BOUNDS}")
            rel = abs(k - ref) / abs(ref)
            worst = max(worst, rel)
            if rel > rtol:
                errors.append(f"sequence {seq['index']} step {t}: ONNX {k} vs PyTorch {ref} (rel {rel:.3g})")
                break
    return errors, (worst, len(fx["data"]), fx["steps"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("--fixture", help="default: fixture.json beside the model")
    ap.add_argument("--rtol", type=float, default=1e-4)
    a = ap.parse_args()
    fixture = a.fixture or os.path.join(os.path.dirname(os.path.abspath(a.model)), "fixture.json")
    errors, stats = check(a.model, fixture, a.rtol)
    if errors:
        for e in errors:
            print(f"check_export: FAIL: {e}", file=sys.stderr)
        sys.exit(1)
    worst, n, steps = stats
    print(f"check_export: OK: {a.model}: metadata, I/O and {n} fixture sequences x {steps} steps "
          f"(max relative error {worst:.3g} <= {a.rtol})")


if __name__ == "__main__":
    main()
