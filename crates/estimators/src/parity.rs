//! Parity between the PyTorch training side and the Rust/ONNX Runtime estimator.
//!
//! `training/export.py` writes a fixture: a few validation sequences (the stored float32 F
//! and x, the LSM estimate, and PyTorch's step-by-step output from zero state). Here the very
//! same F and x go through [`LstmEstimator`] — its own LSM, its own feature computation, ONNX
//! Runtime — and the outputs are compared. The fixture also names the model file's SHA-256,
//! so a fixture is never compared against a different model.

use crate::{Lsm, LstmError, LstmEstimator};
use adaptigrip_core::{Sample, StiffnessEstimator};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::path::Path;

/// The fixture format this reads.
pub const FIXTURE_FORMAT: &str = "adaptigrip-lstm-fixture-v1";

#[derive(Deserialize)]
struct Fixture {
    format: String,
    model_sha256: String,
    data: Vec<FixtureSequence>,
}

#[derive(Deserialize)]
struct FixtureSequence {
    force_n: Vec<f64>,
    position_mm: Vec<f64>,
    lsm_n_per_mm: Vec<f64>,
    stiffness_n_per_mm: Vec<f64>,
}

/// How closely Rust reproduced PyTorch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParityReport {
    /// Sequences compared.
    pub sequences: usize,
    /// Steps compared in all.
    pub steps: usize,
    /// Largest |k_rust − k_torch| / k_torch.
    pub max_relative_error: f64,
    /// Largest relative difference between the Rust LSM and the fixture's k̂_E.
    pub max_lsm_relative_error: f64,
}

/// Hex SHA-256 of a file.
pub fn sha256_hex(path: &Path) -> Result<String, LstmError> {
    let bytes = std::fs::read(path).map_err(|e| LstmError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Runs the fixture's sequences through the Rust estimator and compares with PyTorch.
/// PyTorch's outputs are clamped to the model's stiffness bounds first, as the estimator
/// clamps its own.
pub fn check_parity(model: &Path, fixture_path: &Path) -> Result<ParityReport, LstmError> {
    let mismatch = |path: &Path, message: String| LstmError::Mismatch {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(fixture_path).map_err(|e| LstmError::Io {
        path: fixture_path.to_path_buf(),
        message: e.to_string(),
    })?;
    let fixture: Fixture = serde_json::from_str(&text)
        .map_err(|e| mismatch(fixture_path, format!("not a parity fixture: {e}")))?;
    if fixture.format != FIXTURE_FORMAT {
        return Err(mismatch(
            fixture_path,
            format!("format {}, expected {FIXTURE_FORMAT}", fixture.format),
        ));
    }
    let sha = sha256_hex(model)?;
    if sha != fixture.model_sha256 {
        return Err(mismatch(
            fixture_path,
            format!(
                "made for a model with SHA-256 {}, but {} has {sha}",
                fixture.model_sha256,
                model.display()
            ),
        ));
    }
    let mut estimator = LstmEstimator::load(model)?;
    let [lo, hi] = estimator.metadata().stiffness_bounds_n_per_mm;
    let mut lsm =
        Lsm::new(*estimator.lsm_settings()).map_err(|e| mismatch(model, e.to_string()))?;
    let mut report = ParityReport {
        sequences: 0,
        steps: 0,
        max_relative_error: 0.0,
        max_lsm_relative_error: 0.0,
    };
    for (index, s) in fixture.data.iter().enumerate() {
        let n = s.force_n.len();
        if !(s.position_mm.len() == n
            && s.stiffness_n_per_mm.len() == n
            && s.lsm_n_per_mm.len() == n)
        {
            return Err(mismatch(
                fixture_path,
                format!("sequence {index} has arrays of unequal length"),
            ));
        }
        estimator.reset();
        lsm.reset();
        for t in 0..n {
            let sample = Sample::new(t as f64 * 0.01, s.force_n[t], s.position_mm[t]);
            let k_lsm = lsm.update(&sample);
            report.max_lsm_relative_error = report
                .max_lsm_relative_error
                .max(((k_lsm - s.lsm_n_per_mm[t]) / s.lsm_n_per_mm[t]).abs());
            let k = estimator.update(&sample);
            let expected = s.stiffness_n_per_mm[t].clamp(lo, hi);
            report.max_relative_error = report
                .max_relative_error
                .max(((k - expected) / expected).abs());
        }
        report.sequences += 1;
        report.steps += n;
    }
    if estimator.runtime_failures() != 0 {
        return Err(LstmError::Runtime(format!(
            "failed on {} steps of the fixture",
            estimator.runtime_failures()
        )));
    }
    Ok(report)
}
