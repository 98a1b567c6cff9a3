"""Write a small synthetic dataset in the `adaptigrip-dataset-v3` layout (for development and
tests of the training side without the Rust generator).

F is a smooth random walk in 0.1..10 N, k a slowly drifting log-uniform stiffness depending on
F, x = integral dF / k(F) + a slow zero-force drift, and the LSM estimate is a least-squares
slope over the last n points, held while |F_t - F_{t-1}| < threshold, clamped to [0.05, 8].
Not the real generator: only its format (and rough character) matches.

    python make_synthetic.py OUT_DIR [--train 96] [--val 24] [--steps 2000] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from common import DATASET_FORMAT, K_MAX, K_MIN


def smooth_walk(rng, n, steps, lo, hi, knots):
    """Random smooth curves in [lo, hi]: cubic-ish interpolation of random knots."""
    t = np.linspace(0.0, 1.0, steps)
    out = np.empty((n, steps))
    for i in range(n):
        kt = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, knots - 2)]))
        kv = rng.uniform(lo, hi, knots)
        y = np.interp(t, kt, kv)
        # Smooth with a moving average to round the corners.
        w = max(1, steps // (4 * knots))
        kernel = np.ones(w) / w
        y = np.convolve(np.pad(y, (w, w), mode="edge"), kernel, mode="same")[w:-w]
        out[i] = y
    return out


def lsm_estimate(f, x, n=10, threshold=0.005, k0=1.0):
    seqs, steps = f.shape
    k = np.empty_like(f)
    for s in range(seqs):
        prev = k0
        for t in range(steps):
            if t >= 1 and abs(f[s, t] - f[s, t - 1]) >= threshold and t + 1 >= 3:
                a = max(0, t + 1 - n)
                xs = x[s, a:t + 1]
                fs = f[s, a:t + 1]
                xm = xs - xs.mean()
                den = (xm * xm).sum()
                if den > 1e-12:
                    slope = (xm * (fs - fs.mean())).sum() / den
                    if np.isfinite(slope) and slope > 0:
                        prev = slope
            prev = float(np.clip(prev, K_MIN, K_MAX))
            k[s, t] = prev
    return k


def make_split(rng, n, steps, noise):
    f = smooth_walk(rng, n, steps, 0.1, 10.0, knots=12)
    # Stiffness: ln k0 ~ U(ln .05, ln 8), a mild F dependence and a slow time drift.
    lk0 = rng.uniform(np.log(K_MIN), np.log(K_MAX), (n, 1))
    slope = rng.uniform(-0.05, 0.08, (n, 1))
    drift = smooth_walk(rng, n, steps, -0.15, 0.15, knots=4)
    lk = np.clip(lk0 + slope * f + drift, np.log(K_MIN), np.log(K_MAX))
    k = np.exp(lk)
    df = np.diff(f, axis=1, prepend=f[:, :1])
    x = np.cumsum(df / k, axis=1) + f[:, :1] / k[:, :1]
    scale = (f.max(axis=1, keepdims=True) / k.mean(axis=1, keepdims=True))
    x += smooth_walk(rng, n, steps, -0.02, 0.04, knots=4) * scale
    fm = f + rng.normal(0, noise, f.shape)
    lsm = lsm_estimate(fm, x)
    return {
        "force_n": fm.astype(np.float32),
        "position_mm": x.astype(np.float32),
        "lsm_n_per_mm": lsm.astype(np.float32),
        "stiffness_n_per_mm": k.astype(np.float32),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--train", type=int, default=96)
    ap.add_argument("--val", type=int, default=24)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.002)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    os.makedirs(a.out, exist_ok=True)
    for split, n in (("train", a.train), ("val", a.val)):
        for name, arr in make_split(rng, n, a.steps, a.noise).items():
            np.save(os.path.join(a.out, f"{split}_{name}.npy"), np.ascontiguousarray(arr))
        # No generator family made these sequences: 255 (none) on every axis.
        np.save(os.path.join(a.out, f"{split}_families.npy"), np.full((n, 4), 255, dtype=np.uint8))
    manifest = {
        "format": DATASET_FORMAT,
        "seed": a.seed,
        "train": a.train,
        "val": a.val,
        "steps": a.steps,
        "period_s": 0.01,
        "noise_n": a.noise,
        "generator": {"name": "training/make_synthetic.py (synthetic, for development)"},
        "lsm": {"window": 10, "threshold_n": 0.005, "k_min": K_MIN, "k_max": K_MAX},
    }
    with open(os.path.join(a.out, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=2)
    print(a.out)


if __name__ == "__main__":
    main()
