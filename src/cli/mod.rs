//! Command-line parsing and dispatch.

/// `println!` that hands a failed write back to the caller instead of panicking: stdout may
/// be a pipe its reader has closed (`adaptigrip bench | head`), which [`main`] ends quietly.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*).map_err($crate::cli::StdoutClosed::wrap)?
    }};
}

/// `print!` counterpart of [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout(), $($arg)*).map_err($crate::cli::StdoutClosed::wrap)?
    }};
}

mod bench;
mod check_model;
mod eval;
mod export_native;
mod gen_data;
mod grasp;
mod identify;
mod record;
mod replay;
mod run;
mod simulate;
mod stability;

use adaptigrip::plants::library::{builtin_library, builtin_scenario, library_scenario};
use adaptigrip::plants::scenario::Scenario;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Adaptive grasp-force tracking by online generalized-stiffness estimation.
#[derive(Parser)]
#[command(name = "adaptigrip", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one combination on one object and print its metrics.
    Simulate(simulate::Args),
    /// Run every object x combination and print the Table-I style comparison.
    Bench(bench::Args),
    /// The stability interval of the stiffness-scaled PI loop and its spectral-norm map.
    Stability(stability::Args),
    /// Write training and validation sequences for the LSTM estimator (.npy + manifest).
    GenData(gen_data::Args),
    /// Accuracy of the stiffness estimators on generated sequences (the paper's validation).
    EvalEstimators(eval::Args),
    /// Check an LSTM model: metadata against the graph, and parity of the ONNX Runtime and native
    /// estimators with PyTorch on a fixture.
    CheckModel(check_model::Args),
    /// Write the native (ONNX Runtime-free, no_std) LSTM's weights blob of an ONNX model.
    ExportNative(export_native::Args),
    /// Grasp and lift objects (the paper's section 5): slip, damage, peak force, tracking.
    Grasp(grasp::Args),
    /// Run a combination on the STM32 gripper (a serial port, or the firmware under QEMU).
    Run(run::Args),
    /// Run stiffness estimators over a recorded trace (a `trace.csv` or `run.mcap` from `run`,
    /// `simulate` or `grasp`, or any CSV) and plot them.
    Replay(replay::Args),
    /// Identify a rig from a recorded run (sensor delay, bandwidth and noise, backlash,
    /// velocity lag, period jitter) and print it as a scenario's [conditions] block.
    Identify(identify::Args),
    /// List the built-in objects.
    Objects {
        /// Print them in the scenario-file format instead.
        #[arg(long)]
        toml: bool,
    },
}

/// The `--conditions PRESET` and `--duration S` of `simulate` and `bench`: the preset
/// replaces `conditions`, then the duration (checked against its range and the run's
/// length in periods) replaces theirs.
fn override_conditions(
    conditions: &mut adaptigrip::plants::Conditions,
    preset: Option<&str>,
    duration_s: Option<f64>,
) -> anyhow::Result<()> {
    use adaptigrip::plants::{ranges, Conditions};
    if let Some(name) = preset {
        *conditions = Conditions::preset(name).map_err(|e| anyhow::anyhow!("--conditions: {e}"))?;
    }
    if let Some(d) = duration_s {
        anyhow::ensure!(
            ranges::DURATION_S.contains(d),
            "--duration {}",
            ranges::DURATION_S.message(d)
        );
        conditions.duration_s = d;
        ranges::check_steps("--duration", d, conditions.period_s)?;
    }
    Ok(())
}

pub fn main() -> ExitCode {
    let matches = allow_negative_numbers(Cli::command()).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Stability(args) => stability::run(args),
        Command::GenData(args) => gen_data::run(args),
        Command::CheckModel(args) => check_model::run(args),
        Command::ExportNative(args) => export_native::run(args),
        Command::EvalEstimators(args) => eval::run(args),
        Command::Grasp(args) => grasp::run(args),
        Command::Run(args) => run::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Identify(args) => identify::run(args),
        Command::Objects { toml } => list_objects(toml),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`| head`): what it wanted it has.
        Err(e) if e.downcast_ref::<StdoutClosed>().is_some() => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Every flag that takes a value, in every subcommand, takes a negative number as its value
/// (`--duration -1`), so that the flag's own check answers with its name and its range
/// instead of clap's "unexpected argument '-1'".
fn allow_negative_numbers(command: clap::Command) -> clap::Command {
    let subcommands: Vec<String> = command
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    let mut command = command.mut_args(|arg| {
        if arg.get_action().takes_values() {
            arg.allow_negative_numbers(true)
        } else {
            arg
        }
    });
    for name in subcommands {
        command = command.mut_subcommand(name, allow_negative_numbers);
    }
    command
}

/// A flag's value that counts something: a whole number, 0 or more (clap's own message for
/// `-1` would be "invalid digit found in string"). Tighter ranges are checked where the
/// value is used, with the flag's name.
pub(crate) fn whole_number<T: std::str::FromStr>(s: &str) -> Result<T, String> {
    s.trim()
        .parse()
        .map_err(|_| format!("must be a whole number >= 0, got {s}"))
}

pub(crate) use adaptigrip::analysis::without_nulls;

/// Writing to stdout failed because its reader closed the pipe. Any other write error stays
/// an ordinary error (a full disk behind a redirect is reported, not ignored).
#[derive(Debug)]
pub(crate) struct StdoutClosed;

impl std::fmt::Display for StdoutClosed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("stdout closed by its reader")
    }
}

impl std::error::Error for StdoutClosed {}

impl StdoutClosed {
    /// The error a failed stdout write becomes.
    pub(crate) fn wrap(e: std::io::Error) -> anyhow::Error {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            anyhow::Error::new(StdoutClosed)
        } else {
            anyhow::Error::new(e).context("cannot write to stdout")
        }
    }
}

/// `adaptigrip objects`.
fn list_objects(toml: bool) -> anyhow::Result<()> {
    if toml {
        out!("{}", library_scenario().objects_toml()?);
        return Ok(());
    }
    let mut group = None;
    for (g, o) in builtin_library() {
        if group != Some(g) {
            outln!("{g:?}:");
            group = Some(g);
        }
        outln!("  {o}");
    }
    Ok(())
}

/// The scenario from `--objects FILE`, or the built-in objects (`bench`'s default set).
fn load_scenario(path: Option<&Path>) -> anyhow::Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_path(p)?,
        None => builtin_scenario(),
    })
}

/// The scenario from `--objects FILE`, or every built-in object (for lookups by name).
fn load_library(path: Option<&Path>) -> anyhow::Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_path(p)?,
        None => library_scenario(),
    })
}

/// Shared `--out DIR` handling: the directory is made if it is missing; one that exists and
/// holds anything is refused unless `force` (its files would be replaced).
fn out_dir(dir: &Option<PathBuf>, force: bool) -> anyhow::Result<Option<&Path>> {
    if let Some(d) = dir {
        let occupied = std::fs::read_dir(d).is_ok_and(|mut entries| entries.next().is_some());
        anyhow::ensure!(
            force || !occupied,
            "--out {} exists and is not empty: its files would be replaced; pass --force to overwrite them, or choose another directory",
            d.display()
        );
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::anyhow!("cannot create output directory {}: {e}", d.display()))?;
    }
    Ok(dir.as_deref())
}

/// Parses a `--families` list ([`FamilySet::parse`](adaptigrip::plants::FamilySet::parse)).
pub(crate) fn family_set(text: &str) -> Result<adaptigrip::plants::FamilySet, String> {
    adaptigrip::plants::FamilySet::parse(text)
}
