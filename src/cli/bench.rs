//! `adaptigrip bench`.

use super::{load_scenario, out_dir};
use adaptigrip::plants::ranges;
use adaptigrip::report::write_bench;
use adaptigrip::sim::{bench_table, Bench, BenchOutcome, Combination, CombinationSpec};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

/// The combinations `bench` compares when `--combos` is not given.
pub use adaptigrip::sim::combination_spec::DEFAULT_BENCH_COMBOS as DEFAULT_COMBOS;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML); the built-in objects when omitted.
    #[arg(long, value_name = "FILE")]
    objects: Option<PathBuf>,
    /// Comma-separated combinations (default: the list above; with --hil, lsm+pi,lstm+pi).
    #[arg(long, value_name = "LIST")]
    combos: Option<String>,
    /// Hardware in the loop: run each combination's firmware image (its `hil` build, from
    /// `make firmware`) under QEMU, on each object's plant computed here, in lockstep with
    /// it; the same table. The image runs its combination onboard.
    #[arg(long)]
    hil: bool,
    /// With --hil: who runs the force loop: onboard (the device runs estimator and
    /// controller on the plant's samples), host (the host runs both over the protocol link,
    /// each command confirmed before the next tick) or split (the host's estimator, the
    /// device's controller).
    #[arg(
        long,
        value_enum,
        value_name = "MODE",
        requires = "hil",
        default_value = "onboard"
    )]
    mode: HilMode,
    /// With --hil: how many QEMUs run at once, one run each (default: the machine's cores).
    /// Each run is in lockstep with its own plant: the table is the same for any number.
    #[arg(long, value_name = "N", requires = "hil", value_parser = clap::value_parser!(u16).range(1..=64))]
    jobs: Option<u16>,
    /// Noise seeds per object x combination (metrics are averaged over them).
    #[arg(value_parser = bench_seeds, long, value_name = "N", default_value_t = 1)]
    seeds: u64,
    /// A condition preset that replaces the scenario's [conditions]: `default` (the
    /// benchmark's) or `rig` (a lead-screw gripper with a strain-gauge force sensor: delay,
    /// bandwidth, more noise, bias drift, backlash, period jitter).
    #[arg(long, value_name = "PRESET")]
    conditions: Option<String>,
    /// Tracking duration in seconds (overrides the scenario's conditions).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Write per-run CSVs, per-object comparison plots and a summary chart here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Overwrite the files of a non-empty `--out` directory (refused without it).
    #[arg(long)]
    force: bool,
    /// What computes the `lstm` estimator: the native network (the same weights, read from
    /// the ONNX model, about twice as fast) or ONNX Runtime.
    #[arg(long, value_enum, value_name = "RUNTIME", default_value = "native")]
    lstm_runtime: LstmRuntime,
}

/// Who runs the force loop of a bench in the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum HilMode {
    /// The firmware runs estimator and controller.
    Onboard,
    /// The host runs estimator and controller and sends a velocity every period (any
    /// combination: the MPC and MiFREN too), the firmware its velocity loop.
    Host,
    /// The host runs the estimator, the firmware the controller on the host's k̂.
    Split,
}

impl From<HilMode> for adaptigrip::hardware::protocol::Mode {
    fn from(mode: HilMode) -> Self {
        match mode {
            HilMode::Onboard => Self::Onboard,
            HilMode::Host => Self::Host,
            HilMode::Split => Self::Split,
        }
    }
}

/// The combinations a bench in the loop compares when `--combos` is not given: the images
/// `make firmware` builds for the paper's comparison.
const HIL_COMBOS: &str = "lsm+pi,lstm+pi";

/// What computes the `lstm` estimator of the bench's combinations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LstmRuntime {
    /// `NativeLstmEstimator`, on the weights of the ONNX model.
    Native,
    /// `LstmEstimator`, on ONNX Runtime.
    Onnx,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut scenario = load_scenario(args.objects.as_deref())?;
    super::override_conditions(
        &mut scenario.conditions,
        args.conditions.as_deref(),
        args.duration,
    )?;
    anyhow::ensure!(
        ranges::BENCH_SEEDS.contains(args.seeds as f64),
        "--seeds {}",
        ranges::BENCH_SEEDS.message(args.seeds as f64)
    );
    anyhow::ensure!(
        !scenario.objects.is_empty(),
        "the scenario has no [[object]]"
    );
    if args.hil {
        return bench_hil(&args, &scenario);
    }
    let names = args.combos.as_deref().unwrap_or(DEFAULT_COMBOS);
    let combos: Vec<Combination> = match args.lstm_runtime {
        LstmRuntime::Onnx => Combination::parse_list(names)?,
        LstmRuntime::Native => CombinationSpec::parse_list(names)?
            .into_iter()
            .map(Combination::with_native_lstm)
            .collect::<Result<_, _>>()?,
    };
    anyhow::ensure!(!combos.is_empty(), "--combos names no combination");
    let out = out_dir(&args.out, args.force)?;

    let total = (scenario.objects.len() * combos.len()) as u64 * args.seeds;
    let bar = runs_bar(total);
    let started = Instant::now();
    let progress = || bar.inc(1);
    let mut run = Bench::new(&scenario, combos.iter().cloned())
        .seeds(args.seeds)
        .on_progress(&progress);
    if out.is_some() {
        run = run.keep_runs();
    }
    let BenchOutcome { report, runs } = run.run()?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();

    if let Some(dir) = out {
        write_bench(dir, &scenario, &report, &runs)?;
    }

    if args.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&super::without_nulls(serde_json::to_value(&report)?))?
        );
    } else {
        let c = &report.conditions;
        outln!(
            "adaptigrip bench: {} objects x {} combos x {} seed(s); T = {} s, {} s per run, noise {} N, velocity loop {} (lag {} s), v_max {} mm/s, fingertip {} N/mm",
            scenario.objects.len(),
            combos.len(),
            report.seeds,
            c.period_s,
            c.duration_s,
            c.force_noise_n,
            c.velocity_loop,
            c.velocity_lag_s,
            c.max_velocity_mm_s,
            c.fingertip_n_per_mm
        );
        if c.force_delay_s > 0.0
            || c.force_bandwidth_hz > 0.0
            || c.force_bias_drift_n_per_sqrt_s > 0.0
            || c.backlash_mm > 0.0
            || c.period_jitter_s > 0.0
        {
            outln!(
                "rig effects: force delay {} s, force bandwidth {} Hz, bias drift {} N/sqrt(s), backlash {} mm, period jitter {} s",
                c.force_delay_s,
                c.force_bandwidth_hz,
                c.force_bias_drift_n_per_sqrt_s,
                c.backlash_mm,
                c.period_jitter_s
            );
        }
        outln!();
        out!("{}", bench_table(&report));
        outln!();
        outln!("wall time {wall_s:.1} s");
    }
    Ok(())
}

/// The progress bar of `total` runs, on stderr.
fn runs_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
            .expect("static template"),
    );
    bar
}

/// `bench --hil`: every object with each combination's `hil` image, in the loop.
fn bench_hil(args: &Args, scenario: &adaptigrip::plants::Scenario) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.out.is_none(),
        "--out is not written by --hil yet: the table and --json are"
    );
    let names: Vec<&str> = args
        .combos
        .as_deref()
        .unwrap_or(HIL_COMBOS)
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    anyhow::ensure!(!names.is_empty(), "--combos names no combination");
    let images = adaptigrip::deploy::hil::hil_images(&names)?;
    let total = (scenario.objects.len() * images.len()) as u64 * args.seeds;
    let bar = runs_bar(total);
    let started = Instant::now();
    let ticks = std::sync::atomic::AtomicU64::new(0);
    let on_run =
        |_: &adaptigrip::plants::ObjectSpec, _: &str, run: &adaptigrip::deploy::hil::HilRun| {
            ticks.fetch_add(u64::from(run.ticks), std::sync::atomic::Ordering::Relaxed);
            bar.inc(1);
        };
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        usize::from,
    );
    let lstm_runtime = args.lstm_runtime;
    let combination = move |name: &str| -> Result<Combination, String> {
        match lstm_runtime {
            LstmRuntime::Onnx => name.parse::<Combination>(),
            LstmRuntime::Native => name
                .parse::<CombinationSpec>()
                .and_then(Combination::with_native_lstm),
        }
        .map_err(|e| e.to_string())
    };
    let settings = adaptigrip::deploy::hil::HilBenchSettings {
        seeds: args.seeds,
        jobs,
        mode: args.mode.into(),
        combination: &combination,
    };
    let report = adaptigrip::deploy::hil::bench_hil(scenario, &images, &settings, &on_run)?;
    let ticks = ticks.into_inner();
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    if args.json {
        let mut v = super::without_nulls(serde_json::to_value(&report)?);
        v["hil"] = serde_json::json!({
            "mode": adaptigrip::hardware::protocol::Mode::from(args.mode),
            "images": images.iter().map(|(c, p)| serde_json::json!({"combo": c, "image": p.display().to_string()})).collect::<Vec<_>>(),
            "ticks": ticks,
            "jobs": jobs,
            "wall_s": wall_s,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let c = &report.conditions;
        outln!(
            "adaptigrip bench --hil: {} objects x {} combinations x {} seed(s), {} mode under QEMU in lockstep with the plant; {} s per run, noise {} N, the firmware's velocity loop on a {} s motor, fingertip {} N/mm",
            scenario.objects.len(),
            images.len(),
            report.seeds,
            adaptigrip::hardware::protocol::Mode::from(args.mode),
            c.duration_s,
            c.force_noise_n,
            c.velocity_lag_s,
            c.fingertip_n_per_mm
        );
        outln!();
        out!("{}", bench_table(&report));
        outln!();
        outln!(
            "wall time {wall_s:.1} s ({} firmware ticks, {:.0} per s, {jobs} at once)",
            ticks,
            ticks as f64 / wall_s.max(1e-9)
        );
    }
    Ok(())
}

/// `--seeds`: a whole number in the bench's range, said with the range whatever is wrong
/// (`-3` is told `[1, 1000]`, not only that it is no whole number).
fn bench_seeds(s: &str) -> Result<u64, String> {
    let range = ranges::BENCH_SEEDS;
    match s.trim().parse::<f64>() {
        Ok(v) if v.fract() == 0.0 && range.contains(v) => Ok(v as u64),
        _ => Err(format!("must be a whole number in {range}, got {s}")),
    }
}
