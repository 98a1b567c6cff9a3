//! `adaptigrip eval-estimators`.

use super::gen_data::ClosedLoopArgs;
use crate::evaluation::{estimate_all, score, EstimatorScore};
use adaptigrip::dataset::Sequence;
use adaptigrip::dataset::{
    closed_loop_json, make_split, read_split, DatasetSettings, Split, MAX_SEQUENCES,
};
use adaptigrip::estimators::{Kalman, KalmanSettings, Lsm, LsmSettings, LstmEstimator};
use adaptigrip::plants::{Family, FamilySet, GeneratorSettings};
use adaptigrip::report::plot::{line_chart, Series};
use adaptigrip::sim::combination_spec::default_model_path;
use adaptigrip::sim::EstimatorKind;
use indicatif::{ProgressBar, ProgressDrawTarget};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A dataset directory from gen-data (its validation split is used).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["count", "seed", "families", "closed_loop_fraction", "physical_fraction", "loop_estimator", "contact_step_fraction"])]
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
    /// The generator families of the fresh sequences, as gen-data's --families (the figures
    /// are reported per family too).
    #[arg(long, value_name = "LIST", default_value = "paper", value_parser = super::family_set)]
    families: FamilySet,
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
    /// Score on each family of --families alone instead: --count sequences of each, drawn from
    /// that family on its axis and the paper family on the others (the paper families together
    /// make one row, `paper`).
    #[arg(long, conflicts_with_all = ["data", "plot"])]
    each_family: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The heading of an estimator's per-family column.
fn loss_header(name: &str) -> String {
    format!("{:>26}", format!("{name} mean/median/p90"))
}

/// One per-family cell: mean, median and 90th percentile of the per-sequence loss.
fn loss_cell(mean: f64, median: f64, p90: f64) -> String {
    format!("{:>26}", format!("{mean:.4} {median:.4} {p90:.4}"))
}

/// Each estimator's name and its estimates of the plotted sequence.
type Plotted = Vec<(String, Vec<f64>)>;

/// Scores each estimator of the comma-separated `names` on `sequences`; with the estimates of
/// sequence `plot_sequence` of each.
fn score_estimators(
    names: &str,
    model: &std::path::Path,
    sequences: &[Sequence],
    period_s: f64,
    plot_sequence: usize,
) -> anyhow::Result<(Vec<EstimatorScore>, Plotted)> {
    let mut scores = Vec::new();
    let mut plotted = Vec::new();
    for name in names.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let kind = name
            .parse::<EstimatorKind>()
            .map_err(|e| anyhow::anyhow!("--estimators {name}: {e}"))?;
        let (estimates, params) = match &kind {
            EstimatorKind::Lsm => (
                estimate_all(sequences, period_s, || {
                    Ok(Lsm::new(LsmSettings::default())?)
                })?,
                None,
            ),
            EstimatorKind::Kalman => (
                estimate_all(sequences, period_s, || {
                    Ok(Kalman::new(KalmanSettings::default())?)
                })?,
                None,
            ),
            EstimatorKind::Lstm(path) => {
                let model = path.as_deref().unwrap_or(model);
                let params = LstmEstimator::load(model)?.metadata().parameters;
                (
                    estimate_all(sequences, period_s, || Ok(LstmEstimator::load(model)?))?,
                    Some(params),
                )
            }
            other => anyhow::bail!(
                "--estimators {other}: eval-estimators scores the estimators that learn from the samples alone (lsm, kalman, lstm, lstm:PATH)"
            ),
        };
        scores.push(score(name, sequences, &estimates, params));
        if let Some(e) = estimates.get(plot_sequence) {
            plotted.push((name.to_string(), e.clone()));
        }
    }
    Ok((scores, plotted))
}

/// `--each-family`: for every family of `args.families`, `args.count` fresh sequences drawn
/// from it alone on its axis (the paper family on the others), scored by every estimator.
fn each_family(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=MAX_SEQUENCES).contains(&args.count),
        "--count must be in [1, {MAX_SEQUENCES}] sequences, got {}",
        args.count
    );
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let mut rows = Vec::new();
    // The paper family alone on its axis is the paper generator whatever the axis: one row.
    let mut families: Vec<Option<Family>> = Vec::new();
    if args.families.families().any(Family::is_paper) {
        families.push(None);
    }
    families.extend(args.families.families().filter(|f| !f.is_paper()).map(Some));
    // The closed-loop settings (and any loop estimator) are built once for every row.
    let base = args.closed_loop.apply(DatasetSettings {
        seed: args.seed,
        noise_n: args.noise_n,
        ..DatasetSettings::default()
    })?;
    base.validate()?;
    for family in families {
        let settings = DatasetSettings {
            generator: GeneratorSettings {
                families: family.map_or(FamilySet::PAPER, FamilySet::alone),
                ..base.generator
            },
            ..base.clone()
        };
        let sequences = make_split(&settings, Split::Val, args.count, &|| {})?;
        let (scores, _) = score_estimators(
            &args.estimators,
            &model,
            &sequences,
            settings.generator.period_s,
            0,
        )?;
        rows.push((family.map_or("paper", Family::name), scores));
    }
    if args.json {
        let rows: Vec<serde_json::Value> = rows
            .iter()
            .map(|(family, scores)| {
                json!({
                    "family": family,
                    "estimators": scores.iter().map(|s| json!({
                        "name": s.name,
                        "mean_loss": s.mean_loss,
                        "median_loss": s.median_loss,
                        "p90_loss": s.p90_loss,
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        outln!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "sequences_per_family": args.count,
                "seed": args.seed,
                "noise_n": args.noise_n,
                "each_family": rows,
            }))?
        );
    } else {
        outln!(
            "{} sequences per family, alone on its axis (the paper family on the others)",
            args.count
        );
        let names: Vec<String> = rows
            .first()
            .map(|(_, scores)| scores.iter().map(|s| s.name.clone()).collect())
            .unwrap_or_default();
        outln!(
            "{:<16} {}",
            "family",
            names
                .iter()
                .map(|n| loss_header(n))
                .collect::<Vec<_>>()
                .join(" ")
        );
        for (family, scores) in &rows {
            let cells: Vec<String> = scores
                .iter()
                .map(|s| loss_cell(s.mean_loss, s.median_loss, s.p90_loss))
                .collect();
            outln!("{:<16} {}", family, cells.join(" "));
        }
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.each_family {
        return each_family(&args);
    }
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
                generator: GeneratorSettings {
                    families: args.families,
                    ..GeneratorSettings::default()
                },
                ..DatasetSettings::default()
            })?;
            // The noise level and the fractions, named by their flags.
            settings.validate()?;
            let bar = ProgressBar::with_draw_target(
                Some(args.count as u64),
                ProgressDrawTarget::stderr(),
            );
            let sequences = make_split(&settings, Split::Val, args.count, &|| bar.inc(1))?;
            bar.finish_and_clear();
            (settings.generator.period_s, sequences, {
                let mut source = json!({
                    "seed": args.seed,
                    "count": args.count,
                    "noise_n": args.noise_n,
                    "families": args.families.names(),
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
    let (scores, plotted) = score_estimators(
        &args.estimators,
        &model,
        &sequences,
        period_s,
        args.plot_sequence,
    )?;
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
        // Per family, when the sequences come from more than the paper's.
        let families: Vec<&str> = scores
            .first()
            .map(|s| s.families.iter().map(|f| f.family).collect())
            .unwrap_or_default();
        if families.len() > 4 {
            outln!();
            outln!(
                "{:<16} {:>9} {}",
                "family",
                "sequences",
                scores
                    .iter()
                    .map(|s| loss_header(&s.name))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            for (i, family) in families.iter().enumerate() {
                let cells: Vec<String> = scores
                    .iter()
                    .map(|s| {
                        let f = &s.families[i];
                        loss_cell(f.mean_loss, f.median_loss, f.p90_loss)
                    })
                    .collect();
                outln!(
                    "{:<16} {:>9} {}",
                    family,
                    scores[0].families[i].sequences,
                    cells.join(" ")
                );
            }
        }
        if let Some(p) = &args.plot {
            outln!("wrote {}", p.display());
        }
    }
    Ok(())
}
