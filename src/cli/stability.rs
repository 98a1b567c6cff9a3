//! `adaptigrip stability`.

use adaptigrip::core::stability::{constant_eta_bound, stable_interval, NormGrid};
use adaptigrip::report::plot::heatmap;
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Write the spectral-norm map ||A(I, P)|| with its ||A|| = 1 contour (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (lo, hi) = stable_interval();
    // 0.5 and 1.0 are grid points of a 201-point grid over [0, 2] x [0, 2].
    let grid = NormGrid::uniform((0.0, 2.0), (0.0, 2.0), 201);
    let (min_norm, at) = grid.minimum(1e-9);
    let i_at: Vec<f64> = at.iter().map(|&(i, _)| i).collect();
    let p_at: Vec<f64> = at.iter().map(|&(_, p)| p).collect();
    let fold = |v: &[f64], f: fn(f64, f64) -> f64, init: f64| v.iter().copied().fold(init, f);
    let (i_lo, i_hi) = (
        fold(&i_at, f64::min, f64::INFINITY),
        fold(&i_at, f64::max, f64::NEG_INFINITY),
    );
    let (p_lo, p_hi) = (
        fold(&p_at, f64::min, f64::INFINITY),
        fold(&p_at, f64::max, f64::NEG_INFINITY),
    );
    let constant = constant_eta_bound();
    if let Some(path) = &args.plot {
        heatmap(
            path,
            "Spectral norm of A(I, P)",
            "P = K_P T k / k̂",
            "I = K_I T k / k̂",
            &grid.p_values,
            &grid.i_values,
            &grid.norms,
            (0.6, 2.0),
            1.0,
        )?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "interval": [lo, hi],
                "interval_closed_form": [(3.0 - 3f64.sqrt()) / 2.0, (3.0 + 3f64.sqrt()) / 2.0],
                "min_norm": min_norm,
                "min_norm_at": { "i": [i_lo, i_hi], "p": [p_lo, p_hi] },
                "constant_eta_bound": constant,
                "grid": { "i": [0.0, 2.0], "p": [0.0, 2.0], "points_per_axis": 201 },
            }))?
        );
    } else {
        println!("stable interval of eta = k̂/k (||A(eta)|| < 1): ({lo:.7}, {hi:.7})");
        println!(
            "  closed form ((3 - sqrt 3)/2, (3 + sqrt 3)/2) = ({:.7}, {:.7})",
            (3.0 - 3f64.sqrt()) / 2.0,
            (3.0 + 3f64.sqrt()) / 2.0
        );
        println!("minimum ||A(I, P)|| = {min_norm:.4} at I = {i_lo}..{i_hi}, P = {p_lo}..{p_hi} (grid step 0.01)");
        println!("constant eta: spectral radius < 1 for every eta > {constant:.4}");
        if let Some(p) = &args.plot {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}
