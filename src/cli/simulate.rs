//! `adaptigrip simulate`.

use super::{load_library, out_dir};
use adaptigrip::report::{write_run, write_simulation_mcap};
use adaptigrip::sim::combination_spec::CombinationSpec;
use adaptigrip::sim::{metrics_settings, simulate, Combination, SimulationSummary};
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML); the built-in objects when omitted.
    #[arg(long, value_name = "FILE")]
    objects: Option<PathBuf>,
    /// Object name (from the scenario or the built-in library).
    #[arg(long)]
    object: String,
    /// ESTIMATOR+CONTROLLER, e.g. lsm+pi, fixed:5+pi, oracle:1+pi.
    #[arg(long)]
    combo: CombinationSpec,
    /// A condition preset that replaces the scenario's [conditions]: `default` or `rig`
    /// (as for `bench`).
    #[arg(long, value_name = "PRESET")]
    conditions: Option<String>,
    /// Tracking duration in seconds (overrides the scenario's conditions).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Start with a 4 s relay experiment after contact (force steps at several rates within
    /// ±0.15 N plus the rig's lag of the first target), so that the trace holds what
    /// `adaptigrip identify` needs; then the combination tracks the plan.
    #[arg(long)]
    identify: bool,
    /// Noise seed (overrides the scenario's conditions).
    #[arg(value_parser = super::whole_number::<u64>, long, value_name = "N")]
    seed: Option<u64>,
    /// Write trace.csv, run.mcap (the same rows as an MCAP recording) and SVG plots into
    /// this directory.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite the files of a non-empty `--out` directory (refused without it).
    #[arg(long)]
    force: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut scenario = load_library(args.objects.as_deref())?;
    super::override_conditions(
        &mut scenario.conditions,
        args.conditions.as_deref(),
        args.duration,
    )?;
    if let Some(s) = args.seed {
        scenario.conditions.seed = s;
    }
    let object = scenario.object(&args.object).with_context(|| {
        let names: Vec<&str> = scenario.objects.iter().map(|o| o.name.as_str()).collect();
        format!(
            "no object \"{}\" (known: {})",
            args.object,
            names.join(", ")
        )
    })?;
    let combination: Combination = args.combo.clone().into();
    let combination = if args.identify {
        combination.excited()
    } else {
        combination
    };
    let result = simulate(
        object,
        &combination,
        &scenario.conditions,
        &scenario.reference,
    )?;
    let m = &result.metrics;
    if let Some(dir) = out_dir(&args.out, args.force)? {
        write_run(
            dir,
            &result,
            metrics_settings(&scenario.reference, &scenario.conditions).cycle_s,
        )?;
        let extra: &[(&str, &str)] = if args.identify {
            &[("identify", "true")]
        } else {
            &[]
        };
        write_simulation_mcap(
            dir,
            "simulate",
            &result,
            &scenario.conditions,
            &scenario.reference,
            extra,
        )?;
    }
    if args.json {
        outln!(
            "{}",
            super::without_nulls(serde_json::to_value(SimulationSummary::of(
                &result,
                &scenario.conditions,
                &scenario.reference
            ))?)
        );
    } else {
        outln!("object            {object}");
        outln!("combo             {}", result.combo);
        outln!("asymptotic error  {:.4} N", m.asymptotic_error_n);
        outln!(
            "probing time      {:.2} s{}",
            m.probing_time_s,
            if m.settled { "" } else { " (never settled)" }
        );
        outln!("max force         {:.3} N", m.max_force_n);
        outln!("overshoot         {:.3} N", m.overshoot_n);
        outln!("rmse (whole run)  {:.4} N", m.rmse_n);
        outln!("approach          {:.2} s", result.trace.summary.approach_s);
        if let Some(dir) = &args.out {
            outln!(
                "wrote             {}/{{trace.csv,run.mcap,force.svg,stiffness.svg,rmse.svg}}",
                dir.display()
            );
        }
    }
    Ok(())
}
