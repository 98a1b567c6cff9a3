//! The native LSTM estimator over a blob it shares, for hosts that build many estimators from
//! one model (a benchmark's runs) and must not copy or leak the weights for each.

use crate::native_lstm::{BlobError, NativeHeader, NativeLstmEstimator};
use adaptigrip_core::{Sample, StiffnessEstimator};
use std::sync::Arc;

/// The borrowing estimator, as self_cell's dependent type.
type Borrowing<'a> = NativeLstmEstimator<'a, 2, 64>;

// The estimator borrows its weights in place (as the firmware needs, from flash), so an owned
// variant must keep the blob and a borrow of it in one value: a self-referential struct, which
// safe Rust cannot write by hand. self_cell builds it without unsafe code here.
self_cell::self_cell!(
    struct SharedCell {
        owner: Arc<[u8]>,
        #[covariant]
        dependent: Borrowing,
    }
);

/// A [`NativeLstmEstimator`] of the shipped shape (at most 2 layers of 64 units) that owns a
/// share of its blob: `'static`, `Send`, built from an `Arc<[u8]>` that any number of
/// estimators share, one copy of the weights for all. It computes exactly what the borrowing
/// estimator computes.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// use adaptigrip_estimators::{NativeLstmEstimator, SharedNativeLstmEstimator};
/// // The shipped model's blob (`adaptigrip export-native` writes it from the ONNX model).
/// let blob = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/lstm.bin")).unwrap();
/// let shared: std::sync::Arc<[u8]> = blob.clone().into();
/// let mut owned = SharedNativeLstmEstimator::new(shared.clone()).unwrap();
/// let mut borrowing: NativeLstmEstimator = NativeLstmEstimator::from_blob(&blob).unwrap();
/// for i in 0..50 {
///     let s = Sample::new(i as f64 * 0.01, 1.0 + 0.02 * i as f64, 2.0 + 0.04 * i as f64);
///     assert_eq!(owned.update(&s).to_bits(), borrowing.update(&s).to_bits());
/// }
/// ```
pub struct SharedNativeLstmEstimator(SharedCell);

impl SharedNativeLstmEstimator {
    /// Parses and validates `blob` (as [`NativeLstmEstimator::from_blob`]) and builds the
    /// estimator over it.
    pub fn new(blob: Arc<[u8]>) -> Result<Self, BlobError> {
        SharedCell::try_new(blob, |bytes| NativeLstmEstimator::from_blob(bytes)).map(Self)
    }

    /// The model's header.
    pub fn header(&self) -> &NativeHeader {
        self.0.borrow_dependent().header()
    }

    /// The blob this estimator shares.
    pub fn blob(&self) -> &Arc<[u8]> {
        self.0.borrow_owner()
    }
}

impl core::fmt::Debug for SharedNativeLstmEstimator {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SharedNativeLstmEstimator")
            .field("blob_bytes", &self.blob().len())
            .finish_non_exhaustive()
    }
}

impl StiffnessEstimator for SharedNativeLstmEstimator {
    fn update(&mut self, sample: &Sample) -> f64 {
        self.0
            .with_dependent_mut(|_, estimator| estimator.update(sample))
    }

    fn reset(&mut self) {
        self.0.with_dependent_mut(|_, estimator| estimator.reset());
    }

    fn period_s(&self) -> Option<f64> {
        self.0.borrow_dependent().period_s()
    }
}
