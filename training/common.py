"""Shared pieces of the adaptigrip LSTM training side: dataset I/O, the feature contract, the
models and the loss.

The features (adaptigrip-features-v2, 13 per step; defined in
crates/estimators/src/lstm_features.rs) are computed by the Rust front end itself: `adaptigrip
gen-data` stores the raw features of every step as `{split}_features.npy` beside the samples,
so the training side reads exactly what the estimator computes online. Here they are only
standardized:

    z = (raw - mean) / std            (float64, then cast to float32)

with mean/std per feature over the training split.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

DATASET_FORMAT = "adaptigrip-dataset-v3"
# v3 adds the families file, which training does not read: v2 datasets train the same way.
READABLE_DATASET_FORMATS = ("adaptigrip-dataset-v2", DATASET_FORMAT)
MODEL_FORMAT = "adaptigrip-lstm-v1"
FEATURE_VERSION = "adaptigrip-features-v2"
FEATURES = [
    "force_n/10",
    "asinh(dforce_n/0.01)",
    "asinh(dposition_mm/0.01)",
    "ln(lsm_n_per_mm)",
    "asinh(dforce10_n/0.01)",
    "asinh(dposition10_mm/0.01)",
    "asinh(contact_displacement_mm/0.1)",
    "ln(secant_n_per_mm)",
    "ln(1+steps_since_fit)",
    "asinh(dforce_since_fit_n/0.1)",
    "ln(slope100_n_per_mm)",
    "asinh(spread100_mm/0.01)",
    "ln(noise_n+1e-3)",
]
N_FEATURES = len(FEATURES)
K_MIN = 0.05  # N/mm
K_MAX = 8.0  # N/mm
STIFFNESS_BOUNDS = [K_MIN, K_MAX]
# The standardization the Rust loaders accept (FEATURE_MEAN_LIMIT and FEATURE_STD_RANGE in
# crates/estimators/src/lstm_features.rs): |mean| <= 1e3, 1e-6 <= std <= 1e3.
FEATURE_MEAN_LIMIT = 1e3
FEATURE_STD_RANGE = (1e-6, 1e3)
LOG_ETA_CLAMP = 10.0
ONNX_OPSET = 17
ONNX_IR_VERSION = 10

ARRAYS = ("force_n", "position_mm", "lsm_n_per_mm", "stiffness_n_per_mm")

INPUT_NAMES = ["features", "lsm_n_per_mm", "h0", "c0"]
OUTPUT_NAMES = ["stiffness_n_per_mm", "hn", "cn"]


# --------------------------------------------------------------------------------------------
# Dataset


@dataclass
class Split:
    """One split of a dataset, memory-mapped float32 arrays of shape [sequences, steps], and
    the raw features [sequences, steps, features]."""

    force_n: np.ndarray
    position_mm: np.ndarray
    lsm_n_per_mm: np.ndarray
    stiffness_n_per_mm: np.ndarray
    features: np.ndarray

    @property
    def sequences(self) -> int:
        return self.force_n.shape[0]

    @property
    def steps(self) -> int:
        return self.force_n.shape[1]

    def head(self, n: int | None) -> "Split":
        if n is None or n >= self.sequences:
            return self
        return Split(*(getattr(self, a)[:n] for a in ARRAYS + ("features",)))

    def take(self, index) -> "Split":
        """The sequences at `index` (a slice or an index array), as in-memory arrays."""
        return Split(*(np.asarray(getattr(self, a)[index]) for a in ARRAYS + ("features",)))

    def first_steps(self, steps: int) -> "Split":
        return Split(*(getattr(self, a)[:, :steps] for a in ARRAYS + ("features",)))


def load_manifest(data_dir: str) -> dict:
    with open(os.path.join(data_dir, "manifest.json")) as f:
        manifest = json.load(f)
    if manifest.get("format") not in READABLE_DATASET_FORMATS:
        raise ValueError(
            f"{data_dir}/manifest.json: format is {manifest.get('format')!r}, "
            f"expected one of {READABLE_DATASET_FORMATS} (regenerate it with `adaptigrip gen-data --force`)"
        )
    if manifest.get("feature_version") != FEATURE_VERSION or manifest.get("features") != FEATURES:
        raise ValueError(
            f"{data_dir}/manifest.json: feature_version {manifest.get('feature_version')!r} "
            f"with features {manifest.get('features')}, expected {FEATURE_VERSION!r} {FEATURES}"
        )
    return manifest


def load_split(data_dir: str, split: str, manifest: dict | None = None) -> Split:
    """Load `split` ("train" or "val") memory-mapped, checking dtype, layout and shape."""
    manifest = manifest if manifest is not None else load_manifest(data_dir)
    arrays = []
    shape = None
    for name in ARRAYS:
        path = os.path.join(data_dir, f"{split}_{name}.npy")
        a = np.load(path, mmap_mode="r")
        if a.dtype != np.float32 or a.ndim != 2 or not a.flags.c_contiguous:
            raise ValueError(f"{path}: expected C-order float32 [sequences, steps], got "
                             f"{a.dtype} ndim={a.ndim} c_contiguous={a.flags.c_contiguous}")
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise ValueError(f"{path}: shape {a.shape} differs from {shape}")
        arrays.append(a)
    want = (int(manifest[split]), int(manifest["steps"]))
    if shape != want:
        raise ValueError(f"{data_dir}: {split} arrays have shape {shape}, manifest says {want}")
    path = os.path.join(data_dir, f"{split}_features.npy")
    features = np.load(path, mmap_mode="r")
    if (features.dtype != np.float32 or features.shape != want + (N_FEATURES,)
            or not features.flags.c_contiguous):
        raise ValueError(f"{path}: expected C-order float32 {want + (N_FEATURES,)}, got "
                         f"{features.dtype} {features.shape}")
    return Split(*arrays, features)


# --------------------------------------------------------------------------------------------
# Features


def raw_features(split: Split, start: int, stop: int) -> np.ndarray:
    """Raw (unstandardized) features of sequences start..stop, float64 [n, steps, F]."""
    return np.asarray(split.features[start:stop], dtype=np.float64)


def feature_stats(split: Split, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and (population) std over all steps of all sequences, float64."""
    n = 0
    s1 = np.zeros(N_FEATURES)
    s2 = np.zeros(N_FEATURES)
    # Two passes (mean, then centred second moment) for accuracy.
    for i in range(0, split.sequences, chunk):
        r = raw_features(split, i, i + chunk).reshape(-1, N_FEATURES)
        s1 += r.sum(axis=0)
        n += r.shape[0]
    mean = s1 / n
    for i in range(0, split.sequences, chunk):
        r = raw_features(split, i, i + chunk).reshape(-1, N_FEATURES)
        s2 += ((r - mean) ** 2).sum(axis=0)
    std = np.sqrt(s2 / n)
    # A (nearly) constant feature is divided by 1; the Rust loaders refuse a std outside
    # FEATURE_STD_RANGE.
    std = np.where(std >= FEATURE_STD_RANGE[0], std, 1.0)
    return mean, std


def standardized_features(split: Split, mean: np.ndarray, std: np.ndarray,
                          chunk: int = 256) -> np.ndarray:
    """z = (raw - mean) / std computed in float64, returned as float32 [sequences, steps, 4]."""
    out = np.empty((split.sequences, split.steps, N_FEATURES), dtype=np.float32)
    for i in range(0, split.sequences, chunk):
        r = raw_features(split, i, i + chunk)
        out[i:i + chunk] = ((r - mean) / std).astype(np.float32)
    return out


# --------------------------------------------------------------------------------------------
# Models


def soft_clamp(u: torch.Tensor, lo: float, hi: float, beta: float) -> torch.Tensor:
    """Smooth clamp of u into [lo, hi]: identity (to within ~e^-beta*d / beta) at a distance d
    inside the bounds, saturating with softplus of sharpness beta at them."""
    y = lo + nn.functional.softplus(beta * (u - lo)) / beta
    return hi - nn.functional.softplus(beta * (hi - y)) / beta


class ResidualLSTM(nn.Module):
    """ln k = softclamp(ln k_E + R * tanh(FC(LSTM(z))), [ln 0.05, ln 8]).

    The LSTM output is a bounded log-space correction of the LSM estimate k_E, so
    k / k_E lies in [e^-R, e^R]; the result is then smoothly clamped to the stiffness range of
    the data (0.05..8 N/mm). The FC is zero-initialised, so an untrained net returns k_E.
    """

    def __init__(self, layers: int = 2, hidden: int = 64, residual_bound: float = 4.0,
                 clamp_beta: float = 8.0):
        super().__init__()
        self.layers = layers
        self.hidden = hidden
        self.residual_bound = residual_bound
        self.clamp_beta = clamp_beta
        self.lstm = nn.LSTM(N_FEATURES, hidden, num_layers=layers, batch_first=True)
        self.fc = nn.Linear(hidden, 1)
        nn.init.zeros_(self.fc.weight)
        nn.init.zeros_(self.fc.bias)

    def forward(self, z: torch.Tensor, lsm: torch.Tensor, state=None):
        """z: [B, T, N_FEATURES], lsm: [B, T, 1] (N/mm) -> (k [B, T, 1], (h, c))."""
        out, state = self.lstm(z, state)
        r = self.residual_bound * torch.tanh(self.fc(out))
        log_k = soft_clamp(torch.log(lsm) + r, math.log(K_MIN), math.log(K_MAX), self.clamp_beta)
        return torch.exp(log_k), state

    def architecture(self) -> dict:
        return {
            "arch": "residual",
            "layers": self.layers,
            "hidden": self.hidden,
            "residual_bound": self.residual_bound,
            "clamp_beta": self.clamp_beta,
            "formula": "k = exp(softclamp(ln(lsm) + residual_bound*tanh(FC(LSTM(features))), "
                       "ln 0.05, ln 8, clamp_beta))",
        }


class GatedLSTM(ResidualLSTM):
    """ln k = softclamp(g * (ln k_E + R tanh(a)) + (1 - g) * (c + w tanh(b)), [ln 0.05, ln 8])

    with (a, g_logit, b) = FC(LSTM(z)), g = sigmoid(g_logit), c and w the centre and
    half-width of [ln 0.05, ln 8]. The gate lets the network leave the LSM where the LSM has
    nothing to say (at contact, before its first fit, while its fit is stale) and answer on
    its own within the stiffness range. The FC starts at zero with the gate's bias at +3, so
    an untrained net returns 95 % the LSM's log-estimate.
    """

    def __init__(self, layers: int = 2, hidden: int = 64, residual_bound: float = 4.0,
                 clamp_beta: float = 8.0):
        super().__init__(layers, hidden, residual_bound, clamp_beta)
        self.fc = nn.Linear(hidden, 3)
        nn.init.zeros_(self.fc.weight)
        with torch.no_grad():
            self.fc.bias.copy_(torch.tensor([0.0, 3.0, 0.0]))
        lo, hi = math.log(K_MIN), math.log(K_MAX)
        self.centre = 0.5 * (lo + hi)
        self.half = 0.5 * (hi - lo)

    def forward(self, z: torch.Tensor, lsm: torch.Tensor, state=None):
        out, state = self.lstm(z, state)
        y = self.fc(out)
        residual = torch.log(lsm) + self.residual_bound * torch.tanh(y[..., 0:1])
        gate = torch.sigmoid(y[..., 1:2])
        free = self.centre + self.half * torch.tanh(y[..., 2:3])
        u = gate * residual + (1.0 - gate) * free
        log_k = soft_clamp(u, math.log(K_MIN), math.log(K_MAX), self.clamp_beta)
        return torch.exp(log_k), state

    def architecture(self) -> dict:
        return {
            **super().architecture(),
            "arch": "gated",
            "formula": "(a, g, b) = FC(LSTM(features)); k = exp(softclamp(sigmoid(g) * "
                       "(ln(lsm) + residual_bound*tanh(a)) + (1 - sigmoid(g)) * "
                       "(c + w*tanh(b)), ln 0.05, ln 8, clamp_beta)), c, w the centre and "
                       "half-width of [ln 0.05, ln 8]",
        }


class PaperLSTM(nn.Module):
    """The paper's network: k = sigmoid(FC(LSTM(z))) * ReLU(FC_1x1(k_E))."""

    def __init__(self, layers: int = 5, hidden: int = 512):
        super().__init__()
        self.layers = layers
        self.hidden = hidden
        self.lstm = nn.LSTM(N_FEATURES, hidden, num_layers=layers, batch_first=True)
        self.fc = nn.Linear(hidden, 1)
        self.scale = nn.Linear(1, 1)
        # Start near k = k_E: sigmoid(0) = 0.5 times 2 k_E.
        nn.init.zeros_(self.fc.weight)
        nn.init.zeros_(self.fc.bias)
        nn.init.constant_(self.scale.weight, 2.0)
        nn.init.zeros_(self.scale.bias)

    def forward(self, z: torch.Tensor, lsm: torch.Tensor, state=None):
        out, state = self.lstm(z, state)
        c = torch.sigmoid(self.fc(out))
        return c * torch.relu(self.scale(lsm)), state

    def architecture(self) -> dict:
        return {
            "arch": "paper",
            "layers": self.layers,
            "hidden": self.hidden,
            "formula": "k = sigmoid(FC(LSTM(features))) * relu(w*lsm + b)",
        }


def build_model(arch: str, layers: int, hidden: int, **kw) -> nn.Module:
    if arch == "residual":
        return ResidualLSTM(layers, hidden, **kw)
    if arch == "gated":
        return GatedLSTM(layers, hidden, **kw)
    if arch == "paper":
        return PaperLSTM(layers, hidden)
    raise ValueError(f"unknown arch {arch!r}")


def model_from_architecture(a: dict) -> nn.Module:
    if a["arch"] == "residual":
        return ResidualLSTM(a["layers"], a["hidden"], a["residual_bound"], a["clamp_beta"])
    if a["arch"] == "gated":
        return GatedLSTM(a["layers"], a["hidden"], a["residual_bound"], a["clamp_beta"])
    return PaperLSTM(a["layers"], a["hidden"])


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


class StepModel(nn.Module):
    """Single-step wrapper for export: explicit recurrent state in and out."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, features, lsm_n_per_mm, h0, c0):
        k, (hn, cn) = self.model(features, lsm_n_per_mm, (h0, c0))
        return k, hn, cn


# --------------------------------------------------------------------------------------------
# Loss


def log_eta(k_hat: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Elementwise ln eta = ln(k_hat / k), clamped to +-LOG_ETA_CLAMP (k_hat is floored at
    1e-12 so k_hat = 0 stays finite): what both loss terms are functions of."""
    log_eta = torch.log(torch.clamp(k_hat, min=1e-12)) - torch.log(k)
    return torch.clamp(log_eta, -LOG_ETA_CLAMP, LOG_ETA_CLAMP)


def eta_loss_of(log_eta: torch.Tensor) -> torch.Tensor:
    """Elementwise eta^2 + 1/eta^2 - 2 = 4 sinh^2(ln eta), from ln eta."""
    return 4.0 * torch.sinh(log_eta) ** 2


def eta_loss(k_hat: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Elementwise eta^2 + 1/eta^2 - 2 with eta = k_hat/k (ln eta as in `log_eta`)."""
    return eta_loss_of(log_eta(k_hat, k))


# The stiffness-scaled PI's stability interval of eta = k_hat / k with the paper's gains
# (Theorem 1; `adaptigrip stability` recomputes it): the loop converges while eta stays inside.
ETA_STABLE = (0.634, 2.366)
# Half the interval's width in ln units (0.66): the most it can be narrowed at each end.
ETA_STABLE_LN_HALF_WIDTH = 0.5 * (math.log(ETA_STABLE[1]) - math.log(ETA_STABLE[0]))


def stability_penalty(log_eta: torch.Tensor, margin: float) -> torch.Tensor:
    """Elementwise squared distance of ln eta (from `log_eta`) outside the stability interval
    narrowed by `margin` (in ln units) at both ends; 0 inside it.

    The eta loss is symmetric in ln eta, the stability interval is not (ln 0.634 = -0.46,
    ln 2.366 = +0.86): an estimate that hedges symmetrically when it knows little (at contact)
    sits twice as close to the unstable underestimates as to the unstable overestimates. This
    term, added with a weight, asks the network to stay where the loop it feeds converges."""
    lo = math.log(ETA_STABLE[0]) + margin
    hi = math.log(ETA_STABLE[1]) - margin
    return torch.relu(lo - log_eta) ** 2 + torch.relu(log_eta - hi) ** 2


def eta_loss_np(k_hat: np.ndarray, k: np.ndarray) -> np.ndarray:
    log_eta = np.log(np.maximum(np.asarray(k_hat, np.float64), 1e-12)) - np.log(np.asarray(k, np.float64))
    log_eta = np.clip(log_eta, -LOG_ETA_CLAMP, LOG_ETA_CLAMP)
    return 4.0 * np.sinh(log_eta) ** 2


# --------------------------------------------------------------------------------------------
# Misc


def sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_json(path: str, obj) -> None:
    """Write JSON atomically (a watcher never sees a half-written file)."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)
