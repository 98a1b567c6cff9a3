//! Estimator accuracy on the paper's validation protocol: per-sequence loss
//! mean_t(η² + 1/η² − 2), η = k̂/k, then its mean and variance over sequences (the paper's
//! figures), its median and 90th percentile; and, because the loss is heavy-tailed and the
//! first steps after contact are where an estimator knows least, the per-step loss after the
//! first [`SETTLED_AFTER_STEPS`] steps of every sequence: its mean, median and 90th percentile.

use adaptigrip::core::StiffnessEstimator;
use adaptigrip::dataset::{sequence_loss, Sequence};
use adaptigrip::plants::Family;
use rayon::prelude::*;
use serde::Serialize;

/// Steps at the start of every sequence that the settled figures leave out.
pub const SETTLED_AFTER_STEPS: usize = 100;

/// Per-step loss figures over the steps after the first [`SETTLED_AFTER_STEPS`] of every
/// sequence, pooled over sequences.
#[derive(Debug, Clone, Serialize)]
pub struct StepLoss {
    /// Steps pooled.
    pub steps: usize,
    /// Their mean loss.
    pub mean_loss: f64,
    /// Their median loss.
    pub median_loss: f64,
    /// Their 90th-percentile loss.
    pub p90_loss: f64,
}

/// The per-sequence loss over the sequences of one generator family.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyScore {
    /// The family, `axis:family`.
    pub family: &'static str,
    /// Sequences drawn from it.
    pub sequences: usize,
    /// Their mean loss.
    pub mean_loss: f64,
    /// Their median loss.
    pub median_loss: f64,
    /// Their 90th-percentile loss.
    pub p90_loss: f64,
}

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
    /// 90th percentile of the per-sequence loss.
    pub p90_loss: f64,
    /// The per-step loss after the first [`SETTLED_AFTER_STEPS`] steps.
    pub after_100_steps: StepLoss,
    /// The per-sequence loss of the sequences of each generator family, for every family
    /// some sequence was drawn from (in family order).
    pub families: Vec<FamilyScore>,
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

/// The `q`-quantile (0..=1) of sorted values, nearest rank; 0 for none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * (sorted.len() - 1) as f64).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

/// The figures of the per-sequence losses of `estimates`.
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
    let families = Family::ALL
        .into_iter()
        .filter_map(|family| {
            let mut of: Vec<f64> = sequences
                .iter()
                .zip(&losses)
                .filter(|(s, _)| s.families.contains(&family))
                .map(|(_, &l)| l)
                .collect();
            if of.is_empty() {
                return None;
            }
            of.sort_by(f64::total_cmp);
            Some(FamilyScore {
                family: family.name(),
                sequences: of.len(),
                mean_loss: of.iter().sum::<f64>() / of.len() as f64,
                median_loss: quantile(&of, 0.5),
                p90_loss: quantile(&of, 0.9),
            })
        })
        .collect();
    let n = losses.len().max(1) as f64;
    let mean = losses.iter().sum::<f64>() / n;
    let var = losses.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n;
    losses.sort_by(f64::total_cmp);
    let median = losses.get(losses.len() / 2).copied().unwrap_or(0.0);
    let mut settled: Vec<f64> = sequences
        .iter()
        .zip(estimates)
        .flat_map(|(s, e)| {
            e.iter()
                .zip(&s.stiffness_n_per_mm)
                .skip(SETTLED_AFTER_STEPS)
                .map(|(k_hat, &k)| {
                    let eta = k_hat / f64::from(k);
                    eta * eta + 1.0 / (eta * eta) - 2.0
                })
        })
        .collect();
    let settled_mean = settled.iter().sum::<f64>() / settled.len().max(1) as f64;
    settled.sort_by(f64::total_cmp);
    EstimatorScore {
        name: name.to_string(),
        mean_loss: mean,
        var_loss: var,
        median_loss: median,
        p90_loss: quantile(&losses, 0.9),
        after_100_steps: StepLoss {
            steps: settled.len(),
            mean_loss: settled_mean,
            median_loss: quantile(&settled, 0.5),
            p90_loss: quantile(&settled, 0.9),
        },
        families,
        params,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each family's figures are over its own sequences only.
    #[test]
    fn family_figures_are_over_their_own_sequences() {
        let mut sequences: Vec<Sequence> = (0..10).map(|_| sequence(1.0, 10)).collect();
        for (i, s) in sequences.iter_mut().enumerate() {
            s.families = vec![if i < 4 {
                Family::LawBump
            } else {
                Family::LawPaper
            }];
        }
        // Sequence i estimates 1 + 0.1 i throughout.
        let estimates: Vec<Vec<f64>> = (0..10).map(|i| vec![1.0 + 0.1 * i as f64; 10]).collect();
        let s = score("x", &sequences, &estimates, None);
        let loss = |eta: f64| eta * eta + 1.0 / (eta * eta) - 2.0;
        assert_eq!(s.families.len(), 2);
        let bump = &s.families[1];
        assert_eq!((bump.family, bump.sequences), ("law:bump", 4));
        let mean = (0..4).map(|i| loss(1.0 + 0.1 * i as f64)).sum::<f64>() / 4.0;
        assert!((bump.mean_loss - mean).abs() < 1e-12);
        assert!((bump.p90_loss - loss(1.3)).abs() < 1e-12);
        let paper = &s.families[0];
        assert_eq!((paper.family, paper.sequences), ("law:paper", 6));
        assert!((paper.median_loss - loss(1.7)).abs() < 1e-12);
    }

    fn sequence(truth: f32, steps: usize) -> Sequence {
        Sequence {
            force_n: vec![1.0; steps],
            position_mm: vec![1.0; steps],
            lsm_n_per_mm: vec![1.0; steps],
            stiffness_n_per_mm: vec![truth; steps],
            families: Vec::new(),
        }
    }

    /// An estimate off by 2x for the first 100 steps and exact after: the per-sequence
    /// figures see the start, the settled ones do not.
    #[test]
    fn settled_figures_leave_out_the_first_steps() {
        let sequences: Vec<Sequence> = (0..10).map(|_| sequence(1.0, 200)).collect();
        let estimates: Vec<Vec<f64>> = (0..10)
            .map(|i| {
                (0..200)
                    .map(|t| if t < 100 { 2.0 } else { 1.0 + 0.1 * i as f64 })
                    .collect()
            })
            .collect();
        let s = score("x", &sequences, &estimates, None);
        assert_eq!(s.after_100_steps.steps, 10 * 100);
        // Per step after 100: eta = 1 + 0.1 i; the loss of eta 1.0 .. 1.9.
        let loss = |eta: f64| eta * eta + 1.0 / (eta * eta) - 2.0;
        let mean = (0..10).map(|i| loss(1.0 + 0.1 * i as f64)).sum::<f64>() / 10.0;
        assert!((s.after_100_steps.mean_loss - mean).abs() < 1e-12);
        assert!((s.after_100_steps.p90_loss - loss(1.8)).abs() < 1e-12);
        // Per sequence, the first 100 steps' loss of 2.25 counts half.
        let first = 0.5 * loss(2.0);
        assert!((s.median_loss - (first + 0.5 * loss(1.5))).abs() < 1e-12);
        assert!((s.p90_loss - (first + 0.5 * loss(1.8))).abs() < 1e-12);
    }
}
