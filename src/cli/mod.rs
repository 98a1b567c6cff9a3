//! Command-line parsing and dispatch.

mod bench;
mod simulate;
mod stability;

use adaptigrip::library::builtin_scenario;
use adaptigrip::scenario::Scenario;
use clap::{Parser, Subcommand};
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
    /// List the built-in objects.
    Objects,
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Stability(args) => stability::run(args),
        Command::Objects => {
            for o in builtin_scenario().objects {
                println!("{o}");
            }
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The scenario from `--objects FILE`, or the built-in objects.
fn load_scenario(path: Option<&Path>) -> anyhow::Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::from_path(p)?,
        None => builtin_scenario(),
    })
}

/// Shared `--out DIR` handling.
fn out_dir(dir: &Option<PathBuf>) -> anyhow::Result<Option<&Path>> {
    if let Some(d) = dir {
        std::fs::create_dir_all(d)
            .map_err(|e| anyhow::anyhow!("cannot create output directory {}: {e}", d.display()))?;
    }
    Ok(dir.as_deref())
}
