//! `adaptigrip export-native`.

use adaptigrip::estimators::onnx_import::blob_from_onnx;
use adaptigrip::estimators::NativeModel;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The model (.onnx; its metadata .json beside it).
    #[arg(long, value_name = "FILE.onnx")]
    model: PathBuf,
    /// Where to write the blob (default: the model's path with the extension .bin).
    #[arg(long, value_name = "FILE.bin")]
    out: Option<PathBuf>,
    /// Overwrite an existing blob (refused without it).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let blob = blob_from_onnx(&args.model, &args.model.with_extension("json"))?;
    let model = NativeModel::parse(&blob)?;
    let header = model.header();
    let out = args.out.unwrap_or_else(|| args.model.with_extension("bin"));
    anyhow::ensure!(
        args.force || !out.exists(),
        "{} exists: pass --force to overwrite it, or --out another file",
        out.display()
    );
    std::fs::write(&out, &blob)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", out.display()))?;
    outln!(
        "{}: native LSTM {} x {}, {} parameters, {} bytes, from {}",
        out.display(),
        header.layers,
        header.hidden,
        model.parameters(),
        blob.len(),
        args.model.display()
    );
    Ok(())
}
