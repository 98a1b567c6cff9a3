//! Estimator accuracy on the paper's validation protocol: per-sequence loss
//! mean_t(η² + 1/η² − 2), η = k̂/k, then its mean and variance over sequences.

use crate::dataset::{sequence_loss, Sequence};
use adaptigrip::core::StiffnessEstimator;
use rayon::prelude::*;
use serde::Serialize;

/// One estimator's figures.
#[derive(Debug, Clone, Serialize)]
pub struct EstimatorScore {
    /// The estimator's name.
    pub name: String,
    /// Mean over sequences of the per-sequence loss.
    pub mean_loss: f64,
    /// Population variance over sequences of the per-sequence loss.
    pub var_loss: f64,
    /// Median of the per-sequence loss (robust to the few hopeless sequences).
    pub median_loss: f64,
    /// Trainable parameters (the LSTM only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<u64>,
}

/// Runs a fresh estimator (made by `make`, reset between sequences) over every sequence
/// and returns the per-sequence estimates.
pub fn estimate_all<E, F>(
    sequences: &[Sequence],
    period_s: f64,
    make: F,
) -> anyhow::Result<Vec<Vec<f64>>>
where
    E: StiffnessEstimator,
    F: Fn() -> anyhow::Result<E> + Sync,
{
    sequences
        .par_iter()
        .map_init(&make, |estimator, sequence| {
            let estimator = estimator.as_mut().map_err(|e| anyhow::anyhow!("{e:#}"))?;
            estimator.reset();
            Ok(sequence
                .samples(period_s)
                .map(|s| estimator.update(&s))
                .collect())
        })
        .collect()
}

/// Mean, variance and median of the per-sequence losses of `estimates`.
pub fn score(
    name: &str,
    sequences: &[Sequence],
    estimates: &[Vec<f64>],
    params: Option<u64>,
) -> EstimatorScore {
    let mut losses: Vec<f64> = sequences
        .iter()
        .zip(estimates)
        .map(|(s, e)| {
            let truth: Vec<f64> = s.stiffness_n_per_mm.iter().map(|&k| k as f64).collect();
            sequence_loss(e, &truth)
        })
        .collect();
    let n = losses.len().max(1) as f64;
    let mean = losses.iter().sum::<f64>() / n;
    let var = losses.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n;
    losses.sort_by(f64::total_cmp);
    let median = losses.get(losses.len() / 2).copied().unwrap_or(0.0);
    EstimatorScore {
        name: name.to_string(),
        mean_loss: mean,
        var_loss: var,
        median_loss: median,
        params,
    }
}
