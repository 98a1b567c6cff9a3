//! `adaptigrip check-model`.

use adaptigrip::estimators::parity::check_parity;
use adaptigrip::estimators::LstmEstimator;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The model (.onnx; its metadata .json beside it).
    #[arg(long, value_name = "FILE.onnx")]
    model: PathBuf,
    /// A parity fixture from training/export.py.
    #[arg(long, value_name = "FILE.json")]
    fixture: Option<PathBuf>,
    /// Largest relative difference accepted against PyTorch.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let estimator = LstmEstimator::load(&args.model)?;
    let m = estimator.metadata();
    println!(
        "{}: {} LSTM {} x {}, {} parameters, metadata agrees with the graph",
        args.model.display(),
        m.architecture.arch,
        m.architecture.layers,
        m.architecture.hidden,
        m.parameters
    );
    if let Some(fixture) = &args.fixture {
        let r = check_parity(&args.model, fixture)?;
        println!(
            "parity: {} sequences, {} steps, max relative error {:.3e} (LSM {:.3e}), tolerance {:.1e}",
            r.sequences, r.steps, r.max_relative_error, r.max_lsm_relative_error, args.tolerance
        );
        anyhow::ensure!(
            r.max_relative_error <= args.tolerance,
            "Rust/ONNX Runtime differs from PyTorch by {:.3e} > {:.1e}",
            r.max_relative_error,
            args.tolerance
        );
    }
    Ok(())
}
