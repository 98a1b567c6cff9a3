//! Parity between the PyTorch training side and the Rust estimators (ONNX Runtime and
//! native).
//!
//! `training/export.py` writes a fixture: a few validation sequences (the stored float32 F
//! and x, the LSM estimate, and PyTorch's step-by-step output from zero state). Here the very
//! same F and x go through [`LstmEstimator`] ([`check_parity`]: its own LSM, the shared
//! feature computation, ONNX Runtime) or [`NativeLstmEstimator`] ([`check_native_parity`]:
//! the same front end, the native network) and the outputs are compared. The fixture also
//! names the ONNX model file's SHA-256, so a fixture is never compared against a different
//! model: the ONNX file's own hash, or the hash a native blob records of the model it was
//! written from.

use crate::lstm::{mismatch, read_bytes, read_json};
use crate::native_lstm::{MAX_HIDDEN, MAX_LAYERS};
use crate::{Lsm, LsmSettings, LstmError, LstmEstimator, NativeLstmEstimator, NativeModel};
use adaptigrip_core::{Sample, StiffnessEstimator};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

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

/// A parity fixture, read once to check several estimators against
/// ([`check_loaded_parity`], [`check_native_model_parity`]).
pub struct ParityFixture {
    path: PathBuf,
    fixture: Fixture,
}

impl ParityFixture {
    /// Reads a fixture and checks its format.
    pub fn read(path: &Path) -> Result<Self, LstmError> {
        let fixture: Fixture = read_json(path, "not a parity fixture")?;
        if fixture.format != FIXTURE_FORMAT {
            return Err(mismatch(
                path,
                format!("format {}, expected {FIXTURE_FORMAT}", fixture.format),
            ));
        }
        Ok(Self {
            path: path.to_path_buf(),
            fixture,
        })
    }

    /// Checks that the fixture was made for the model whose SHA-256 is `sha` (`model` names
    /// it in the error).
    fn check_model(&self, sha: &[u8; 32], model: &Path) -> Result<(), LstmError> {
        let sha = hex(sha);
        if sha != self.fixture.model_sha256 {
            return Err(mismatch(
                &self.path,
                format!(
                    "made for a model with SHA-256 {}, but {} has {sha}",
                    self.fixture.model_sha256,
                    model.display()
                ),
            ));
        }
        Ok(())
    }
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

/// Lower-case hex of a digest.
fn hex(digest: &[u8; 32]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex SHA-256 of a file.
pub fn sha256_hex(path: &Path) -> Result<String, LstmError> {
    Ok(hex(&Sha256::digest(read_bytes(path)?).into()))
}

/// Runs the fixture's sequences through `estimator` (and an LSM of `lsm` settings beside
/// it) and compares with PyTorch's outputs clamped to `[lo, hi]`.
fn compare(
    estimator: &mut dyn StiffnessEstimator,
    lsm: LsmSettings,
    [lo, hi]: [f64; 2],
    fixture: &ParityFixture,
    model: &Path,
) -> Result<ParityReport, LstmError> {
    let mut lsm = Lsm::new(lsm).map_err(|e| mismatch(model, e.to_string()))?;
    let mut report = ParityReport {
        sequences: 0,
        steps: 0,
        max_relative_error: 0.0,
        max_lsm_relative_error: 0.0,
    };
    for (index, s) in fixture.fixture.data.iter().enumerate() {
        let n = s.force_n.len();
        if !(s.position_mm.len() == n
            && s.stiffness_n_per_mm.len() == n
            && s.lsm_n_per_mm.len() == n)
        {
            return Err(mismatch(
                &fixture.path,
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
    Ok(report)
}

/// Runs the fixture's sequences through the ONNX Runtime estimator and compares with
/// PyTorch. PyTorch's outputs are clamped to the model's stiffness bounds first, as the
/// estimator clamps its own.
pub fn check_parity(model: &Path, fixture_path: &Path) -> Result<ParityReport, LstmError> {
    let bytes = read_bytes(model)?;
    let fixture = ParityFixture::read(fixture_path)?;
    fixture.check_model(&Sha256::digest(&bytes).into(), model)?;
    let mut estimator = LstmEstimator::from_memory(model, &bytes, &model.with_extension("json"))?;
    compare_loaded(&mut estimator, &fixture)
}

/// [`check_parity`] for an estimator already loaded from `model_bytes` (the content of its
/// [`model_path`](LstmEstimator::model_path), whose SHA-256 the fixture must name).
pub fn check_loaded_parity(
    estimator: &mut LstmEstimator,
    model_bytes: &[u8],
    fixture: &ParityFixture,
) -> Result<ParityReport, LstmError> {
    fixture.check_model(&Sha256::digest(model_bytes).into(), estimator.model_path())?;
    compare_loaded(estimator, fixture)
}

fn compare_loaded(
    estimator: &mut LstmEstimator,
    fixture: &ParityFixture,
) -> Result<ParityReport, LstmError> {
    let bounds = estimator.metadata().stiffness_bounds_n_per_mm;
    let lsm = *estimator.lsm_settings();
    let model = estimator.model_path().to_path_buf();
    let report = compare(estimator, lsm, bounds, fixture, &model)?;
    if estimator.runtime_failures() != 0 {
        return Err(LstmError::Runtime(format!(
            "failed on {} steps of the fixture",
            estimator.runtime_failures()
        )));
    }
    Ok(report)
}

/// The same comparison for the native estimator on a blob (`.bin`). The fixture must have
/// been made for the ONNX model the blob was written from (the blob's `source_sha256`).
pub fn check_native_parity(blob: &Path, fixture_path: &Path) -> Result<ParityReport, LstmError> {
    let bytes = read_bytes(blob)?;
    let model = NativeModel::parse(&bytes)
        .map_err(|e| mismatch(blob, format!("not a valid native LSTM blob: {e}")))?;
    check_native_model_parity(model, blob, &ParityFixture::read(fixture_path)?)
}

/// [`check_native_parity`] for a blob already parsed (`blob` names it in messages).
pub fn check_native_model_parity(
    model: NativeModel<'_>,
    blob: &Path,
    fixture: &ParityFixture,
) -> Result<ParityReport, LstmError> {
    let header = *model.header();
    if header.source_sha256 == [0; 32] {
        return Err(mismatch(
            blob,
            "the blob records no source model (source_sha256 is zero)",
        ));
    }
    fixture.check_model(&header.source_sha256, blob)?;
    // Any shape a blob may declare (the state lives on the heap here, 128 KiB).
    let mut estimator = Box::new(
        NativeLstmEstimator::<'_, MAX_LAYERS, MAX_HIDDEN>::new(model)
            .map_err(|e| mismatch(blob, e.to_string()))?,
    );
    let report = compare(
        estimator.as_mut(),
        header.lsm,
        header.stiffness_bounds_n_per_mm,
        fixture,
        blob,
    )?;
    if estimator.failures() != 0 {
        return Err(mismatch(
            blob,
            format!(
                "non-finite output on {} steps of the fixture",
                estimator.failures()
            ),
        ));
    }
    Ok(report)
}
