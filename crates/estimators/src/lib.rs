//! # adaptigrip-estimators
//!
//! Online estimators of the object's generalized stiffness k = 1 / (dx/dF), all behind
//! [`adaptigrip_core::StiffnessEstimator`]:
//!
//! * [`Lsm`]: least-squares slope of the last n (x, F) points with the paper's hold rule
//!   (section 3). It is the physical heuristic the LSTM corrects.
//! * [`LstmEstimator`] (feature `lstm`): the paper's LSTM residual estimator, an ONNX model
//!   run one step per period with ONNX Runtime, correcting the LSM estimate.
//! * [`NativeLstmEstimator`]: the same network without ONNX Runtime, written on `f32`
//!   arrays, `no_std` and allocation-free, its weights read in place from a compact blob
//!   ([`native_lstm`] documents the format; [`onnx_import`], feature `lstm`, writes one from
//!   an ONNX model). Both LSTM estimators compute their inputs with [`lstm_features`].
//! * [`Kalman`]: a Kalman filter on compliance 1/k and drift over the increments
//!   dx = dF/k + drift, written on nalgebra.
//! * [`Fixed`]: a constant k̂, the paper's ablation (hand-tuned PI gains).
//! * [`Oracle`]: η times the true stiffness a simulated plant reports, for tests of the
//!   stability interval.
//!
//! The main design decision: every estimator returns a finite, positive k̂ within its
//! configured bounds for *any* sample, including NaN, infinite and spiking readings, because
//! the stiffness-scaled controller divides by it. All but the ONNX Runtime LSTM build
//! without `std` (the native LSTM included), so they can run on a microcontroller
//! unchanged.
//!
//! [`parity`] (feature `lstm`) compares the Rust estimators (ONNX Runtime and native) with
//! the PyTorch training side on a fixture the training export writes.
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

mod fixed;
mod kalman;
mod lag_aligned;
mod lsm;
#[cfg(feature = "lstm")]
mod lstm;
pub mod lstm_features;
pub mod native_lstm;
#[cfg(feature = "lstm")]
pub mod onnx_import;
#[cfg(feature = "lstm")]
pub mod parity;
#[cfg(feature = "std")]
mod shared_native_lstm;

pub use fixed::{Fixed, Oracle};
pub use kalman::{Kalman, KalmanSettings};
pub use lag_aligned::{LagAligned, SensorLag, MAX_ALIGNED_DELAY_SAMPLES};
pub use lsm::{Lsm, LsmSettings, MAX_LSM_WINDOW};
#[cfg(feature = "lstm")]
pub use lstm::{
    onnxruntime_library_path, Architecture, LstmError, LstmEstimator, LstmMetadata, MODEL_FORMAT,
    ONNXRUNTIME_VERSION,
};
pub use lstm_features::{
    FeatureNormalization, FeatureSet, LstmFrontEnd, LstmInputs, CONTACT_FORCE_N, FEATURES_V1,
    FEATURES_V2, FEATURE_MEAN_LIMIT, FEATURE_STD_RANGE, FEATURE_VERSION, MAX_FEATURES,
};
#[cfg(feature = "std")]
pub use native_lstm::{encode_blob, NativeWeights};
pub use native_lstm::{
    BlobError, Head, NativeHeader, NativeLstm, NativeLstmEstimator, NativeModel,
};
#[cfg(feature = "std")]
pub use shared_native_lstm::SharedNativeLstmEstimator;

/// An estimator's setting error: core's [`SettingError`],
/// the one setting error of every part.
pub type EstimatorError = adaptigrip_core::SettingError;

pub(crate) use adaptigrip_core::SettingError;

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
