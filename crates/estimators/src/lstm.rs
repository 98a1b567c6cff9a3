//! The LSTM residual estimator (paper, section 3), run one step per control period with
//! ONNX Runtime.
//!
//! The network was trained (see `training/`) to correct the LSM estimate k̂_E: each period
//! the estimator runs its own [`Lsm`] (with the settings recorded in the model's dataset
//! manifest, so runtime and training use the same heuristic), builds the input features,
//! and steps the exported ONNX graph once with the recurrent state (h, c) passed in and out
//! explicitly.
//!
//! The model ships with a metadata JSON beside it (same stem, `.json`) that is checked at
//! load time — format, feature list and version, normalization, tensor names and shapes —
//! so a wrong or corrupt model is refused when it is loaded, not at the first step.
//!
//! ONNX Runtime itself is a shared library loaded at run time (ort's `load-dynamic`): the
//! path in `ORT_DYLIB_PATH` if set, otherwise the copy `make onnxruntime` extracts from the
//! `onnxruntime==1.31.1` wheel into `$ADAPTIGRIP_CACHE` (default `~/.cache/adaptigrip`).

use crate::lstm_features::{FeatureNormalization, FeatureSet, LstmFrontEnd};
use crate::LsmSettings;
use adaptigrip_core::{Sample, StiffnessEstimator};
use ort::session::Session;
use ort::value::TensorRef;
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The metadata format this estimator reads.
pub const MODEL_FORMAT: &str = "adaptigrip-lstm-v1";
/// The ONNX Runtime release whose shared library is loaded.
pub const ONNXRUNTIME_VERSION: &str = "1.31.1";

/// Why a model cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LstmError {
    /// ONNX Runtime's shared library could not be found or loaded.
    #[error("ONNX Runtime {ONNXRUNTIME_VERSION}: {0} (run `make onnxruntime`, or set ORT_DYLIB_PATH to libonnxruntime.so)")]
    Runtime(String),
    /// A file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The model or its metadata does not match what this estimator expects.
    #[error("{path}: {message}")]
    Mismatch {
        /// The model or metadata file.
        path: PathBuf,
        /// What does not match.
        message: String,
    },
}

/// The model's metadata (the fields this estimator checks and uses; others are kept in the
/// file for people).
#[derive(Debug, Clone, Deserialize)]
pub struct LstmMetadata {
    /// Must be [`MODEL_FORMAT`].
    pub format: String,
    /// The model's file name (the metadata describes this file and no other).
    pub model_file: String,
    /// The SHA-256 of the model file, 64 hexadecimal digits.
    pub model_sha256: String,
    /// A feature set this build computes ([`FeatureSet::from_version`]).
    pub feature_version: String,
    /// Must equal that set's [`names`](FeatureSet::names).
    pub features: Vec<String>,
    /// Per-feature mean subtracted before the network.
    pub feature_mean: Vec<f64>,
    /// Per-feature standard deviation divided by.
    pub feature_std: Vec<f64>,
    /// The graph's inputs and their shapes (`features`, `lsm_n_per_mm`, `h0`, `c0`).
    pub inputs: BTreeMap<String, Vec<i64>>,
    /// The graph's outputs and their shapes (`stiffness_n_per_mm`, `hn`, `cn`).
    pub outputs: BTreeMap<String, Vec<i64>>,
    /// Network shape.
    pub architecture: Architecture,
    /// Trainable parameter count.
    pub parameters: u64,
    /// The dataset manifest the model was trained on.
    pub dataset: serde_json::Value,
    /// Validation loss figures.
    #[serde(default)]
    pub validation: serde_json::Value,
    /// Clamp applied to the network's output, in N/mm.
    pub stiffness_bounds_n_per_mm: [f64; 2],
}

/// The recurrent part of the network.
#[derive(Debug, Clone, Deserialize)]
pub struct Architecture {
    /// `residual`, `gated` or `paper`.
    pub arch: String,
    /// LSTM layers.
    pub layers: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// `residual`: the bound R of the log-space correction R·tanh(FC(h)).
    #[serde(default)]
    pub residual_bound: Option<f64>,
    /// `residual`: the sharpness of the soft clamp to the stiffness bounds.
    #[serde(default)]
    pub clamp_beta: Option<f64>,
}

impl LstmMetadata {
    /// Reads a metadata file and checks it against what this build computes (format,
    /// feature list and version, normalization, bounds, architecture).
    pub fn read(path: &Path) -> Result<Self, LstmError> {
        let metadata: LstmMetadata = read_json(path, "not valid model metadata")?;
        LstmEstimator::check_metadata(&metadata, path)?;
        Ok(metadata)
    }

    /// The feature set `feature_version` names, if this build computes it.
    pub fn feature_set(&self) -> Option<FeatureSet> {
        FeatureSet::from_version(&self.feature_version)
    }

    /// The feature standardization (`feature_mean`, `feature_std`), checked: a length other
    /// than the set's or a value out of range is an error naming the field.
    pub fn normalization(&self) -> Result<FeatureNormalization, crate::EstimatorError> {
        let set = self.feature_set().ok_or(crate::SettingError {
            setting: "feature_version",
            value: f64::NAN,
            rule: "must name a feature set this build computes",
        })?;
        FeatureNormalization::new(set, &self.feature_mean, &self.feature_std)
    }

    /// The period of the training sequences (the dataset manifest's `period_s`), in seconds.
    pub fn period_s(&self) -> Option<f64> {
        self.dataset.get("period_s").and_then(|p| p.as_f64())
    }

    /// Checks that this metadata (read from `metadata_path`) describes the model file
    /// `model` whose content is `bytes`: `model_file` is its file name and `model_sha256`
    /// its SHA-256.
    pub fn check_model_file(
        &self,
        model: &Path,
        bytes: &[u8],
        metadata_path: &Path,
    ) -> Result<(), LstmError> {
        let name = model.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if self.model_file != name {
            return Err(mismatch(
                metadata_path,
                format!(
                    "model_file is \"{}\", but the model is {} (this metadata describes another file)",
                    self.model_file,
                    model.display()
                ),
            ));
        }
        let digest = sha256_hex(bytes);
        if !self.model_sha256.eq_ignore_ascii_case(&digest) {
            return Err(mismatch(
                metadata_path,
                format!(
                    "model_sha256 is {}, but {} hashes to {digest}: the model or its metadata was changed",
                    self.model_sha256,
                    model.display()
                ),
            ));
        }
        Ok(())
    }
}

/// The SHA-256 of `bytes`, as 64 lowercase hexadecimal digits.
pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The input and output shapes of a `layers` x `hidden` model, by name.
fn io_shapes(
    features: usize,
    layers: usize,
    hidden: usize,
) -> [(&'static str, &'static str, Vec<i64>); 7] {
    let state = vec![layers as i64, 1, hidden as i64];
    [
        ("inputs", "features", vec![1, 1, features as i64]),
        ("inputs", "lsm_n_per_mm", vec![1, 1, 1]),
        ("inputs", "h0", state.clone()),
        ("inputs", "c0", state.clone()),
        ("outputs", "stiffness_n_per_mm", vec![1, 1, 1]),
        ("outputs", "hn", state.clone()),
        ("outputs", "cn", state),
    ]
}

static RUNTIME: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Where the ONNX Runtime library is looked for: `ORT_DYLIB_PATH`, else
/// `$ADAPTIGRIP_CACHE/onnxruntime-1.31.1/libonnxruntime.so.1.31.1` (cache default
/// `~/.cache/adaptigrip`).
pub fn onnxruntime_library_path() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return PathBuf::from(p);
    }
    cache_dir()
        .join(format!("onnxruntime-{ONNXRUNTIME_VERSION}"))
        .join(format!("libonnxruntime.so.{ONNXRUNTIME_VERSION}"))
}

fn cache_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("ADAPTIGRIP_CACHE") {
        return PathBuf::from(p);
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."));
    home.join(".cache").join("adaptigrip")
}

/// Loads ONNX Runtime once per process and returns its environment.
fn runtime() -> Result<&'static ort::environment::Environment, LstmError> {
    let result = RUNTIME.get_or_init(|| {
        let path = onnxruntime_library_path();
        if !path.exists() {
            return Err(format!("library not found at {}", path.display()));
        }
        let builder =
            ort::init_from(&path).map_err(|e| format!("cannot load {}: {e}", path.display()))?;
        builder
            .with_name("adaptigrip")
            .build()
            .map_err(|e| format!("cannot start {}: {e}", path.display()))
    });
    result.as_ref().map_err(|e| LstmError::Runtime(e.clone()))
}

/// The LSTM residual estimator.
///
/// ```no_run
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// let mut lstm = adaptigrip_estimators::LstmEstimator::load("models/lstm.onnx".as_ref())?;
/// let k = lstm.update(&Sample::new(0.0, 0.5, 0.1));
/// assert!(k > 0.0);
/// # Ok::<(), adaptigrip_estimators::LstmError>(())
/// ```
pub struct LstmEstimator {
    session: Session,
    metadata: LstmMetadata,
    model_path: PathBuf,
    front: LstmFrontEnd,
    state_h: Vec<f32>,
    state_c: Vec<f32>,
    estimate_n_per_mm: f64,
    runtime_failures: u64,
}

impl std::fmt::Debug for LstmEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LstmEstimator")
            .field("model_path", &self.model_path)
            .field("architecture", &self.metadata.architecture)
            .field("estimate_n_per_mm", &self.estimate_n_per_mm)
            .finish()
    }
}

pub(crate) fn mismatch(path: &Path, message: impl Into<String>) -> LstmError {
    LstmError::Mismatch {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The [`LstmError::Io`] of a failed read of `path`.
fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> LstmError + '_ {
    move |e| LstmError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The bytes of a file.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, LstmError> {
    std::fs::read(path).map_err(io_error(path))
}

/// A JSON file, decoded; `what` heads the message if it does not decode (e.g. "not valid
/// model metadata").
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<T, LstmError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    serde_json::from_str(&text).map_err(|e| mismatch(path, format!("{what}: {e}")))
}

/// The LSM settings recorded in a dataset manifest.
pub(crate) fn lsm_from_manifest(
    manifest: &serde_json::Value,
    path: &Path,
) -> Result<LsmSettings, LstmError> {
    let lsm = &manifest["lsm"];
    let number = |key: &str| {
        lsm[key]
            .as_f64()
            .ok_or_else(|| mismatch(path, format!("dataset.lsm.{key} missing or not a number")))
    };
    let settings = LsmSettings {
        window: number("window")? as usize,
        hold_threshold_n: number("hold_threshold_n")?,
        min_force_span_n: number("min_force_span_n")?,
        min_stiffness_n_per_mm: number("min_stiffness_n_per_mm")?,
        max_stiffness_n_per_mm: number("max_stiffness_n_per_mm")?,
        initial_stiffness_n_per_mm: number("initial_stiffness_n_per_mm")?,
    };
    settings
        .validate()
        .map_err(|e| mismatch(path, format!("dataset.lsm: {e}")))?;
    Ok(settings)
}

impl LstmEstimator {
    /// Loads `model` (an `.onnx` file) and the metadata beside it (same stem, `.json`).
    pub fn load(model: &Path) -> Result<Self, LstmError> {
        Self::load_with_metadata(model, &model.with_extension("json"))
    }

    /// Loads a model and the given metadata file, checking that they agree.
    pub fn load_with_metadata(model: &Path, metadata_path: &Path) -> Result<Self, LstmError> {
        let (metadata, front) = Self::read_metadata(metadata_path)?;
        let bytes = read_bytes(model)?;
        metadata.check_model_file(model, &bytes, metadata_path)?;
        Self::with_session(model, &bytes, metadata, front)
    }

    /// [`load_with_metadata`](Self::load_with_metadata) for a model already read: `bytes`
    /// is the content of the file `model` (which names it in messages and is
    /// [`model_path`](Self::model_path)).
    pub fn from_memory(
        model: &Path,
        bytes: &[u8],
        metadata_path: &Path,
    ) -> Result<Self, LstmError> {
        let (metadata, front) = Self::read_metadata(metadata_path)?;
        metadata.check_model_file(model, bytes, metadata_path)?;
        Self::with_session(model, bytes, metadata, front)
    }

    /// The checked metadata and the front end it configures.
    fn read_metadata(metadata_path: &Path) -> Result<(LstmMetadata, LstmFrontEnd), LstmError> {
        let metadata = LstmMetadata::read(metadata_path)?;
        let normalization = metadata
            .normalization()
            .map_err(|e| mismatch(metadata_path, e.to_string()))?;
        let front = LstmFrontEnd::new(
            lsm_from_manifest(&metadata.dataset, metadata_path)?,
            normalization,
        )
        .map_err(|e| mismatch(metadata_path, e.to_string()))?;
        Ok((metadata, front))
    }

    /// The ONNX Runtime session of `bytes`, checked against `metadata`.
    fn with_session(
        model: &Path,
        bytes: &[u8],
        metadata: LstmMetadata,
        front: LstmFrontEnd,
    ) -> Result<Self, LstmError> {
        let environment = runtime()?;
        let session = Session::builder(environment)
            .map_err(|e| mismatch(model, format!("session: {e}")))?
            .with_intra_threads(1)
            .map_err(|e| mismatch(model, format!("session options: {e}")))?
            .commit_from_memory(bytes)
            .map_err(|e| mismatch(model, format!("not a loadable ONNX model: {e}")))?;
        let (layers, hidden) = (metadata.architecture.layers, metadata.architecture.hidden);
        let features = front.normalization().features().len();
        Self::check_session(&session, features, layers, hidden, model)?;
        let state_len = layers * hidden;
        // Before the first usable sample: the LSM's initial value, within the model's bounds.
        let [lo, hi] = metadata.stiffness_bounds_n_per_mm;
        let initial = front.initial_estimate_n_per_mm().clamp(lo, hi);
        Ok(Self {
            session,
            metadata,
            model_path: model.to_path_buf(),
            front,
            state_h: vec![0.0; state_len],
            state_c: vec![0.0; state_len],
            estimate_n_per_mm: initial,
            runtime_failures: 0,
        })
    }

    fn check_metadata(m: &LstmMetadata, path: &Path) -> Result<(), LstmError> {
        if m.format != MODEL_FORMAT {
            return Err(mismatch(
                path,
                format!("format is \"{}\", expected \"{MODEL_FORMAT}\"", m.format),
            ));
        }
        let Some(set) = m.feature_set() else {
            let known: Vec<&str> = FeatureSet::ALL.iter().map(|s| s.version()).collect();
            return Err(mismatch(
                path,
                format!(
                    "feature_version is \"{}\", this build computes {known:?}",
                    m.feature_version
                ),
            ));
        };
        if m.features != set.names() {
            return Err(mismatch(
                path,
                format!(
                    "features are {:?}, but {} has {:?}",
                    m.features,
                    set.version(),
                    set.names()
                ),
            ));
        }
        if m.feature_mean.len() != set.len() || m.feature_std.len() != set.len() {
            return Err(mismatch(
                path,
                "feature_mean and feature_std need one value per feature",
            ));
        }
        if let Err((field, i, value, rule)) =
            crate::lstm_features::check_values(&m.feature_mean, &m.feature_std)
        {
            return Err(mismatch(path, format!("{field}[{i}] = {value:e}: {rule}")));
        }
        if !(m.model_sha256.len() == 64 && m.model_sha256.bytes().all(|b| b.is_ascii_hexdigit())) {
            return Err(mismatch(
                path,
                format!(
                    "model_sha256 is \"{}\": expected the model file's SHA-256, 64 hexadecimal digits",
                    m.model_sha256
                ),
            ));
        }
        let [lo, hi] = m.stiffness_bounds_n_per_mm;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return Err(mismatch(
                path,
                "stiffness_bounds_n_per_mm must be 0 < lo < hi",
            ));
        }
        if m.architecture.layers == 0
            || m.architecture.hidden == 0
            || m.architecture.layers * m.architecture.hidden > 1 << 24
        {
            return Err(mismatch(
                path,
                "architecture.layers and .hidden must be positive and sane",
            ));
        }
        let (layers, hidden) = (m.architecture.layers, m.architecture.hidden);
        let expected = io_shapes(set.len(), layers, hidden);
        for (kind, table) in [("inputs", &m.inputs), ("outputs", &m.outputs)] {
            for (name, shape) in table {
                match expected.iter().find(|(k, n, _)| *k == kind && n == name) {
                    None => {
                        let names: Vec<&str> = expected
                            .iter()
                            .filter(|(k, _, _)| *k == kind)
                            .map(|(_, n, _)| *n)
                            .collect();
                        return Err(mismatch(
                            path,
                            format!("{kind}.{name} is not one of the model's {kind} {names:?}"),
                        ));
                    }
                    Some((_, _, want)) if shape != want => {
                        return Err(mismatch(
                            path,
                            format!(
                                "{kind}.{name} is {shape:?}, but a {layers} x {hidden} model (architecture) has {want:?}"
                            ),
                        ));
                    }
                    Some(_) => {}
                }
            }
            for (k, name, want) in &expected {
                if *k == kind && !table.contains_key(*name) {
                    return Err(mismatch(
                        path,
                        format!("{kind}.{name} is missing (expected shape {want:?})"),
                    ));
                }
            }
        }
        Ok(())
    }

    fn check_session(
        session: &Session,
        features: usize,
        layers: usize,
        hidden: usize,
        path: &Path,
    ) -> Result<(), LstmError> {
        let state = [layers as i64, 1, hidden as i64];
        let expect_inputs: [(&str, &[i64]); 4] = [
            ("features", &[1, 1, features as i64]),
            ("lsm_n_per_mm", &[1, 1, 1]),
            ("h0", &state),
            ("c0", &state),
        ];
        let expect_outputs: [(&str, &[i64]); 3] = [
            ("stiffness_n_per_mm", &[1, 1, 1]),
            ("hn", &state),
            ("cn", &state),
        ];
        let check = |outlets: &[ort::value::Outlet],
                     expected: &[(&str, &[i64])],
                     kind: &str|
         -> Result<(), LstmError> {
            let names: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
            for (name, shape) in expected {
                let outlet = outlets.iter().find(|o| o.name() == *name).ok_or_else(|| {
                    mismatch(
                        path,
                        format!("model has no {kind} \"{name}\" (it has {names:?})"),
                    )
                })?;
                let actual = outlet
                    .dtype()
                    .tensor_shape()
                    .ok_or_else(|| mismatch(path, format!("{kind} \"{name}\" is not a tensor")))?;
                let actual: Vec<i64> = actual.iter().copied().collect();
                if actual != *shape {
                    return Err(mismatch(
                        path,
                        format!(
                            "{kind} \"{name}\" has shape {actual:?}, metadata implies {shape:?}"
                        ),
                    ));
                }
            }
            if outlets.len() != expected.len() {
                return Err(mismatch(
                    path,
                    format!(
                        "model has {kind}s {names:?}, expected exactly {}",
                        expected.len()
                    ),
                ));
            }
            Ok(())
        };
        check(session.inputs(), &expect_inputs, "input")?;
        check(session.outputs(), &expect_outputs, "output")
    }

    /// The model's metadata.
    pub fn metadata(&self) -> &LstmMetadata {
        &self.metadata
    }

    /// The LSM settings the model was trained with (from its dataset manifest), which this
    /// estimator's own LSM uses.
    pub fn lsm_settings(&self) -> &LsmSettings {
        self.front.lsm_settings()
    }

    /// The model file this estimator runs.
    pub fn model_path(&self) -> &Path {
        &self.model_path
    }

    /// Steps on which ONNX Runtime failed or returned a non-finite value (the LSM estimate
    /// was used instead and the recurrent state was cleared).
    pub fn runtime_failures(&self) -> u64 {
        self.runtime_failures
    }

    fn step(&mut self, features: &[f32], lsm_n_per_mm: f64) -> Result<f64, String> {
        let (layers, hidden) = (
            self.metadata.architecture.layers,
            self.metadata.architecture.hidden,
        );
        let state_shape = [layers, 1, hidden];
        // Views over the estimator's own buffers: no copy of the state on the way in.
        let lsm = [lsm_n_per_mm as f32];
        let inputs = ort::inputs![
            "features" => TensorRef::from_array_view(([1usize, 1, features.len()], features)).map_err(|e| e.to_string())?,
            "lsm_n_per_mm" => TensorRef::from_array_view(([1usize, 1, 1], &lsm[..])).map_err(|e| e.to_string())?,
            "h0" => TensorRef::from_array_view((state_shape, &self.state_h[..])).map_err(|e| e.to_string())?,
            "c0" => TensorRef::from_array_view((state_shape, &self.state_c[..])).map_err(|e| e.to_string())?,
        ];
        let outputs = self.session.run(inputs).map_err(|e| e.to_string())?;
        let (_, k) = outputs["stiffness_n_per_mm"]
            .try_extract_tensor::<f32>()
            .map_err(|e| e.to_string())?;
        let (_, h) = outputs["hn"]
            .try_extract_tensor::<f32>()
            .map_err(|e| e.to_string())?;
        let (_, c) = outputs["cn"]
            .try_extract_tensor::<f32>()
            .map_err(|e| e.to_string())?;
        let k = f64::from(*k.first().ok_or("empty output")?);
        if !k.is_finite() || h.iter().chain(c.iter()).any(|v| !v.is_finite()) {
            return Err("non-finite output".into());
        }
        self.state_h.copy_from_slice(h);
        self.state_c.copy_from_slice(c);
        Ok(k)
    }
}

impl StiffnessEstimator for LstmEstimator {
    fn update(&mut self, sample: &Sample) -> f64 {
        let Some(inputs) = self.front.step(sample) else {
            return self.estimate_n_per_mm;
        };
        let (features, lsm_n_per_mm) = (inputs.features(), inputs.lsm_n_per_mm);
        let [lo, hi] = self.metadata.stiffness_bounds_n_per_mm;
        self.estimate_n_per_mm = match self.step(features, lsm_n_per_mm) {
            Ok(k) if k > 0.0 => k.clamp(lo, hi),
            _ => {
                self.runtime_failures += 1;
                self.state_h.fill(0.0);
                self.state_c.fill(0.0);
                lsm_n_per_mm.clamp(lo, hi)
            }
        };
        self.estimate_n_per_mm
    }

    /// The period of the sequences the network was trained on (its dataset manifest's
    /// `period_s`): its inputs are per-period differences, so another period feeds it
    /// signals it has never seen.
    fn period_s(&self) -> Option<f64> {
        self.metadata.period_s()
    }

    fn reset(&mut self) {
        self.front.reset();
        self.state_h.fill(0.0);
        self.state_c.fill(0.0);
        let [lo, hi] = self.metadata.stiffness_bounds_n_per_mm;
        self.estimate_n_per_mm = self.front.initial_estimate_n_per_mm().clamp(lo, hi);
    }
}
