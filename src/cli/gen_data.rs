//! `adaptigrip gen-data`.

use adaptigrip::dataset::{remove_stale_partials, write_dataset, DatasetSettings, LoopEstimator};
use adaptigrip::plants::{FamilySet, GeneratorSettings};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::PathBuf;
use std::time::Instant;

/// How the closed-loop sequences are made (`gen-data`; `eval-estimators` for fresh ones).
#[derive(clap::Args)]
pub struct ClosedLoopArgs {
    /// Fraction of sequences recorded in closed loop (the PI tracking the profile through the
    /// simulated actuator and sensor) instead of open loop.
    #[arg(long = "closed-loop-fraction", value_name = "P", default_value_t = 0.0)]
    closed_loop_fraction: f64,
    /// Fraction of the closed-loop sequences whose object is a random physical model (linear,
    /// Hertz, Kelvin-Voigt, standard linear solid, Burgers, elasto-plastic, piecewise) behind
    /// the 8 N/mm fingertip instead of a generalized-stiffness object: `--closed-loop-fraction
    /// 1 --physical-fraction 1` gives the mechanics of the built-in object library.
    #[arg(long = "physical-fraction", value_name = "P", default_value_t = 0.0)]
    physical_fraction: f64,
    /// An estimator whose own estimate drives the PI of some closed-loop sequences (as in a
    /// combination: lstm:PATH, lsm, kalman, fixed:K, oracle:ETA), e.g. the previous version
    /// of the network being trained, so it learns the states its own errors lead to
    /// (`eval-estimators --closed-loop-fraction 1 --loop-estimator lstm:M.onnx
    /// --loop-estimator-fraction 1 --model M.onnx` scores a network on its own loop).
    #[arg(long = "loop-estimator", value_name = "ESTIMATOR")]
    loop_estimator: Option<String>,
    /// Fraction of the closed-loop sequences that --loop-estimator drives.
    #[arg(
        long = "loop-estimator-fraction",
        value_name = "P",
        default_value_t = 0.5,
        requires = "loop_estimator"
    )]
    loop_estimator_fraction: f64,
    /// Fraction of the closed-loop sequences whose target starts at a first target drawn from
    /// [0.5, 3] N (the contact force to a firm grasp) and blends into the profile over 20 to
    /// 400 steps: the step up from contact that a grasp begins with.
    #[arg(
        long = "contact-step-fraction",
        value_name = "P",
        default_value_t = 0.0
    )]
    contact_step_fraction: f64,
}

impl ClosedLoopArgs {
    /// `base` with these closed-loop settings. The loop estimator is built and checked here,
    /// once for the whole process (every sequence's thread shares it); the fractions are
    /// checked by [`DatasetSettings::validate`].
    pub fn apply(&self, base: DatasetSettings) -> anyhow::Result<DatasetSettings> {
        let loop_estimator = match &self.loop_estimator {
            Some(name) => Some(std::sync::Arc::new(LoopEstimator::new(
                name,
                self.loop_estimator_fraction,
                base.generator.period_s,
            )?)),
            None => None,
        };
        Ok(DatasetSettings {
            closed_loop_fraction: self.closed_loop_fraction,
            physical_fraction: self.physical_fraction,
            loop_estimator,
            contact_step_fraction: self.contact_step_fraction,
            ..base
        })
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Training sequences (1 to 100000).
    #[arg(value_parser = super::whole_number::<usize>, long, default_value_t = 8000)]
    train: usize,
    /// Validation sequences (1 to 100000).
    #[arg(value_parser = super::whole_number::<usize>, long, default_value_t = 2000)]
    val: usize,
    /// Dataset seed (sequence seeds are derived from it).
    #[arg(value_parser = super::whole_number::<u64>, long, default_value_t = 1)]
    seed: u64,
    /// Standard deviation of noise added to the measured force, in N (0 to 1).
    #[arg(long = "noise-n", value_name = "SIGMA", default_value_t = 0.0)]
    noise_n: f64,
    /// Draw each sequence's noise level uniformly from [--noise-n, SIGMA_MAX], in N
    /// (SIGMA_MAX at most 1).
    #[arg(long = "noise-n-max", value_name = "SIGMA_MAX")]
    noise_n_max: Option<f64>,
    /// Fraction of sequences recorded with no force noise (a clean sensor), whatever
    /// --noise-n and --noise-n-max say.
    #[arg(long = "noise-free-fraction", value_name = "P", default_value_t = 0.0)]
    noise_free_fraction: f64,
    /// The generator families to draw from (comma-separated: all, paper, an axis such as
    /// law, a family such as law:hysteresis, any of them after - to remove it; e.g.
    /// all,-law:hysteresis). Each sequence draws one family per axis among those given.
    #[arg(long, value_name = "LIST", default_value = "paper", value_parser = super::family_set)]
    families: FamilySet,
    #[command(flatten)]
    closed_loop: ClosedLoopArgs,
    /// Output directory. It must not exist or be empty, unless --force; the dataset is
    /// written beside it and moved into place once complete.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Replace the dataset already in --out (a directory holding anything else is never
    /// replaced).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let settings = args.closed_loop.apply(DatasetSettings {
        train: args.train,
        val: args.val,
        seed: args.seed,
        noise_n: args.noise_n,
        noise_n_max: args.noise_n_max,
        noise_free_fraction: args.noise_free_fraction,
        generator: GeneratorSettings {
            families: args.families,
            ..GeneratorSettings::default()
        },
        ..DatasetSettings::default()
    })?;
    // Refuse bad settings before the progress bar shows.
    settings.validate()?;
    for stale in remove_stale_partials(&args.out) {
        eprintln!(
            "removed {}, left by an interrupted gen-data",
            stale.display()
        );
    }
    let bar = ProgressBar::with_draw_target(
        Some((args.train + args.val) as u64),
        ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} sequences, {elapsed} elapsed, eta {eta}",
        )
        .expect("static template"),
    );
    let started = Instant::now();
    write_dataset(&args.out, &settings, args.force, &|| bar.inc(1))?;
    bar.finish_and_clear();
    outln!(
        "wrote {} training + {} validation sequences of {} steps to {} in {:.1} s",
        args.train,
        args.val,
        settings.generator.steps(),
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
