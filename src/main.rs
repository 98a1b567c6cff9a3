//! The `adaptigrip` command line: the library crates' runners behind clap, plus what only
//! the command line needs (datasets for training, estimator evaluation, trace replay,
//! model checks). None of it is public API: a library user depends on the facade with
//! `default-features = false`.

mod cli;
mod evaluation;
mod replay;

fn main() -> std::process::ExitCode {
    cli::main()
}
