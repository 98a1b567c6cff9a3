//! `adaptigrip replay`.

use crate::replay::{read_log, replay};
use adaptigrip::dataset::sequence_loss;
use adaptigrip::plants::scenario::Conditions;
use adaptigrip::report::plot::{stacked_line_charts, Series};
use adaptigrip::sim::combination_spec::{CombinationSpec, ControllerKind, EstimatorKind};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A CSV with time (s), force (N) and position (mm) columns, e.g. a `run` trace, or
    /// the `run.mcap` recording beside it (told by its `.mcap` extension or magic bytes).
    #[arg(long, value_name = "FILE.csv|FILE.mcap")]
    log: PathBuf,
    /// Comma-separated estimators: lsm, kalman, lstm.
    #[arg(long, value_name = "LIST", default_value = "lsm,kalman,lstm")]
    estimators: String,
    /// The LSTM model (default: the shipped one).
    #[arg(long, value_name = "FILE.onnx")]
    model: Option<PathBuf>,
    /// Plot force and the estimates over time here.
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let log = read_log(&args.log)?;
    let mut tracks: Vec<(String, Vec<f64>)> = Vec::new();
    for name in args
        .estimators
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
    {
        let kind = match name
            .parse::<EstimatorKind>()
            .map_err(|e| anyhow::anyhow!("--estimators {name}: {e}"))?
        {
            EstimatorKind::Lstm(None) => EstimatorKind::Lstm(args.model.clone()),
            EstimatorKind::None => {
                anyhow::bail!("--estimators none: \"none\" makes no estimate to replay")
            }
            kind => kind,
        };
        // The combination's own construction, so replay runs exactly what `run` deployed.
        let combo = CombinationSpec {
            estimator: kind,
            controller: ControllerKind::Pi,
            aligned: None,
        };
        let mut estimator = combo.build_estimator(&Conditions::default())?;
        tracks.push((name.to_string(), replay(&log, estimator.as_mut())));
    }
    anyhow::ensure!(!tracks.is_empty(), "--estimators names no estimator");
    let rows: Vec<serde_json::Value> = tracks
        .iter()
        .map(|(name, k)| {
            let loss = log
                .true_stiffness_n_per_mm
                .as_ref()
                .map(|truth| sequence_loss(k, truth));
            // Whether this estimator gives the recorded run's k̂ again, bit for bit: true for
            // the run's own estimator on a trace that holds every sample it saw.
            let identical = log.recorded_estimate_n_per_mm.as_ref().map(|recorded| {
                recorded.len() == k.len()
                    && recorded
                        .iter()
                        .zip(k)
                        .all(|(a, b)| a.to_bits() == b.to_bits())
            });
            json!({
                "name": name,
                "median_n_per_mm": median(k),
                "final_n_per_mm": k.last().copied(),
                "mean_loss": loss,
                "identical_to_recorded": identical,
            })
        })
        .collect();
    if let Some(path) = &args.plot {
        let time: Vec<f64> = log.samples.iter().map(|s| s.time_s).collect();
        let mut estimates: Vec<Series> = tracks
            .iter()
            .map(|(name, k)| Series {
                label: name,
                points: time.iter().copied().zip(k.iter().copied()).collect(),
                dashed: false,
                colour: None,
            })
            .collect();
        if let Some(truth) = &log.true_stiffness_n_per_mm {
            estimates.push(Series {
                label: "true k",
                points: time.iter().copied().zip(truth.iter().copied()).collect(),
                dashed: true,
                colour: None,
            });
        }
        let force = vec![Series {
            label: "force F",
            points: log.samples.iter().map(|s| (s.time_s, s.force_n)).collect(),
            dashed: false,
            colour: None,
        }];
        let title = format!("Replay of {}", args.log.display());
        stacked_line_charts(
            path,
            "time (s)",
            &[
                (title.as_str(), "force (N)", force),
                ("stiffness estimates", "stiffness (N/mm)", estimates),
            ],
        )?;
    }
    if args.json {
        outln!(
            "{}",
            super::without_nulls(
                json!({ "log": args.log, "samples": log.samples.len(), "estimators": rows })
            )
        );
    } else {
        outln!("{}: {} samples", args.log.display(), log.samples.len());
        for r in &rows {
            out!(
                "{:<8} median k̂ {:.4} N/mm, final {:.4} N/mm",
                r["name"].as_str().unwrap_or(""),
                r["median_n_per_mm"].as_f64().unwrap_or(f64::NAN),
                r["final_n_per_mm"].as_f64().unwrap_or(f64::NAN)
            );
            if let Some(l) = r["mean_loss"].as_f64() {
                out!(", mean loss {l:.4} against the recorded truth");
            }
            if r["identical_to_recorded"].as_bool() == Some(true) {
                out!("; the recorded k̂, bit for bit");
            }
            outln!();
        }
    }
    Ok(())
}
