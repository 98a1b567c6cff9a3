"""The native LSTM's weights blob (`lstm.bin`), written from PyTorch parameters.

The format is documented in crates/estimators/src/native_lstm.rs (format_version 2); this writer
produces the same bytes as `adaptigrip export-native` does from the exported ONNX graph. Needs
only numpy and the standard library, so it can be checked without torch.

Layout (little-endian): a 416-byte header, then the f32 weights in PyTorch's names and layouts
(per layer l: lstm.weight_ih_l{l}, lstm.weight_hh_l{l}, lstm.bias_ih_l{l}, lstm.bias_hh_l{l};
then fc.weight, fc.bias), then the CRC-32 (zlib's) of everything before it.
"""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

MAGIC = b"ADGLSTM\0"
FORMAT_VERSION = 2
# The output heads by `architecture.arch`: blob code and FC outputs.
HEADS = {"residual": (1, 1), "gated": (2, 3)}
HEADER_LEN = 416
MAX_FEATURES = 16


def tensor_names(layers: int) -> list[str]:
    """The PyTorch parameter names, in blob order."""
    names = []
    for l in range(layers):
        names += [f"lstm.weight_ih_l{l}", f"lstm.weight_hh_l{l}", f"lstm.bias_ih_l{l}",
                  f"lstm.bias_hh_l{l}"]
    return names + ["fc.weight", "fc.bias"]


def expected_shapes(inputs: int, layers: int, hidden: int, outputs: int) -> dict[str, tuple[int, ...]]:
    shapes = {}
    for l in range(layers):
        n = inputs if l == 0 else hidden
        shapes[f"lstm.weight_ih_l{l}"] = (4 * hidden, n)
        shapes[f"lstm.weight_hh_l{l}"] = (4 * hidden, hidden)
        shapes[f"lstm.bias_ih_l{l}"] = (4 * hidden,)
        shapes[f"lstm.bias_hh_l{l}"] = (4 * hidden,)
    shapes["fc.weight"] = (outputs, hidden)
    shapes["fc.bias"] = (outputs,)
    return shapes


def blob_bytes(tensors: dict, meta: dict, source_sha256: str | None) -> bytes:
    """The blob of a residual or gated model.

    tensors: PyTorch parameter name -> array (the model's state_dict as numpy);
    meta: the model metadata (lstm.json's fields: architecture, feature_mean, feature_std,
    stiffness_bounds_n_per_mm, dataset with lsm and period_s);
    source_sha256: hex SHA-256 of the ONNX model the weights were exported to (or None).
    """
    arch = meta["architecture"]
    if arch["arch"] not in HEADS:
        raise ValueError(f"the native blob holds the residual and gated heads, not {arch['arch']!r}")
    head, outputs = HEADS[arch["arch"]]
    layers, hidden = int(arch["layers"]), int(arch["hidden"])
    inputs = len(meta["features"])
    if not (len(meta["feature_mean"]) == len(meta["feature_std"]) == inputs <= MAX_FEATURES):
        raise ValueError("feature_mean and feature_std need one value per feature (at most 16)")
    lsm = meta["dataset"]["lsm"]
    feature_version = meta["feature_version"].encode("ascii")
    if len(feature_version) > 32:
        raise ValueError("feature_version longer than 32 bytes")
    sha = bytes.fromhex(source_sha256) if source_sha256 else bytes(32)
    if len(sha) != 32:
        raise ValueError("source_sha256 must be 32 bytes of hex")
    shapes = expected_shapes(inputs, layers, hidden, outputs)
    arrays = []
    for name in tensor_names(layers):
        a = np.asarray(tensors[name], dtype=np.float32)
        if a.shape != shapes[name]:
            raise ValueError(f"{name} has shape {a.shape}, expected {shapes[name]}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has non-finite values")
        arrays.append(np.ascontiguousarray(a).reshape(-1))
    weights = np.concatenate(arrays).astype("<f4")
    header = b"".join([
        MAGIC,
        struct.pack("<HH", FORMAT_VERSION, head),
        feature_version.ljust(32, b"\0"),
        struct.pack("<HHHHI", inputs, layers, hidden, int(lsm["window"]), weights.size),
        struct.pack("<16d", *(list(map(float, meta["feature_mean"])) + [0.0] * (MAX_FEATURES - inputs))),
        struct.pack("<16d", *(list(map(float, meta["feature_std"])) + [1.0] * (MAX_FEATURES - inputs))),
        struct.pack("<2d", *map(float, meta["stiffness_bounds_n_per_mm"])),
        struct.pack("<6d", float(lsm["hold_threshold_n"]), float(lsm["min_force_span_n"]),
                    float(lsm["min_stiffness_n_per_mm"]), float(lsm["max_stiffness_n_per_mm"]),
                    float(lsm["initial_stiffness_n_per_mm"]), float(meta["dataset"]["period_s"])),
        struct.pack("<2f", float(arch["residual_bound"]), float(arch["clamp_beta"])),
        sha,
    ])
    assert len(header) == HEADER_LEN, len(header)
    body = header + weights.tobytes()
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def write_blob(path: str, tensors: dict, meta: dict, source_sha256: str | None) -> int:
    """Write the blob atomically; returns its size in bytes."""
    data = blob_bytes(tensors, meta, source_sha256)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
    return len(data)


# ONNX's LSTM gate blocks are i, o, f, c; PyTorch's are i, f, g, o. PyTorch block b is ONNX
# block ONNX_BLOCK[b].
ONNX_BLOCK = [0, 2, 3, 1]


def tensors_from_onnx(model, layers: int, hidden: int, outputs: int = 1) -> dict:
    """The PyTorch parameters recovered from an exported graph (an onnx.ModelProto): the
    LSTM nodes' W, R, B initializers with the gates reordered, and the head's MatMul [H, m]
    and Add initializers. Used to check that lstm.bin and lstm.onnx hold the same weights."""
    from onnx import numpy_helper

    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    lstms = [n for n in model.graph.node if n.op_type == "LSTM"]
    if len(lstms) != layers:
        raise ValueError(f"{len(lstms)} LSTM nodes, expected {layers}")

    def torch_order(a):
        blocks = np.split(np.asarray(a), 4, axis=0)
        return np.concatenate([blocks[b] for b in ONNX_BLOCK], axis=0)

    out = {}
    for l, node in enumerate(lstms):
        w, r, b = (inits[node.input[i]] for i in (1, 2, 3))
        out[f"lstm.weight_ih_l{l}"] = torch_order(w[0])
        out[f"lstm.weight_hh_l{l}"] = torch_order(r[0])
        out[f"lstm.bias_ih_l{l}"] = torch_order(b[0, :4 * hidden])
        out[f"lstm.bias_hh_l{l}"] = torch_order(b[0, 4 * hidden:])
    matmul = [n for n in model.graph.node if n.op_type == "MatMul" and n.input[1] in inits
              and inits[n.input[1]].shape == (hidden, outputs)]
    if len(matmul) != 1:
        raise ValueError(f"expected one MatMul by a [H, {outputs}] initializer (the head)")
    add = [n for n in model.graph.node if n.op_type == "Add" and matmul[0].output[0] in n.input]
    bias = [i for i in add[0].input if i != matmul[0].output[0]][0]
    out["fc.weight"] = inits[matmul[0].input[1]].T
    out["fc.bias"] = inits[bias].reshape(outputs)
    return out
