//! `adaptigrip check-model`.

use adaptigrip::estimators::parity::{
    check_loaded_parity, check_native_model_parity, ParityFixture, ParityReport,
};
use adaptigrip::estimators::{LstmEstimator, NativeModel};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The model (.onnx; its metadata .json beside it).
    #[arg(long, value_name = "FILE.onnx")]
    model: PathBuf,
    /// The native estimator's blob (default: the model's path with the extension .bin, if
    /// that file exists).
    #[arg(long, value_name = "FILE.bin")]
    native: Option<PathBuf>,
    /// A parity fixture from training/export.py.
    #[arg(long, value_name = "FILE.json")]
    fixture: Option<PathBuf>,
    /// Largest relative difference accepted against PyTorch (a number in [0, 1]).
    #[arg(long, default_value_t = 1e-4, value_parser = tolerance)]
    tolerance: f64,
    /// Print the parity figures as one JSON object (needs --fixture).
    #[arg(long, requires = "fixture")]
    json: bool,
}

/// A `--tolerance`: a finite relative difference in [0, 1] (NaN would accept any model).
fn tolerance(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("\"{text}\" is not a number"))?;
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not a relative difference in [0, 1]"))
    }
}

fn parity_json(r: &ParityReport) -> serde_json::Value {
    serde_json::json!({
        "max_rel_error": r.max_relative_error,
        "lsm_max_rel_error": r.max_lsm_relative_error,
        "sequences": r.sequences,
        "steps": r.steps,
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Each file is read and checked once: the model's bytes give both the session and the
    // SHA-256 the fixture is checked against, the blob is parsed once.
    let model_bytes = std::fs::read(&args.model)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", args.model.display()))?;
    let mut estimator = LstmEstimator::from_memory(
        &args.model,
        &model_bytes,
        &args.model.with_extension("json"),
    )?;
    let native = args.native.clone().or_else(|| {
        let beside = args.model.with_extension("bin");
        beside.exists().then_some(beside)
    });
    let blob = native
        .as_ref()
        .map(|path| {
            std::fs::read(path).map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))
        })
        .transpose()?;
    let native_model = match (&native, &blob) {
        (Some(path), Some(bytes)) => {
            let model = NativeModel::parse(bytes)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let h = model.header();
            if !args.json {
                outln!(
                    "{}: native LSTM {} x {}, {} parameters, {} bytes",
                    path.display(),
                    h.layers,
                    h.hidden,
                    model.parameters(),
                    bytes.len()
                );
            }
            Some((path, model))
        }
        _ => None,
    };
    let m = estimator.metadata();
    if !args.json {
        outln!(
            "{}: {} LSTM {} x {}, {} parameters, metadata agrees with the graph",
            args.model.display(),
            m.architecture.arch,
            m.architecture.layers,
            m.architecture.hidden,
            m.parameters
        );
    }
    let Some(fixture) = &args.fixture else {
        return Ok(());
    };
    let fixture_data = ParityFixture::read(fixture)?;
    let ort = check_loaded_parity(&mut estimator, &model_bytes, &fixture_data)?;
    let native_report = native_model
        .map(|(path, model)| check_native_model_parity(model, path, &fixture_data))
        .transpose()?;
    if args.json {
        let mut out = serde_json::json!({
            "model": args.model,
            "fixture": fixture,
            "tolerance": args.tolerance,
            "ort": parity_json(&ort),
            "native": native_report.as_ref().map(parity_json),
        });
        if let (Some(path), Some(serde_json::Value::Object(o))) = (&native, out.get_mut("native")) {
            o.insert("blob".into(), serde_json::json!(path));
        }
        outln!(
            "{}",
            serde_json::to_string_pretty(&super::without_nulls(out))?
        );
    } else {
        let line = |name: &str, r: &ParityReport| -> anyhow::Result<()> {
            outln!(
                "parity {name}: {} sequences, {} steps, max relative error {:.3e} (LSM {:.3e}), tolerance {:.1e}",
                r.sequences, r.steps, r.max_relative_error, r.max_lsm_relative_error, args.tolerance
            );
            Ok(())
        };
        line("ONNX Runtime", &ort)?;
        match &native_report {
            Some(r) => line("native", r)?,
            None => outln!(
                "parity native: no blob (write one with `adaptigrip export-native --model {}`)",
                args.model.display()
            ),
        }
    }
    anyhow::ensure!(
        ort.max_relative_error <= args.tolerance,
        "Rust/ONNX Runtime differs from PyTorch by {:.3e} > {:.1e}",
        ort.max_relative_error,
        args.tolerance
    );
    if let Some(r) = &native_report {
        anyhow::ensure!(
            r.max_relative_error <= args.tolerance,
            "the native LSTM differs from PyTorch by {:.3e} > {:.1e}",
            r.max_relative_error,
            args.tolerance
        );
    }
    Ok(())
}
