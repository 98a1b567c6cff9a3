//! `adaptigrip eval-estimators`.

use super::gen_data::ClosedLoopArgs;
use crate::dataset::{
    closed_loop_json, make_split, read_split, DatasetSettings, Split, MAX_SEQUENCES,
};
use crate::evaluation::{estimate_all, score};
use adaptigrip::estimators::{Kalman, KalmanSettings, Lsm, LsmSettings, LstmEstimator};
use adaptigrip::report::plot::{line_chart, Series};
use adaptigrip::sim::combo::default_model_path;
use indicatif::{ProgressBar, ProgressDrawTarget};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A dataset directory from gen-data (its validation split is used).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["count", "seed", "closed_loop_fraction", "physical_fraction", "loop_estimator", "contact_step_fraction"])]
    data: Option<PathBuf>,
    /// Generate this many fresh sequences instead.
    #[arg(value_parser = super::whole_number::<usize>, long, value_name = "N", default_value_t = 2000)]
    count: usize,
    /// Seed of the fresh sequences (pick one the training never saw).
    #[arg(value_parser = super::whole_number::<u64>, long, value_name = "S", default_value_t = 2)]
    seed: u64,
    /// Force noise added to fresh sequences, in N.
    #[arg(long = "noise-n", value_name = "SIGMA", default_value_t = 0.0)]
    noise_n: f64,
    /// The closed-loop fresh sequences, made as gen-data's.
    #[command(flatten)]
    closed_loop: ClosedLoopArgs,
    /// Comma-separated estimators: lsm, kalman, lstm.
    #[arg(long, value_name = "LIST", default_value = "lsm,kalman,lstm")]
    estimators: String,
    /// The LSTM model (default: the shipped one).
    #[arg(long, value_name = "FILE.onnx")]
    model: Option<PathBuf>,
    /// Plot the estimates of sequence `--plot-sequence` against the truth (the paper's Fig. 5b).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Which sequence to plot.
    #[arg(value_parser = super::whole_number::<usize>, long, value_name = "I", default_value_t = 0)]
    plot_sequence: usize,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (period_s, sequences, source) = match &args.data {
        Some(dir) => {
            anyhow::ensure!(
                args.noise_n == 0.0,
                "--noise-n applies to fresh sequences; --data sequences carry their own noise"
            );
            let (manifest, sequences) = read_split(dir, Split::Val)?;
            // Checked by read_split: finite, in (0, 1] s.
            let period_s = manifest["period_s"]
                .as_f64()
                .ok_or_else(|| anyhow::anyhow!("{}: no period_s", dir.display()))?;
            (
                period_s,
                sequences,
                json!({ "data": dir, "manifest": manifest }),
            )
        }
        None => {
            anyhow::ensure!(
                (1..=MAX_SEQUENCES).contains(&args.count),
                "--count must be in [1, {MAX_SEQUENCES}] sequences, got {}",
                args.count
            );
            let settings = args.closed_loop.apply(DatasetSettings {
                seed: args.seed,
                noise_n: args.noise_n,
                ..DatasetSettings::default()
            })?;
            // The noise level and the fractions, named by their flags.
            settings.validate()?;
            let bar = ProgressBar::with_draw_target(
                Some(args.count as u64),
                ProgressDrawTarget::stderr(),
            );
            let sequences = make_split(&settings, Split::Val, args.count, &|| bar.inc(1));
            bar.finish_and_clear();
            (settings.generator.period_s, sequences, {
                let mut source = json!({
                    "seed": args.seed,
                    "count": args.count,
                    "noise_n": args.noise_n,
                });
                source
                    .as_object_mut()
                    .expect("an object")
                    .extend(closed_loop_json(&settings));
                source
            })
        }
    };
    anyhow::ensure!(
        !sequences.is_empty(),
        "no sequences to evaluate: the dataset of --data holds none"
    );
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let mut scores = Vec::new();
    let mut plotted = Vec::new();
    for name in args
        .estimators
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
    {
        let (estimates, params) = match name {
            "lsm" => (
                estimate_all(&sequences, period_s, || {
                    Ok(Lsm::new(LsmSettings::default())?)
                })?,
                None,
            ),
            "kalman" => (
                estimate_all(&sequences, period_s, || {
                    Ok(Kalman::new(KalmanSettings::default())?)
                })?,
                None,
            ),
            "lstm" => {
                let params = LstmEstimator::load(&model)?.metadata().parameters;
                (
                    estimate_all(&sequences, period_s, || Ok(LstmEstimator::load(&model)?))?,
                    Some(params),
                )
            }
            other => anyhow::bail!("unknown estimator \"{other}\" (expected lsm, kalman or lstm)"),
        };
        scores.push(score(name, &sequences, &estimates, params));
        if let Some(e) = estimates.get(args.plot_sequence) {
            plotted.push((name.to_string(), e.clone()));
        }
    }
    if let Some(path) = &args.plot {
        let sequence = sequences.get(args.plot_sequence).ok_or_else(|| {
            anyhow::anyhow!(
                "--plot-sequence {} is past the {} sequences",
                args.plot_sequence,
                sequences.len()
            )
        })?;
        let t = |i: usize| i as f64 * period_s;
        let mut series = vec![Series {
            label: "true k",
            points: sequence
                .stiffness_n_per_mm
                .iter()
                .enumerate()
                .map(|(i, &k)| (t(i), k as f64))
                .collect(),
            dashed: true,
            colour: None,
        }];
        for (name, e) in &plotted {
            series.push(Series {
                label: name,
                points: e.iter().enumerate().map(|(i, &k)| (t(i), k)).collect(),
                dashed: false,
                colour: None,
            });
        }
        line_chart(
            path,
            &format!("Stiffness estimation, sequence {}", args.plot_sequence),
            "time (s)",
            "stiffness (N/mm)",
            &series,
        )?;
    }
    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&super::without_nulls(json!({
                "sequences": sequences.len(),
                "source": source,
                "estimators": scores
            })))?
        );
    } else {
        outln!(
            "{} sequences of {} steps",
            sequences.len(),
            sequences[0].force_n.len()
        );
        outln!(
            "{:<8} {:>12} {:>14} {:>10} {:>10} | {:>10} {:>10} {:>10} {:>8}",
            "estimator",
            "mean loss",
            "var loss",
            "median",
            "p90",
            "mean>100",
            "median>100",
            "p90>100",
            "params"
        );
        for s in &scores {
            let a = &s.after_100_steps;
            outln!(
                "{:<8} {:>12.4} {:>14.4} {:>10.4} {:>10.4} | {:>10.4} {:>10.4} {:>10.4} {:>8}",
                s.name,
                s.mean_loss,
                s.var_loss,
                s.median_loss,
                s.p90_loss,
                a.mean_loss,
                a.median_loss,
                a.p90_loss,
                s.params.map(|p| p.to_string()).unwrap_or_default()
            );
        }
        outln!("per-sequence loss (the paper's mean, variance) | per-step loss after the first 100 steps");
        if let Some(p) = &args.plot {
            outln!("wrote {}", p.display());
        }
    }
    Ok(())
}
