//! `adaptigrip identify`.

use crate::replay::read_log;
use adaptigrip::identify::{identify, Recording};
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A recorded run: a `trace.csv` of `run`, `simulate` or `grasp`, or any CSV with time
    /// (s), force (N), position (mm) and commanded velocity (mm/s) columns.
    #[arg(long, value_name = "FILE.csv")]
    log: PathBuf,
    /// Print JSON instead of the `[conditions]` block.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let log = read_log(&args.log)?;
    let name = args.log.display();
    let velocity = log.velocity_command_mm_s.with_context(|| {
        format!("{name}: no commanded-velocity column (expected one of velocity_command_mm_s, velocity_mm_s, velocity, v)")
    })?;
    let recording = Recording {
        time_s: log.samples.iter().map(|s| s.time_s).collect(),
        force_n: log.samples.iter().map(|s| s.force_n).collect(),
        position_mm: log.samples.iter().map(|s| s.position_mm).collect(),
        velocity_command_mm_s: velocity,
    };
    let rig = identify(&recording).with_context(|| format!("{name}"))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&rig)?);
    } else {
        outln!(
            "# identified from {name}: {} samples, {} after contact",
            rig.samples,
            rig.contact_samples
        );
        out!("{}", rig.conditions_toml());
    }
    Ok(())
}
