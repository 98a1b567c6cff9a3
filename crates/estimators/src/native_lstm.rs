//! The LSTM residual estimator without ONNX Runtime: the network written out on `f32`
//! arrays, `no_std` and allocation-free, reading its weights from a compact blob.
//!
//! [`NativeLstmEstimator`] computes what the exported ONNX graph computes (see
//! `training/common.py`, `ResidualLSTM`): the same front end as
//! [`LstmEstimator`](crate::LstmEstimator) ([`LstmFrontEnd`]: its own LSM and the features
//! z), then the model's PyTorch LSTM cells (at most `LAYERS` layers of `HIDDEN` units, the
//! estimator's const-generic capacity; 2 × 64 by default, the shipped model), then the
//! output head. The residual head (`head` 1, [`Head::Residual`]) is
//!
//! ```text
//! r = R · tanh(w·h_top + b)
//! u = ln k̂_E + r
//! k̂ = exp(softclamp(u, ln k_min, ln k_max, β)),
//! softclamp(u) = hi − softplus(β (hi − y)) / β,  y = lo + softplus(β (u − lo)) / β
//! ```
//!
//! and the result, as `f64`, clamped to the stiffness bounds.
//!
//! **Why `f32`.** The network was trained and exported in `f32`, and ONNX Runtime runs it in
//! `f32`, so `f32` is what reproduces it (parity with PyTorch is checked to 1e-4 relative on
//! the shipped fixture; the measured figure is about 1e-6). The Cortex-M4F's FPU is single
//! precision only: `f64` there is software floating point, an order of magnitude slower,
//! for accuracy the weights do not have. The front end (LSM and features) stays in `f64`, as
//! in training, and casts z to `f32` as the contract says.
//!
//! **Storage.** The estimator borrows the blob (`&'a [u8]`, e.g. `include_bytes!` in flash)
//! and reads the little-endian weights in place; its own state is `2 · LAYERS · HIDDEN`
//! floats (1 KiB for the default 2 × 64), fixed by the const generics.
//!
//! With the gated head (`head` 2, [`Head::Gated`]) the FC has three outputs (a, g, b) and
//!
//! ```text
//! u_res  = ln k̂_E + R · tanh(a)                  the residual on the LSM
//! u_free = (lo + hi)/2 + (hi − lo)/2 · tanh(b)    a free estimate within the bounds
//! u      = σ(g) · u_res + (1 − σ(g)) · u_free      the network leaves the LSM where it knows better
//! ```
//!
//! before the same soft clamp (lo, hi = ln k_min, ln k_max).
//!
//! # The blob format (`format_version` 2)
//!
//! Every number is little-endian. The header is 416 bytes, so the weights start 8-byte
//! aligned relative to the blob.
//!
//! | offset | size | type | field |
//! | ---: | ---: | --- | --- |
//! | 0 | 8 | bytes | `magic`: `ADGLSTM\0` ([`MAGIC`]) |
//! | 8 | 2 | u16 | `format_version`: 2 ([`FORMAT_VERSION`]) |
//! | 10 | 2 | u16 | `head`: 1 = residual, 2 = gated ([`Head`]) |
//! | 12 | 32 | ASCII | `feature_version`, zero-padded: a [`FeatureSet`]'s version |
//! | 44 | 2 | u16 | `inputs` n: features per step, the feature set's count |
//! | 46 | 2 | u16 | `layers` L (1..=16) |
//! | 48 | 2 | u16 | `hidden` H (1..=1024) |
//! | 50 | 2 | u16 | `lsm.window` |
//! | 52 | 4 | u32 | `parameters`: the number of f32 weights that follow |
//! | 56 | 128 | 16 × f64 | `feature_mean` (the first n used, the rest 0) |
//! | 184 | 128 | 16 × f64 | `feature_std` (the first n used, the rest 1) |
//! | 312 | 16 | 2 × f64 | `stiffness_bounds`: k_min, k_max in N/mm |
//! | 328 | 8 | f64 | `lsm.hold_threshold_n` |
//! | 336 | 8 | f64 | `lsm.min_force_span_n` |
//! | 344 | 8 | f64 | `lsm.min_stiffness_n_per_mm` |
//! | 352 | 8 | f64 | `lsm.max_stiffness_n_per_mm` |
//! | 360 | 8 | f64 | `lsm.initial_stiffness_n_per_mm` |
//! | 368 | 8 | f64 | `period_s`: the training period |
//! | 376 | 4 | f32 | `residual_bound` R |
//! | 380 | 4 | f32 | `clamp_beta` β |
//! | 384 | 32 | bytes | `source_sha256`: SHA-256 of the ONNX model the weights are from (zeros: unknown) |
//! | 416 | 4 · P | f32 | the weights, below |
//! | 416 + 4P | 4 | u32 | `crc32`: CRC-32 (ISO-HDLC, zlib's) of every byte before it |
//!
//! The weights, with PyTorch's names and layouts (row-major, gate rows in PyTorch's order
//! i, f, g, o), for each layer l in 0..L with input width n_0 = n, n_l = H:
//! `lstm.weight_ih_l{l}` `[4H × n_l]`, `lstm.weight_hh_l{l}` `[4H × H]`, `lstm.bias_ih_l{l}`
//! `[4H]`, `lstm.bias_hh_l{l}` `[4H]`; then `fc.weight` `[m × H]` and `fc.bias` `[m]`, m the
//! head's outputs (1 residual, 3 gated). So P = Σ_l 4H (n_l + H + 2) + m(H + 1) (51,265 for
//! the residual 2 × 64 on 4 features).
//!
//! [`NativeModel::parse`] checks, in this order: the magic, the format version, the header's
//! length, the head, the feature version, the dimensions and the parameter count, the total
//! length, the CRC, then every field's value (finite, in range, valid LSM settings) and that
//! every weight is finite. Any failure is a [`BlobError`] naming the field; parsing never
//! panics, whatever the bytes.
//!
//! ```
//! use adaptigrip_core::{Sample, StiffnessEstimator};
//! use adaptigrip_estimators::{NativeLstmEstimator, NativeModel};
//! # fn blob() -> Vec<u8> {
//! #     let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/lstm.bin");
//! #     std::fs::read(path).unwrap()
//! # }
//! let bytes: Vec<u8> = blob(); // models/lstm.bin; on a device: include_bytes!
//! let mut lstm: NativeLstmEstimator = NativeLstmEstimator::new(NativeModel::parse(&bytes)?)?;
//! let k = lstm.update(&Sample::new(0.0, 0.5, 0.1));
//! assert!(k > 0.0 && lstm.period_s() == Some(0.01));
//! # Ok::<(), adaptigrip_estimators::BlobError>(())
//! ```

use crate::lstm_features::{FeatureNormalization, FeatureSet, LstmFrontEnd, MAX_FEATURES};
use crate::LsmSettings;
use adaptigrip_core::{Sample, StiffnessEstimator};

/// The blob's first 8 bytes.
pub const MAGIC: [u8; 8] = *b"ADGLSTM\0";
/// The blob format this build reads and writes.
pub const FORMAT_VERSION: u16 = 2;
/// Bytes before the weights.
pub const HEADER_LEN: usize = 416;

/// The network's output head: how the FC's outputs and k̂_E make ln k̂ (see the
/// [module docs](self)).
///
/// ```
/// use adaptigrip_estimators::Head;
/// assert_eq!(Head::Gated.outputs(), 3);
/// assert_eq!(Head::from_code(1), Some(Head::Residual));
/// assert_eq!(Head::from_arch("gated"), Some(Head::Gated));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// `ln k̂ = softclamp(ln k̂_E + R tanh(a))`: a bounded correction of the LSM.
    Residual,
    /// A gated blend of the residual and a free estimate within the bounds.
    Gated,
}

impl Head {
    /// The blob's `head` code.
    pub const fn code(self) -> u16 {
        match self {
            Head::Residual => 1,
            Head::Gated => 2,
        }
    }

    /// The head of a blob's `head` code, if this build computes it.
    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            1 => Some(Head::Residual),
            2 => Some(Head::Gated),
            _ => None,
        }
    }

    /// The head of a model metadata's `architecture.arch` (`residual`, `gated`).
    pub fn from_arch(arch: &str) -> Option<Self> {
        match arch {
            "residual" => Some(Head::Residual),
            "gated" => Some(Head::Gated),
            _ => None,
        }
    }

    /// How many values the FC feeds it.
    pub const fn outputs(self) -> usize {
        match self {
            Head::Residual => 1,
            Head::Gated => 3,
        }
    }
}
/// Most layers a blob may declare.
pub const MAX_LAYERS: usize = 16;
/// Most hidden units per layer a blob may declare.
pub const MAX_HIDDEN: usize = 1024;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Why a blob is refused. Each variant names the field that is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BlobError {
    /// The blob ends inside `field`.
    #[error("blob truncated: {len} bytes, {field} needs {needed}")]
    Truncated {
        /// The field that does not fit.
        field: &'static str,
        /// Bytes the blob needs to hold it.
        needed: usize,
        /// Bytes the blob has.
        len: usize,
    },
    /// The first bytes are not [`MAGIC`].
    #[error("magic is not ADGLSTM\\0: not an adaptigrip native LSTM blob")]
    Magic,
    /// A format version this build does not read.
    #[error("format_version is {found}, this build reads {FORMAT_VERSION}")]
    FormatVersion {
        /// The blob's version.
        found: u16,
    },
    /// An output head this build does not compute.
    #[error("head is {found}, this build computes 1 (residual) and 2 (gated)")]
    Head {
        /// The blob's head.
        found: u16,
    },
    /// The features the network was trained on are not the ones this build computes.
    #[error("feature_version is not one this build computes (adaptigrip-features-v1, -v2)")]
    FeatureVersion,
    /// A dimension (`inputs`, `layers`, `hidden`, `parameters`) out of range or inconsistent.
    #[error("{field} is {found}: {rule}")]
    Dimension {
        /// The dimension.
        field: &'static str,
        /// Its value.
        found: u64,
        /// What it must be.
        rule: &'static str,
    },
    /// The blob's length is not what its dimensions imply.
    #[error("length is {found} bytes, the dimensions imply {expected}")]
    Length {
        /// The blob's length.
        found: usize,
        /// Header, weights and CRC.
        expected: usize,
    },
    /// The CRC does not match: the blob is corrupt.
    #[error("crc32 is {stored:#010x}, the bytes give {computed:#010x}: the blob is corrupt")]
    Crc {
        /// The CRC stored at the end.
        stored: u32,
        /// The CRC of the bytes before it.
        computed: u32,
    },
    /// A header field's value is out of range.
    #[error("{field} = {value}: {rule}")]
    Field {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// A weight is NaN or infinite.
    #[error("{tensor} of layer {layer}: element {index} is not finite")]
    Weight {
        /// Which tensor (`weight_ih`, `weight_hh`, `bias_ih`, `bias_hh`, `fc.weight`,
        /// `fc.bias`; the head's tensors count as layer L).
        tensor: &'static str,
        /// Its layer.
        layer: usize,
        /// The element's index within the tensor.
        index: usize,
    },
    /// The model is larger than the estimator's capacity.
    #[error("the model is {layers} x {hidden}, this estimator holds at most {want_layers} x {want_hidden}")]
    Shape {
        /// The model's layers.
        layers: usize,
        /// The model's hidden units.
        hidden: usize,
        /// The estimator's capacity `LAYERS`.
        want_layers: usize,
        /// The estimator's capacity `HIDDEN`.
        want_hidden: usize,
    },
}

/// Everything in a blob but the weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NativeHeader {
    /// The output head.
    pub head: Head,
    /// LSTM layers.
    pub layers: usize,
    /// Hidden units per layer.
    pub hidden: usize,
    /// The feature set and its standardization.
    pub normalization: FeatureNormalization,
    /// The clamp of the output, `[k_min, k_max]` in N/mm; also the soft clamp's bounds.
    pub stiffness_bounds_n_per_mm: [f64; 2],
    /// The settings of the LSM the network corrects (those of its training data).
    pub lsm: LsmSettings,
    /// The period of the training sequences, in seconds.
    pub period_s: f64,
    /// The bound R of the log-space correction.
    pub residual_bound: f32,
    /// The sharpness β of the soft clamp.
    pub clamp_beta: f32,
    /// SHA-256 of the ONNX model the weights come from (all zeros when unknown).
    pub source_sha256: [u8; 32],
}

impl NativeHeader {
    /// The number of f32 weights of a `layers` × `hidden` network on `inputs` features
    /// with `head`, if it fits in `u32`.
    pub fn parameter_count(
        inputs: usize,
        layers: usize,
        hidden: usize,
        head: Head,
    ) -> Option<usize> {
        let mut total = hidden.checked_add(1)?.checked_mul(head.outputs())?;
        let features = inputs;
        for l in 0..layers {
            let inputs = if l == 0 { features } else { hidden };
            let per_layer = hidden
                .checked_mul(4)?
                .checked_mul(inputs.checked_add(hidden)?.checked_add(2)?)?;
            total = total.checked_add(per_layer)?;
        }
        u32::try_from(total).ok().map(|_| total)
    }

    /// Features per step.
    pub fn inputs(&self) -> usize {
        self.normalization.features().len()
    }

    /// The blob's length for this header: header, weights and CRC.
    pub fn blob_len(&self) -> Option<usize> {
        Self::parameter_count(self.inputs(), self.layers, self.hidden, self.head)?
            .checked_mul(4)?
            .checked_add(HEADER_LEN + 4)
    }
}

/// Reads fixed-size fields without panicking.
struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take<const N: usize>(&self, at: usize, field: &'static str) -> Result<[u8; N], BlobError> {
        at.checked_add(N)
            .and_then(|end| self.bytes.get(at..end))
            .and_then(|slice| slice.try_into().ok())
            .ok_or(BlobError::Truncated {
                field,
                needed: at.saturating_add(N),
                len: self.bytes.len(),
            })
    }
    /// A `u16` dimension that must lie in `range`.
    fn dimension(
        &self,
        at: usize,
        field: &'static str,
        range: core::ops::RangeInclusive<usize>,
        rule: &'static str,
    ) -> Result<usize, BlobError> {
        let value = usize::from(self.u16(at, field)?);
        if range.contains(&value) {
            Ok(value)
        } else {
            Err(BlobError::Dimension {
                field,
                found: value as u64,
                rule,
            })
        }
    }
    fn u16(&self, at: usize, field: &'static str) -> Result<u16, BlobError> {
        self.take(at, field).map(u16::from_le_bytes)
    }
    fn u32(&self, at: usize, field: &'static str) -> Result<u32, BlobError> {
        self.take(at, field).map(u32::from_le_bytes)
    }
    fn f32(&self, at: usize, field: &'static str) -> Result<f32, BlobError> {
        self.take(at, field).map(f32::from_le_bytes)
    }
    fn f64(&self, at: usize, field: &'static str) -> Result<f64, BlobError> {
        self.take(at, field).map(f64::from_le_bytes)
    }
}

/// A setting check's failure ([`crate::SettingError::require`] and the settings' `validate`) as the blob
/// field's: an [`LsmSettings`] field gets its `lsm.` prefix, any other keeps its name.
fn field_error(e: crate::EstimatorError) -> BlobError {
    let crate::SettingError {
        setting,
        value,
        rule,
    } = e;
    let field = match setting {
        "window" => "lsm.window",
        "hold_threshold_n" => "lsm.hold_threshold_n",
        "min_force_span_n" => "lsm.min_force_span_n",
        "min_stiffness_n_per_mm" => "lsm.min_stiffness_n_per_mm",
        "max_stiffness_n_per_mm" => "lsm.max_stiffness_n_per_mm",
        "initial_stiffness_n_per_mm" => "lsm.initial_stiffness_n_per_mm",
        other => other,
    };
    BlobError::Field { field, value, rule }
}

/// The `feature_version` field of `set`: its version, zero-padded to 32 bytes.
fn feature_version_field(set: FeatureSet) -> [u8; 32] {
    let mut field = [0u8; 32];
    let version = set.version().as_bytes();
    field[..version.len()].copy_from_slice(version);
    field
}

/// The weights of one LSTM layer, borrowed from the blob (little-endian f32).
#[derive(Clone, Copy, Debug)]
pub struct LayerWeights<'a> {
    inputs: usize,
    weight_ih: &'a [u8],
    weight_hh: &'a [u8],
    bias_ih: &'a [u8],
    bias_hh: &'a [u8],
}

impl LayerWeights<'_> {
    /// The layer's input width (the features for the first layer, `hidden` after it).
    pub fn inputs(&self) -> usize {
        self.inputs
    }
}

/// A parsed, validated blob: the header and the weights, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct NativeModel<'a> {
    header: NativeHeader,
    weights: &'a [u8],
}

impl<'a> NativeModel<'a> {
    /// Parses and validates a blob (see the [module docs](self) for the format and the
    /// checks). Never panics.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, BlobError> {
        let r = Reader { bytes };
        if r.take::<8>(0, "magic")? != MAGIC {
            return Err(BlobError::Magic);
        }
        let version = r.u16(8, "format_version")?;
        if version != FORMAT_VERSION {
            return Err(BlobError::FormatVersion { found: version });
        }
        r.take::<HEADER_LEN>(0, "header")?;
        let code = r.u16(10, "head")?;
        let head = Head::from_code(code).ok_or(BlobError::Head { found: code })?;
        let version = r.take::<32>(12, "feature_version")?;
        let features = FeatureSet::ALL
            .into_iter()
            .find(|&set| feature_version_field(set) == version)
            .ok_or(BlobError::FeatureVersion)?;
        let inputs = features.len();
        r.dimension(
            44,
            "inputs",
            inputs..=inputs,
            "must be the feature set's number of features",
        )?;
        let layers = r.dimension(46, "layers", 1..=MAX_LAYERS, "must be in 1..=16")?;
        let hidden = r.dimension(48, "hidden", 1..=MAX_HIDDEN, "must be in 1..=1024")?;
        let window = r.u16(50, "lsm.window")?;
        let parameters = r.u32(52, "parameters")?;
        let expected_parameters = NativeHeader::parameter_count(inputs, layers, hidden, head)
            .ok_or(BlobError::Dimension {
                field: "parameters",
                found: parameters.into(),
                rule: "layers x hidden overflow",
            })?;
        if parameters as usize != expected_parameters {
            return Err(BlobError::Dimension {
                field: "parameters",
                found: parameters.into(),
                rule: "must equal the count the layers and hidden units imply",
            });
        }
        let weights_len = expected_parameters * 4;
        let expected_len = HEADER_LEN + weights_len + 4;
        if bytes.len() != expected_len {
            return Err(BlobError::Length {
                found: bytes.len(),
                expected: expected_len,
            });
        }
        let stored = r.u32(expected_len - 4, "crc32")?;
        let computed = CRC32.checksum(bytes.get(..expected_len - 4).unwrap_or_default());
        if stored != computed {
            return Err(BlobError::Crc { stored, computed });
        }

        let mut mean = [0.0f64; MAX_FEATURES];
        let mut std = [0.0f64; MAX_FEATURES];
        for i in 0..inputs {
            mean[i] = r.f64(56 + 8 * i, "feature_mean")?;
            std[i] = r.f64(184 + 8 * i, "feature_std")?;
        }
        let normalization = FeatureNormalization::new(features, &mean[..inputs], &std[..inputs])
            .map_err(field_error)?;
        let lo = r.f64(312, "stiffness_bounds")?;
        let hi = r.f64(320, "stiffness_bounds")?;
        crate::SettingError::require(
            lo.is_finite() && lo > 0.0,
            "stiffness_bounds",
            lo,
            "k_min must be finite and > 0",
        )
        .map_err(field_error)?;
        crate::SettingError::require(
            hi.is_finite() && hi > lo,
            "stiffness_bounds",
            hi,
            "k_max must be finite and > k_min",
        )
        .map_err(field_error)?;
        let lsm = LsmSettings {
            window: usize::from(window),
            hold_threshold_n: r.f64(328, "lsm.hold_threshold_n")?,
            min_force_span_n: r.f64(336, "lsm.min_force_span_n")?,
            min_stiffness_n_per_mm: r.f64(344, "lsm.min_stiffness_n_per_mm")?,
            max_stiffness_n_per_mm: r.f64(352, "lsm.max_stiffness_n_per_mm")?,
            initial_stiffness_n_per_mm: r.f64(360, "lsm.initial_stiffness_n_per_mm")?,
        };
        lsm.validate().map_err(field_error)?;
        let period_s = r.f64(368, "period_s")?;
        crate::SettingError::require_positive("period_s", period_s).map_err(field_error)?;
        let residual_bound = r.f32(376, "residual_bound")?;
        crate::SettingError::require_positive("residual_bound", residual_bound.into())
            .map_err(field_error)?;
        let clamp_beta = r.f32(380, "clamp_beta")?;
        crate::SettingError::require_positive("clamp_beta", clamp_beta.into())
            .map_err(field_error)?;
        let source_sha256 = r.take::<32>(384, "source_sha256")?;
        let weights =
            bytes
                .get(HEADER_LEN..HEADER_LEN + weights_len)
                .ok_or(BlobError::Truncated {
                    field: "weights",
                    needed: HEADER_LEN + weights_len,
                    len: bytes.len(),
                })?;
        let model = Self {
            header: NativeHeader {
                head,
                layers,
                hidden,
                normalization,
                stiffness_bounds_n_per_mm: [lo, hi],
                lsm,
                period_s,
                residual_bound,
                clamp_beta,
                source_sha256,
            },
            weights,
        };
        model.check_weights()?;
        Ok(model)
    }

    /// Every tensor, in blob order: (name, layer, bytes).
    fn tensors(&self) -> impl Iterator<Item = (&'static str, usize, &'a [u8])> + '_ {
        let layers = (0..self.header.layers).flat_map(move |l| {
            let w = self.layer(l);
            [
                ("weight_ih", l, w.weight_ih),
                ("weight_hh", l, w.weight_hh),
                ("bias_ih", l, w.bias_ih),
                ("bias_hh", l, w.bias_hh),
            ]
        });
        let (fc_weight, fc_bias) = self.head();
        let l = self.header.layers;
        layers.chain([("fc.weight", l, fc_weight), ("fc.bias", l, fc_bias)])
    }

    fn check_weights(&self) -> Result<(), BlobError> {
        for (tensor, layer, bytes) in self.tensors() {
            if let Some(index) = floats(bytes).position(|v| !v.is_finite()) {
                return Err(BlobError::Weight {
                    tensor,
                    layer,
                    index,
                });
            }
        }
        Ok(())
    }

    /// The header.
    pub fn header(&self) -> &NativeHeader {
        &self.header
    }

    /// The number of f32 weights.
    pub fn parameters(&self) -> usize {
        self.weights.len() / 4
    }

    /// A sub-slice of the weights; empty if out of range (never, for a parsed blob).
    fn slice(&self, start: usize, len: usize) -> &'a [u8] {
        self.weights
            .get(start * 4..(start + len) * 4)
            .unwrap_or_default()
    }

    /// Offset (in floats) of layer `l`'s first weight.
    fn layer_offset(&self, l: usize) -> usize {
        let h = self.header.hidden;
        let n = self.header.inputs();
        (0..l)
            .map(|k| 4 * h * (if k == 0 { n } else { h } + h + 2))
            .sum()
    }

    /// Layer `l`'s weights (`l` < layers; a layer past the last is empty).
    pub fn layer(&self, l: usize) -> LayerWeights<'a> {
        let h = self.header.hidden;
        let inputs = if l == 0 { self.header.inputs() } else { h };
        let mut at = self.layer_offset(l);
        let mut next = |len: usize| {
            let s = if l < self.header.layers {
                self.slice(at, len)
            } else {
                &[]
            };
            at += len;
            s
        };
        LayerWeights {
            inputs,
            weight_ih: next(4 * h * inputs),
            weight_hh: next(4 * h * h),
            bias_ih: next(4 * h),
            bias_hh: next(4 * h),
        }
    }

    /// The output head's `fc.weight` `[m × H]` and `fc.bias` `[m]`, as little-endian bytes.
    fn head(&self) -> (&'a [u8], &'a [u8]) {
        let at = self.layer_offset(self.header.layers);
        let h = self.header.hidden;
        let m = self.header.head.outputs();
        (self.slice(at, m * h), self.slice(at + m * h, m))
    }
}

/// The little-endian f32 values of `bytes`.
pub(crate) fn floats(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// `Σ w_i x_i` over a row of little-endian weights, with eight partial sums (which the
/// compiler keeps in vector registers on the host; ONNX Runtime's summation order is its own
/// as well, and the difference is far below the parity tolerance).
#[inline]
fn dot(row: &[u8], x: &[f32]) -> f32 {
    // Where the row lies 4-byte aligned in memory (a blob loaded into a Vec, or compiled into
    // firmware with alignment), a little-endian target reads it as f32s directly: one load
    // per weight instead of four byte loads and the shifts to join them, which is most of
    // the step's instructions on a Cortex-M4.
    if cfg!(target_endian = "little") {
        if let Ok(weights) = bytemuck::try_cast_slice::<u8, f32>(row) {
            return dot_f32(weights, x);
        }
    }
    const LANES: usize = 8;
    let mut acc = [0.0f32; LANES];
    for (w, v) in row.chunks_exact(4 * LANES).zip(x.chunks_exact(LANES)) {
        let w: &[u8; 4 * LANES] = w.try_into().unwrap_or(&[0; 4 * LANES]);
        let v: &[f32; LANES] = v.try_into().unwrap_or(&[0.0; LANES]);
        for k in 0..LANES {
            let b = [w[4 * k], w[4 * k + 1], w[4 * k + 2], w[4 * k + 3]];
            acc[k] += f32::from_le_bytes(b) * v[k];
        }
    }
    let done = (x.len() / LANES) * LANES;
    let tail: f32 = floats(row.get(done * 4..).unwrap_or_default())
        .zip(x.get(done..).unwrap_or_default())
        .map(|(w, v)| w * v)
        .sum();
    let mut half = [0.0f32; LANES / 2];
    for (k, h) in half.iter_mut().enumerate() {
        *h = acc[k] + acc[k + LANES / 2];
    }
    (half[0] + half[2]) + (half[1] + half[3]) + tail
}

/// [`dot`] over weights already in f32: the same eight partial sums in the same order, as
/// eight named accumulators so that they stay in FPU registers (a Cortex-M4 has 32) whatever
/// the optimisation level, instead of an array in memory loaded and stored every term.
#[inline]
fn dot_f32(row: &[f32], x: &[f32]) -> f32 {
    let (mut a0, mut a1, mut a2, mut a3) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let (mut a4, mut a5, mut a6, mut a7) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let mut w_chunks = row.chunks_exact(8);
    let mut x_chunks = x.chunks_exact(8);
    for (w, v) in (&mut w_chunks).zip(&mut x_chunks) {
        a0 += w[0] * v[0];
        a1 += w[1] * v[1];
        a2 += w[2] * v[2];
        a3 += w[3] * v[3];
        a4 += w[4] * v[4];
        a5 += w[5] * v[5];
        a6 += w[6] * v[6];
        a7 += w[7] * v[7];
    }
    let done = (x.len() / 8) * 8;
    let tail: f32 = row
        .get(done..)
        .unwrap_or_default()
        .iter()
        .zip(x.get(done..).unwrap_or_default())
        .map(|(w, v)| w * v)
        .sum();
    ((a0 + a4) + (a2 + a6)) + ((a1 + a5) + (a3 + a7)) + tail
}

/// The four gate rows of one unit as f32 slices, where the blob allows it (see [`dot`]).
#[inline]
fn gate_rows_f32(rows: [&[u8]; 4]) -> Option<[&[f32]; 4]> {
    if !cfg!(target_endian = "little") {
        return None;
    }
    let [a, b, c, d] = rows.map(|r| bytemuck::try_cast_slice::<u8, f32>(r).ok());
    Some([a?, b?, c?, d?])
}

/// The dot products of four gate rows with one input: each input value is loaded once for
/// the four rows (on a Cortex-M4, 9 instructions per 4 multiply-adds instead of 12), with
/// two partial sums per row. The summation order differs from [`dot`]'s; both stay far
/// inside the parity tolerance against PyTorch (`check-model`).
#[inline]
fn dot4(rows: [&[f32]; 4], x: &[f32]) -> [f32; 4] {
    // Fixed-size chunks and zipped iterators: no bounds check inside the loop.
    let (x2, x_tail) = x.as_chunks::<2>();
    let [(r0, t0), (r1, t1), (r2, t2), (r3, t3)] = rows.map(|r| r.as_chunks::<2>());
    let (mut a0, mut a1, mut a2, mut a3) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let (mut b0, mut b1, mut b2, mut b3) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    let chunks = x2.iter().zip(r0).zip(r1).zip(r2).zip(r3);
    for ((((v, w0), w1), w2), w3) in chunks {
        a0 += w0[0] * v[0];
        a1 += w1[0] * v[0];
        a2 += w2[0] * v[0];
        a3 += w3[0] * v[0];
        b0 += w0[1] * v[1];
        b1 += w1[1] * v[1];
        b2 += w2[1] * v[1];
        b3 += w3[1] * v[1];
    }
    // An odd input width (the rows have the input's width): the last term.
    if let (Some(v), Some(w0), Some(w1), Some(w2), Some(w3)) = (
        x_tail.first(),
        t0.first(),
        t1.first(),
        t2.first(),
        t3.first(),
    ) {
        a0 += w0 * v;
        a1 += w1 * v;
        a2 += w2 * v;
        a3 += w3 * v;
    }
    [a0 + b0, a1 + b1, a2 + b2, a3 + b3]
}

fn weight(bytes: &[u8], i: usize) -> f32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(b) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        None => 0.0,
    }
}

/// tanh in f32 as a rational minimax approximation (the coefficients of Eigen's fast float
/// tanh): within 4.4e-7 of tanh everywhere (measured against f64 tanh on a 1e-4 grid over
/// [-12, 12]; beyond ±7.9 it is ±1 within that). Written here because the gate activations
/// are a third of a step's work on a Cortex-M4, and libm's `tanhf`/`expf` (correct to an ulp)
/// cost several times these dozen multiply-adds and one division; the network's parity
/// with PyTorch stays far inside its 1e-4 tolerance (`check-model`).
#[inline]
fn tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    if x.abs() < 4e-4 {
        return x;
    }
    let x2 = x * x;
    let mut p = -2.760_768_5e-16f32;
    for a in [
        2.000_188e-13,
        -8.604_672e-11,
        5.122_297e-8,
        1.485_722_4e-5,
        6.372_619_3e-4,
        4.893_524_6e-3,
    ] {
        p = p * x2 + a;
    }
    let mut q = 1.198_258_4e-6f32;
    for b in [1.185_347_1e-4, 2.268_434_6e-3, 4.893_525e-3] {
        q = q * x2 + b;
    }
    p * x / q
}

/// The logistic function through [`tanh`]: σ(x) = (1 + tanh(x/2)) / 2.
#[inline]
fn sigmoid(x: f32) -> f32 {
    0.5 + 0.5 * tanh(0.5 * x)
}

/// ln(1 + eˣ) without overflow.
fn softplus(x: f32) -> f32 {
    if x > 0.0 {
        x + libm::log1pf(libm::expf(-x))
    } else {
        libm::log1pf(libm::expf(x))
    }
}

/// The network: LSTM cells and the residual head over a parsed blob, with its recurrent
/// state in fixed arrays of capacity `LAYERS` × `HIDDEN` (the model's own layers and hidden
/// units may be fewer; the defaults are the shipped 2 × 64).
#[derive(Clone, Debug)]
pub struct NativeLstm<'a, const LAYERS: usize = 2, const HIDDEN: usize = 64> {
    model: NativeModel<'a>,
    layers: [LayerWeights<'a>; LAYERS],
    fc_weight: &'a [u8],
    fc_bias: [f32; 3],
    log_bounds: [f32; 2],
    /// The gated head's free estimate's centre and half-width, (lo + hi)/2 and (hi − lo)/2.
    free_centre_half: [f32; 2],
    h: [[f32; HIDDEN]; LAYERS],
    c: [[f32; HIDDEN]; LAYERS],
}

impl<'a, const LAYERS: usize, const HIDDEN: usize> NativeLstm<'a, LAYERS, HIDDEN> {
    /// The network of `model`, from zero state; the model must have at most `LAYERS`
    /// layers of at most `HIDDEN` units.
    pub fn new(model: NativeModel<'a>) -> Result<Self, BlobError> {
        let header = model.header();
        if header.layers > LAYERS || header.hidden > HIDDEN {
            return Err(BlobError::Shape {
                layers: header.layers,
                hidden: header.hidden,
                want_layers: LAYERS,
                want_hidden: HIDDEN,
            });
        }
        let (fc_weight, fc_bias) = model.head();
        let [lo, hi] = header.stiffness_bounds_n_per_mm;
        let m = header.head.outputs();
        let (log_lo, log_hi) = (libm::log(lo), libm::log(hi));
        Ok(Self {
            layers: core::array::from_fn(|l| model.layer(l)),
            fc_weight,
            fc_bias: core::array::from_fn(|i| if i < m { weight(fc_bias, i) } else { 0.0 }),
            // As the exported graph: the bounds' logarithms in f64, stored as f32 constants.
            log_bounds: [log_lo as f32, log_hi as f32],
            free_centre_half: [
                (0.5 * (log_lo + log_hi)) as f32,
                (0.5 * (log_hi - log_lo)) as f32,
            ],
            h: [[0.0; HIDDEN]; LAYERS],
            c: [[0.0; HIDDEN]; LAYERS],
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &NativeModel<'a> {
        &self.model
    }

    /// Zero state, as at the start of a sequence.
    pub fn reset(&mut self) {
        self.h = [[0.0; HIDDEN]; LAYERS];
        self.c = [[0.0; HIDDEN]; LAYERS];
    }

    /// The hidden state h of layer `l` (the model's `hidden` units; empty past its layers).
    pub fn hidden_state(&self, l: usize) -> &[f32] {
        self.state(&self.h, l)
    }

    /// The cell state c of layer `l` (the model's `hidden` units; empty past its layers).
    pub fn cell_state(&self, l: usize) -> &[f32] {
        self.state(&self.c, l)
    }

    fn state<'s>(&self, s: &'s [[f32; HIDDEN]; LAYERS], l: usize) -> &'s [f32] {
        let header = self.model.header();
        match s.get(l) {
            Some(row) if l < header.layers => row.get(..header.hidden).unwrap_or_default(),
            _ => &[],
        }
    }

    /// One step: the features z (the model's feature count; missing ones read as 0) and
    /// the LSM estimate k̂_E in, k̂ out (N/mm, not yet clamped; non-finite only if the state
    /// has become so). Allocation-free.
    pub fn step(&mut self, features: &[f32], lsm_n_per_mm: f32) -> f32 {
        let mut first = [0.0f32; MAX_FEATURES];
        let n0 = self.model.header().inputs().min(MAX_FEATURES);
        for (z, v) in first[..n0].iter_mut().zip(features) {
            *z = *v;
        }
        let header = self.model.header();
        // `new` checked layers <= LAYERS and hidden <= HIDDEN.
        let (layers, hidden) = (header.layers.min(LAYERS), header.hidden.min(HIDDEN));
        // The layer's input (the previous layer's new h) and its new h; only the model's
        // `hidden` units are touched, whatever the capacity.
        let mut input = [0.0f32; HIDDEN];
        let mut h_new = [0.0f32; HIDDEN];
        for l in 0..layers {
            let w = self.layers[l];
            let n = w.inputs;
            let x: &[f32] = if l == 0 {
                &first[..n0]
            } else {
                &input[..hidden]
            };
            let h_prev = &self.h[l][..hidden];
            for (j, h_out) in h_new[..hidden].iter_mut().enumerate() {
                let mut pre = [0.0f32; 4];
                let rows = |bytes: &'a [u8], len: usize| {
                    core::array::from_fn(|g| {
                        let row = g * hidden + j;
                        bytes
                            .get(row * len * 4..(row + 1) * len * 4)
                            .unwrap_or_default()
                    })
                };
                let ih: [&[u8]; 4] = rows(w.weight_ih, n);
                let hh: [&[u8]; 4] = rows(w.weight_hh, hidden);
                let sums: [(f32, f32); 4] = match (gate_rows_f32(ih), gate_rows_f32(hh)) {
                    (Some(ih), Some(hh)) => {
                        let (a, b) = (dot4(ih, x), dot4(hh, h_prev));
                        core::array::from_fn(|g| (a[g], b[g]))
                    }
                    _ => core::array::from_fn(|g| (dot(ih[g], x), dot(hh[g], h_prev))),
                };
                for (g, p) in pre.iter_mut().enumerate() {
                    let row = g * hidden + j;
                    let (ih_sum, hh_sum) = sums[g];
                    *p = ih_sum + weight(w.bias_ih, row) + (hh_sum + weight(w.bias_hh, row));
                }
                let i = sigmoid(pre[0]);
                let f = sigmoid(pre[1]);
                let g = tanh(pre[2]);
                let o = sigmoid(pre[3]);
                let c = f * self.c[l][j] + i * g;
                self.c[l][j] = c;
                *h_out = o * tanh(c);
            }
            self.h[l][..hidden].copy_from_slice(&h_new[..hidden]);
            core::mem::swap(&mut input, &mut h_new);
        }
        let top = &input[..hidden];
        let fc = |i: usize| {
            let row = self
                .fc_weight
                .get(i * hidden * 4..(i + 1) * hidden * 4)
                .unwrap_or_default();
            dot(row, top) + self.fc_bias[i]
        };
        let residual = libm::logf(lsm_n_per_mm) + header.residual_bound * libm::tanhf(fc(0));
        let u = match header.head {
            Head::Residual => residual,
            Head::Gated => {
                let gate = sigmoid(fc(1));
                let [centre, half] = self.free_centre_half;
                let free = centre + half * libm::tanhf(fc(2));
                gate * residual + (1.0 - gate) * free
            }
        };
        let [lo, hi] = self.log_bounds;
        let beta = header.clamp_beta;
        let y = lo + softplus(beta * (u - lo)) / beta;
        let log_k = hi - softplus(beta * (hi - y)) / beta;
        libm::expf(log_k)
    }

    fn state_is_finite(&self) -> bool {
        (0..self.model.header().layers).all(|l| {
            self.hidden_state(l)
                .iter()
                .chain(self.cell_state(l))
                .all(|v| v.is_finite())
        })
    }
}

/// The LSTM residual estimator on the native network: what
/// [`LstmEstimator`](crate::LstmEstimator) computes with ONNX Runtime, without it, `no_std`
/// and without allocation (see the [module docs](self)).
///
/// A step whose output or state is not finite (never seen on the shipped model) falls back
/// to the LSM estimate and clears the state, as the ONNX Runtime estimator does on a
/// runtime failure; [`failures`](Self::failures) counts them.
#[derive(Clone, Debug)]
pub struct NativeLstmEstimator<'a, const LAYERS: usize = 2, const HIDDEN: usize = 64> {
    front: LstmFrontEnd,
    net: NativeLstm<'a, LAYERS, HIDDEN>,
    estimate_n_per_mm: f64,
    failures: u64,
}

impl<'a, const LAYERS: usize, const HIDDEN: usize> NativeLstmEstimator<'a, LAYERS, HIDDEN> {
    /// The estimator of a parsed model of at most `LAYERS` layers of `HIDDEN` units.
    pub fn new(model: NativeModel<'a>) -> Result<Self, BlobError> {
        let header = *model.header();
        let front = LstmFrontEnd::new(header.lsm, header.normalization).map_err(field_error)?;
        let [lo, hi] = header.stiffness_bounds_n_per_mm;
        Ok(Self {
            // Before the first usable sample the LSM's initial value, within the bounds every
            // later estimate keeps.
            estimate_n_per_mm: front.initial_estimate_n_per_mm().clamp(lo, hi),
            front,
            net: NativeLstm::new(model)?,
            failures: 0,
        })
    }

    /// Parses `blob` and builds the estimator.
    pub fn from_blob(blob: &'a [u8]) -> Result<Self, BlobError> {
        Self::new(NativeModel::parse(blob)?)
    }

    /// The model's header.
    pub fn header(&self) -> &NativeHeader {
        self.net.model().header()
    }

    /// The network.
    pub fn network(&self) -> &NativeLstm<'a, LAYERS, HIDDEN> {
        &self.net
    }

    /// Steps whose output or state was not finite (the LSM estimate was used instead and
    /// the state was cleared).
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

impl<const LAYERS: usize, const HIDDEN: usize> StiffnessEstimator
    for NativeLstmEstimator<'_, LAYERS, HIDDEN>
{
    fn update(&mut self, sample: &Sample) -> f64 {
        let Some(inputs) = self.front.step(sample) else {
            return self.estimate_n_per_mm;
        };
        let [lo, hi] = self.header().stiffness_bounds_n_per_mm;
        let k = f64::from(self.net.step(inputs.features(), inputs.lsm_n_per_mm as f32));
        self.estimate_n_per_mm = if k.is_finite() && k > 0.0 && self.net.state_is_finite() {
            k.clamp(lo, hi)
        } else {
            self.failures += 1;
            self.net.reset();
            inputs.lsm_n_per_mm.clamp(lo, hi)
        };
        self.estimate_n_per_mm
    }

    fn reset(&mut self) {
        self.front.reset();
        self.net.reset();
        let [lo, hi] = self.header().stiffness_bounds_n_per_mm;
        self.estimate_n_per_mm = self.front.initial_estimate_n_per_mm().clamp(lo, hi);
    }

    /// The period of the sequences the network was trained on (the blob's `period_s`).
    fn period_s(&self) -> Option<f64> {
        Some(self.header().period_s)
    }
}

/// The weights of a network, owned, in blob order (the input of [`encode_blob`]).
#[cfg(feature = "std")]
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NativeWeights {
    /// Per layer: `weight_ih` `[4H × n_l]`, `weight_hh` `[4H × H]`, `bias_ih` `[4H]`,
    /// `bias_hh` `[4H]`, row-major, gates in PyTorch's order i, f, g, o.
    pub layers: Vec<[Vec<f32>; 4]>,
    /// `fc.weight` `[m × H]`, m the head's outputs.
    pub fc_weight: Vec<f32>,
    /// `fc.bias` `[m]`.
    pub fc_bias: Vec<f32>,
}

/// Writes a blob of `header` and `weights` (the [module docs](self) give the format), and
/// checks it by parsing it back. Fails if a tensor's length does not match the header's
/// dimensions (`parameters`) or the parse refuses a field.
#[cfg(feature = "std")]
pub fn encode_blob(header: &NativeHeader, weights: &NativeWeights) -> Result<Vec<u8>, BlobError> {
    let (l, h) = (header.layers, header.hidden);
    let dimension = |field, found: usize, rule| BlobError::Dimension {
        field,
        found: found as u64,
        rule,
    };
    if weights.layers.len() != l {
        return Err(dimension(
            "layers",
            weights.layers.len(),
            "the weights have another number of layers than the header",
        ));
    }
    for (k, tensors) in weights.layers.iter().enumerate() {
        let n = if k == 0 { header.inputs() } else { h };
        let want = [4 * h * n, 4 * h * h, 4 * h, 4 * h];
        for (t, w) in tensors.iter().zip(want) {
            if t.len() != w {
                return Err(dimension(
                    "parameters",
                    t.len(),
                    "a layer's tensor does not have the length the header implies",
                ));
            }
        }
    }
    let m = header.head.outputs();
    if weights.fc_weight.len() != m * h || weights.fc_bias.len() != m {
        return Err(dimension(
            "parameters",
            weights.fc_weight.len(),
            "fc.weight must have outputs x hidden elements and fc.bias one per output",
        ));
    }
    let parameters = NativeHeader::parameter_count(header.inputs(), l, h, header.head)
        .ok_or(dimension("parameters", 0, "layers x hidden overflow"))?;
    let narrow = |field, v: usize| {
        u16::try_from(v).map_err(|_| dimension(field, v, "does not fit in 16 bits"))
    };
    // A blob the reader would refuse is not written.
    header.normalization.validate().map_err(field_error)?;
    let mut out = Vec::with_capacity(HEADER_LEN + 4 * parameters + 4);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&header.head.code().to_le_bytes());
    out.extend_from_slice(&feature_version_field(header.normalization.features()));
    for (field, v) in [
        ("inputs", header.inputs()),
        ("layers", l),
        ("hidden", h),
        ("lsm.window", header.lsm.window),
    ] {
        out.extend_from_slice(&narrow(field, v)?.to_le_bytes());
    }
    out.extend_from_slice(&(parameters as u32).to_le_bytes());
    let n = &header.normalization;
    let lsm = &header.lsm;
    let padded = |values: &[f64], fill: f64| -> [f64; MAX_FEATURES] {
        core::array::from_fn(|i| values.get(i).copied().unwrap_or(fill))
    };
    for v in padded(n.mean(), 0.0)
        .iter()
        .chain(&padded(n.std(), 1.0))
        .chain(&header.stiffness_bounds_n_per_mm)
    {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [
        lsm.hold_threshold_n,
        lsm.min_force_span_n,
        lsm.min_stiffness_n_per_mm,
        lsm.max_stiffness_n_per_mm,
        lsm.initial_stiffness_n_per_mm,
        header.period_s,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&header.residual_bound.to_le_bytes());
    out.extend_from_slice(&header.clamp_beta.to_le_bytes());
    out.extend_from_slice(&header.source_sha256);
    debug_assert_eq!(out.len(), HEADER_LEN);
    let tensors = weights
        .layers
        .iter()
        .flatten()
        .chain([&weights.fc_weight, &weights.fc_bias])
        .flatten();
    for v in tensors {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let crc = CRC32.checksum(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    NativeModel::parse(&out)?;
    Ok(out)
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A small random network (layers × hidden) with weights from `seed`.
    fn weights(layers: usize, hidden: usize, seed: u64) -> NativeWeights {
        weights_for(Head::Residual, 4, layers, hidden, seed)
    }

    /// A small random network of `head` on `inputs` features.
    fn weights_for(
        head: Head,
        inputs: usize,
        layers: usize,
        hidden: usize,
        seed: u64,
    ) -> NativeWeights {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.6
        };
        let mut v = |n: usize| (0..n).map(|_| next()).collect::<Vec<f32>>();
        NativeWeights {
            layers: (0..layers)
                .map(|l| {
                    let n = if l == 0 { inputs } else { hidden };
                    [
                        v(4 * hidden * n),
                        v(4 * hidden * hidden),
                        v(4 * hidden),
                        v(4 * hidden),
                    ]
                })
                .collect(),
            fc_weight: v(head.outputs() * hidden),
            fc_bias: (0..head.outputs()).map(|i| 0.1 + 0.2 * i as f32).collect(),
        }
    }

    fn header(layers: usize, hidden: usize) -> NativeHeader {
        header_for(Head::Residual, FeatureSet::V1, layers, hidden)
    }

    fn header_for(head: Head, set: FeatureSet, layers: usize, hidden: usize) -> NativeHeader {
        let n = set.len();
        let mean: Vec<f64> = (0..n).map(|i| 0.5 - 0.1 * i as f64).collect();
        let std: Vec<f64> = (0..n).map(|i| 0.3 + 0.25 * i as f64).collect();
        NativeHeader {
            head,
            layers,
            hidden,
            normalization: FeatureNormalization::new(set, &mean, &std).unwrap(),
            stiffness_bounds_n_per_mm: [0.05, 8.0],
            lsm: LsmSettings::default(),
            period_s: 0.01,
            residual_bound: 4.0,
            clamp_beta: 8.0,
            source_sha256: [7; 32],
        }
    }

    fn blob(layers: usize, hidden: usize) -> Vec<u8> {
        encode_blob(&header(layers, hidden), &weights(layers, hidden, 3)).unwrap()
    }

    /// The PyTorch cell and head written plainly (separate loops, f64), to check the
    /// optimised step against.
    fn reference_step(
        w: &NativeWeights,
        hd: &NativeHeader,
        h: &mut [Vec<f64>],
        c: &mut [Vec<f64>],
        z: &[f32],
        lsm: f32,
    ) -> f64 {
        let hid = hd.hidden;
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let mut x: Vec<f64> = z.iter().map(|&v| v.into()).collect();
        for (l, [wih, whh, bih, bhh]) in w.layers.iter().enumerate() {
            let n = x.len();
            let gate = |r: usize| -> f64 {
                let a: f64 = (0..n).map(|k| f64::from(wih[r * n + k]) * x[k]).sum();
                let b: f64 = (0..hid)
                    .map(|k| f64::from(whh[r * hid + k]) * h[l][k])
                    .sum();
                a + b + f64::from(bih[r]) + f64::from(bhh[r])
            };
            let pre: Vec<f64> = (0..4 * hid).map(gate).collect();
            for j in 0..hid {
                let (i, f, g, o) = (
                    sig(pre[j]),
                    sig(pre[hid + j]),
                    pre[2 * hid + j].tanh(),
                    sig(pre[3 * hid + j]),
                );
                c[l][j] = f * c[l][j] + i * g;
                h[l][j] = o * c[l][j].tanh();
            }
            x = h[l].clone();
        }
        let fc = |o: usize| -> f64 {
            (0..hid)
                .map(|k| f64::from(w.fc_weight[o * hid + k]) * x[k])
                .sum::<f64>()
                + f64::from(w.fc_bias[o])
        };
        let sp = |v: f64| v.max(0.0) + (-v.abs()).exp().ln_1p();
        let (lo, hi) = (0.05f64.ln(), 8.0f64.ln());
        let beta = f64::from(hd.clamp_beta);
        let residual = f64::from(lsm).ln() + f64::from(hd.residual_bound) * fc(0).tanh();
        let u = match hd.head {
            Head::Residual => residual,
            Head::Gated => {
                let gate = sig(fc(1));
                let free = 0.5 * (lo + hi) + 0.5 * (hi - lo) * fc(2).tanh();
                gate * residual + (1.0 - gate) * free
            }
        };
        let yy = lo + sp(beta * (u - lo)) / beta;
        (hi - sp(beta * (hi - yy)) / beta).exp()
    }

    #[test]
    fn the_step_is_the_pytorch_lstm_and_its_head() {
        for (head, set) in [
            (Head::Residual, FeatureSet::V1),
            (Head::Gated, FeatureSet::V2),
            (Head::Residual, FeatureSet::V2),
        ] {
            step_matches_reference(head, set);
        }
    }

    fn step_matches_reference(head: Head, set: FeatureSet) {
        let (layers, hidden) = (2, 5);
        let hd = header_for(head, set, layers, hidden);
        let w = weights_for(head, set.len(), layers, hidden, 9);
        let bytes = encode_blob(&hd, &w).unwrap();
        let mut net = NativeLstm::<2, 5>::new(NativeModel::parse(&bytes).unwrap()).unwrap();
        let mut h = vec![vec![0.0; hidden]; layers];
        let mut c = h.clone();
        for t in 0..50 {
            let s = t as f32 * 0.1;
            let z: Vec<f32> = (0..set.len())
                .map(|i| (s * (1.0 + 0.3 * i as f32) + i as f32).sin())
                .collect();
            let lsm = 0.2 + 0.1 * t as f32;
            let got = f64::from(net.step(&z, lsm));
            let want = reference_step(&w, &hd, &mut h, &mut c, &z, lsm);
            assert!(
                ((got - want) / want).abs() < 1e-5,
                "step {t}: {got} vs {want}"
            );
            for (l, row) in h.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert!((f64::from(net.hidden_state(l)[j]) - v).abs() < 1e-5);
                    assert!((f64::from(net.cell_state(l)[j]) - c[l][j]).abs() < 1e-5);
                }
            }
            assert!(net.hidden_state(2).is_empty());
        }
    }

    #[test]
    fn a_blob_round_trips() {
        let bytes = blob(2, 3);
        assert_eq!(
            bytes.len(),
            header(2, 3).blob_len().unwrap(),
            "length formula"
        );
        let model = NativeModel::parse(&bytes).unwrap();
        assert_eq!(*model.header(), header(2, 3));
        assert_eq!(
            model.parameters(),
            NativeHeader::parameter_count(4, 2, 3, Head::Residual).unwrap()
        );
        assert_eq!(
            NativeHeader::parameter_count(4, 2, 64, Head::Residual),
            Some(51_265)
        );
        // The gated head on v2's 13 features: 9 more inputs, two more outputs.
        assert_eq!(
            NativeHeader::parameter_count(13, 2, 64, Head::Gated),
            Some(51_265 + 4 * 64 * 9 + 2 * 65)
        );
        let gated = header_for(Head::Gated, FeatureSet::V2, 2, 3);
        let bytes = encode_blob(&gated, &weights_for(Head::Gated, 13, 2, 3, 5)).unwrap();
        assert_eq!(bytes.len(), gated.blob_len().unwrap());
        assert_eq!(*NativeModel::parse(&bytes).unwrap().header(), gated);
    }

    #[test]
    fn each_check_names_its_field() {
        let good = blob(1, 3);
        let with_crc = |mut b: Vec<u8>| {
            let n = b.len() - 4;
            let crc = CRC32.checksum(&b[..n]);
            b[n..].copy_from_slice(&crc.to_le_bytes());
            b
        };
        let patched = |at: usize, bytes: &[u8]| {
            let mut b = good.clone();
            b[at..at + bytes.len()].copy_from_slice(bytes);
            with_crc(b)
        };
        let err = |b: &[u8]| NativeModel::parse(b).unwrap_err();
        assert_eq!(
            err(&good[..5]),
            BlobError::Truncated {
                field: "magic",
                needed: 8,
                len: 5
            }
        );
        assert_eq!(err(&patched(0, b"X")), BlobError::Magic);
        assert_eq!(
            err(&patched(8, &1u16.to_le_bytes())),
            BlobError::FormatVersion { found: 1 }
        );
        assert!(matches!(
            err(&good[..100]),
            BlobError::Truncated {
                field: "header",
                ..
            }
        ));
        assert_eq!(
            err(&patched(10, &3u16.to_le_bytes())),
            BlobError::Head { found: 3 }
        );
        assert_eq!(
            err(&patched(12, b"adaptigrip-features-v9")),
            BlobError::FeatureVersion
        );
        // Another head or feature set changes the parameter count: refused by it.
        for (at, bytes) in [
            (10, &2u16.to_le_bytes()[..]),
            (12, b"adaptigrip-features-v2"),
        ] {
            let e = err(&patched(at, bytes));
            assert!(matches!(e, BlobError::Dimension { .. }), "{e}");
        }
        for (at, field) in [
            (44, "inputs"),
            (46, "layers"),
            (48, "hidden"),
            (52, "parameters"),
        ] {
            let e = err(&patched(at, &0u16.to_le_bytes()));
            assert!(
                matches!(e, BlobError::Dimension { field: f, .. } if f == field),
                "{e}"
            );
        }
        assert!(matches!(
            err(&good[..good.len() - 1]),
            BlobError::Length { .. }
        ));
        let mut flipped = good.clone();
        flipped[HEADER_LEN] ^= 1;
        assert!(matches!(err(&flipped), BlobError::Crc { .. }));
        for (at, field) in [
            (56, "feature_mean"),
            (184 + 8, "feature_std"),
            (312, "stiffness_bounds"),
            (320, "stiffness_bounds"),
            (328, "lsm.hold_threshold_n"),
            (344, "lsm.min_stiffness_n_per_mm"),
            (360, "lsm.initial_stiffness_n_per_mm"),
            (368, "period_s"),
        ] {
            let e = err(&patched(at, &f64::NAN.to_le_bytes()));
            assert!(e.to_string().starts_with(field), "{field}: {e}");
        }
        let e = err(&patched(50, &1u16.to_le_bytes()));
        assert!(e.to_string().starts_with("lsm.window"), "{e}");
        for (at, field) in [(376, "residual_bound"), (380, "clamp_beta")] {
            let e = err(&patched(at, &(-1.0f32).to_le_bytes()));
            assert!(e.to_string().starts_with(field), "{field}: {e}");
        }
        let e = err(&patched(HEADER_LEN + 8, &f32::INFINITY.to_le_bytes()));
        assert_eq!(
            e,
            BlobError::Weight {
                tensor: "weight_ih",
                layer: 0,
                index: 2
            }
        );
        let e = NativeLstmEstimator::<1, 2>::from_blob(&good).unwrap_err();
        assert!(
            matches!(
                e,
                BlobError::Shape {
                    layers: 1,
                    hidden: 3,
                    ..
                }
            ),
            "{e}"
        );
        let e = NativeLstmEstimator::<0, 3>::from_blob(&good).unwrap_err();
        assert!(matches!(e, BlobError::Shape { .. }), "{e}");
        // A capacity larger than the model is fine.
        assert!(NativeLstmEstimator::<2, 8>::from_blob(&good).is_ok());
    }

    /// A normalization that is finite but absurd (a standard deviation of 1e-308 turns
    /// every input into an overflow, a mean of 1e308 into a constant) is refused naming the
    /// field, as a NaN is.
    #[test]
    fn an_absurd_normalization_is_refused_naming_the_field() {
        let good = blob(1, 3);
        let patched = |at: usize, v: f64| {
            let mut b = good.clone();
            b[at..at + 8].copy_from_slice(&v.to_le_bytes());
            let n = b.len() - 4;
            let crc = CRC32.checksum(&b[..n]);
            b[n..].copy_from_slice(&crc.to_le_bytes());
            b
        };
        for i in 0..4 {
            for v in [1e308, -1e308, 1e4, f64::INFINITY, f64::NAN] {
                let e = NativeModel::parse(&patched(56 + 8 * i, v)).unwrap_err();
                assert!(e.to_string().starts_with("feature_mean"), "{v}: {e}");
            }
            for v in [1e-308, 0.0, -1.0, 1e-7, 1e4, f64::INFINITY, f64::NAN] {
                let e = NativeModel::parse(&patched(184 + 8 * i, v)).unwrap_err();
                assert!(e.to_string().starts_with("feature_std"), "{v}: {e}");
            }
        }
        // The ends of the ranges are accepted.
        assert!(NativeModel::parse(&patched(56, -1e3)).is_ok());
        assert!(NativeModel::parse(&patched(184, 1e-6)).is_ok());
        assert!(NativeModel::parse(&patched(192, 1e3)).is_ok());
    }

    #[test]
    fn writer_refuses_weights_that_do_not_fit_the_header() {
        let mut w = weights(1, 3, 1);
        w.fc_weight.pop();
        assert!(encode_blob(&header(1, 3), &w).is_err());
        let mut w = weights(1, 3, 1);
        w.layers[0][1].push(0.0);
        assert!(encode_blob(&header(1, 3), &w).is_err());
        assert!(encode_blob(&header(2, 3), &weights(1, 3, 1)).is_err());
    }

    #[test]
    fn estimator_is_bounded_and_resets() {
        let bytes = blob(2, 4);
        let mut e = NativeLstmEstimator::<2, 4>::from_blob(&bytes).unwrap();
        assert_eq!(e.period_s(), Some(0.01));
        let run = |e: &mut NativeLstmEstimator<'_, 2, 4>| -> Vec<f64> {
            (0..200)
                .map(|i| {
                    let x = 0.01 * i as f64;
                    e.update(&Sample::new(x, 2.0 * x + 0.01 * (i % 3) as f64, x))
                })
                .collect()
        };
        let first = run(&mut e);
        assert!(first.iter().all(|k| (0.05..=8.0).contains(k)));
        assert!(e.update(&Sample::new(3.0, f64::NAN, 1.0)) == *first.last().unwrap());
        e.reset();
        assert_eq!(first, run(&mut e));
        assert_eq!(e.failures(), 0);
    }

    fn reading() -> impl Strategy<Value = f64> {
        prop_oneof![
            6 => -1.0..12.0f64,
            1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1e12), Just(1e12)],
        ]
    }

    /// A blob whose k_min lies above the LSM's initial 1 N/mm: before its first usable
    /// sample (a NaN reading) the estimator still answers within the bounds.
    #[test]
    fn the_estimate_before_the_first_sample_is_within_the_bounds() {
        let mut b = blob(1, 3);
        b[312..320].copy_from_slice(&1.5f64.to_le_bytes());
        let n = b.len() - 4;
        let crc = CRC32.checksum(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
        let mut e = NativeLstmEstimator::<1, 3>::from_blob(&b).unwrap();
        assert_eq!(e.update(&Sample::new(0.0, f64::NAN, 0.0)), 1.5);
        e.reset();
        assert_eq!(e.update(&Sample::new(0.0, f64::NAN, 0.0)), 1.5);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = NativeModel::parse(&bytes);
            let mut with_magic = MAGIC.to_vec();
            with_magic.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
            with_magic.extend_from_slice(&bytes);
            let _ = NativeModel::parse(&with_magic);
        }

        #[test]
        fn truncations_are_refused(cut in 0usize..1000) {
            let good = blob(1, 3);
            let cut = cut % good.len();
            prop_assert!(NativeModel::parse(&good[..cut]).is_err());
        }

        /// A corrupted byte with a recomputed CRC reaches the field checks: accepted or
        /// refused, never a panic, and an accepted blob's estimate stays in its bounds.
        #[test]
        fn corrupted_fields_never_panic(
            at in 0usize..HEADER_LEN + 64,
            value in any::<u8>(),
            readings in proptest::collection::vec((reading(), reading()), 1..40),
            gated in any::<bool>(),
        ) {
            let mut b = if gated {
                let h = header_for(Head::Gated, FeatureSet::V2, 1, 3);
                encode_blob(&h, &weights_for(Head::Gated, 13, 1, 3, 4)).unwrap()
            } else {
                blob(1, 3)
            };
            let at = at % (b.len() - 4);
            b[at] = value;
            let n = b.len() - 4;
            let crc = CRC32.checksum(&b[..n]);
            b[n..].copy_from_slice(&crc.to_le_bytes());
            if let Ok(mut e) = NativeLstmEstimator::<1, 3>::from_blob(&b) {
                let [lo, hi] = e.header().stiffness_bounds_n_per_mm;
                for (i, (f, x)) in readings.iter().enumerate() {
                    let k = e.update(&Sample::new(i as f64 * 0.01, *f, *x));
                    prop_assert!(k.is_finite() && k >= lo && k <= hi, "k = {k}");
                }
            }
        }
    }
}
