//! `adaptigrip grasp`.

use super::out_dir;
use adaptigrip::plants::library::{grasp_objects, library_scenario};
use adaptigrip::plants::ranges;
use adaptigrip::plants::scenario::{Conditions, Scenario};
use adaptigrip::recording::{RunEvent, RunMetadata};
use adaptigrip::report::plot::{stacked_line_charts, Series};
use adaptigrip::report::{stiffness_series, write_trace_csv};
use adaptigrip::sim::{grasp_all, grasp_table, Combination, GraspResult, GraspSettings};
use anyhow::Context;
use serde_json::json;
use std::path::PathBuf;
use std::sync::Mutex;

/// The combinations of the paper's ablation.
pub use adaptigrip::sim::combination_spec::DEFAULT_GRASP_COMBOS;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML) whose objects (each with `mass_kg` and `friction_mu`) are
    /// grasped; the six built-in grasp objects when omitted.
    #[arg(long, value_name = "FILE")]
    objects: Option<PathBuf>,
    /// Comma-separated object names to grasp (from the file or the built-in library).
    #[arg(long, value_name = "LIST")]
    names: Option<String>,
    /// Comma-separated combinations.
    #[arg(long, value_name = "LIST", default_value = DEFAULT_GRASP_COMBOS)]
    combos: String,
    /// Time tracked after contact, in s.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// The arm's lift acceleration, in m/s^2.
    #[arg(long, value_name = "A")]
    lift_acceleration: Option<f64>,
    /// Noise seed (overrides the scenario's conditions).
    #[arg(value_parser = super::whole_number::<u64>, long, value_name = "N")]
    seed: Option<u64>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Write each grasp's trace.csv, run.mcap and a plot of F, F_d, F_T and k̂ here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite the files of a non-empty `--out` directory (refused without it).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (mut conditions, pool) = match &args.objects {
        Some(path) => {
            let s = Scenario::from_path(path)?;
            (s.conditions, s.objects)
        }
        None => (Scenario::default().conditions, library_scenario().objects),
    };
    let objects = match (&args.names, &args.objects) {
        (Some(list), _) => list
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(|name| {
                pool.iter()
                    .find(|o| o.name == name)
                    .cloned()
                    .with_context(|| format!("no object \"{name}\""))
            })
            .collect::<anyhow::Result<Vec<_>>>()?,
        (None, Some(_)) => pool,
        (None, None) => grasp_objects(),
    };
    if objects.is_empty() {
        match &args.names {
            Some(names) => anyhow::bail!(
                "--names {names:?} names no object: give a comma-separated list of object names (`adaptigrip objects` lists them)"
            ),
            None => anyhow::bail!("the scenario of --objects holds no object to grasp"),
        }
    }
    if let Some(s) = args.seed {
        conditions.seed = s;
    }
    let mut settings = GraspSettings::default();
    if let Some(d) = args.duration {
        anyhow::ensure!(
            ranges::DURATION_S.contains(d),
            "--duration {}",
            ranges::DURATION_S.message(d)
        );
        ranges::check_steps("--duration", d, conditions.period_s)?;
        settings.duration_s = d;
    }
    if let Some(a) = args.lift_acceleration {
        settings.lift.acceleration_m_s2 = a;
    }
    settings
        .lift
        .validate()
        .map_err(|e| anyhow::anyhow!("--lift-acceleration: {e}"))?;
    let combos: Vec<Combination> = Combination::parse_list(&args.combos)?;
    anyhow::ensure!(!combos.is_empty(), "--combos names no combination");
    let out = out_dir(&args.out, args.force)?;

    let kept: Mutex<Vec<GraspResult>> = Mutex::new(Vec::new());
    let rows = grasp_all(&objects, &combos, &conditions, &settings, &|r| {
        if out.is_some() {
            kept.lock()
                .expect("no panics while holding the lock")
                .push(r.clone());
        }
    })?;
    let mut written = 0;
    if let Some(dir) = out {
        for result in kept.into_inner().expect("no panics while holding the lock") {
            write_grasp_run(dir, &result, &conditions, &settings)?;
            written += 1;
        }
    }
    if args.json {
        outln!(
            "{}",
            super::without_nulls(
                json!({ "rows": rows, "settings": settings, "conditions": conditions })
            )
        );
    } else {
        out!("{}", grasp_table(&rows));
        if let Some(dir) = &args.out {
            outln!(
                "wrote {}/OBJECT/COMBO/{{trace.csv,run.mcap,grasp.svg}} for {written} grasps",
                dir.display()
            );
        }
    }
    Ok(())
}

/// `DIR/OBJECT/COMBO/{trace.csv,run.mcap,grasp.svg}`: the trace, its MCAP recording and
/// the paper's Figs. 11-12 panels.
fn write_grasp_run(
    dir: &std::path::Path,
    result: &GraspResult,
    conditions: &Conditions,
    settings: &GraspSettings,
) -> anyhow::Result<()> {
    let run_dir = dir
        .join(&result.row.object)
        .join(result.row.combo.replace([':', '+'], "_"));
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create {}", run_dir.display()))?;
    write_trace_csv(&run_dir.join("trace.csv"), &result.trace)?;
    let row = &result.row;
    let metadata = RunMetadata::new("grasp", row.combo.as_str())
        .object(row.object.as_str())
        .conditions(conditions)
        .model_sha256(super::record::model_sha256(&row.combo))
        .with("grasp_settings", serde_json::to_string(settings)?);
    let verdict = match (row.slipped, row.damaged) {
        (false, false) => "held",
        (true, false) => "slipped",
        (false, true) => "damaged",
        (true, true) => "slipped and damaged",
    };
    let mut events = RunEvent::lifecycle(
        &result.trace,
        format!(
            "finished: {verdict}, peak force {:.3} N, tracking RMSE {:.4} N",
            row.peak_force_n, row.rmse_n
        ),
    );
    if let Some(end) = events.last_mut() {
        end.data.insert("grasp".into(), serde_json::to_value(row)?);
        end.data
            .insert("outcome".into(), serde_json::to_value(result.outcome)?);
    }
    super::record::write(&run_dir, &result.trace, &metadata, &events)?;
    let records = &result.trace.records;
    let pick = |f: fn(&adaptigrip::core::StepRecord) -> f64| -> Vec<(f64, f64)> {
        records.iter().map(|r| (r.time_s, f(r))).collect()
    };
    let title = format!("{} grasping {}", result.row.combo, result.row.object);
    stacked_line_charts(
        &run_dir.join("grasp.svg"),
        "time (s)",
        &[
            (
                title.as_str(),
                "force (N)",
                vec![
                    Series {
                        label: "target F_d",
                        points: pick(|r| r.target_force_n),
                        dashed: true,
                        colour: None,
                    },
                    Series {
                        label: "normal F",
                        points: pick(|r| r.force_n),
                        dashed: false,
                        colour: None,
                    },
                    Series {
                        label: "tangential F_T",
                        points: pick(|r| r.tangential_force_n),
                        dashed: false,
                        colour: None,
                    },
                ],
            ),
            (
                "stiffness estimate",
                "stiffness (N/mm)",
                stiffness_series(records).into(),
            ),
        ],
    )?;
    Ok(())
}
