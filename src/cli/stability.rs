//! `adaptigrip stability`.

use adaptigrip::analysis::{delayed_loop, lagged_loop};
use adaptigrip::controllers::{H2_I, H2_P};
use adaptigrip::plants::ranges::{DELAY_STEPS, PI_GAIN_I, PI_GAIN_P};
use adaptigrip::plants::Conditions;
use adaptigrip::report::plot::heatmap;
use adaptigrip::stability::{
    constant_eta_bound, stable_interval, DelayedLoop, H2Design, LoopLag, NormGrid, PiGains,
};
use anyhow::{anyhow, Context};
use serde_json::{json, Value};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Write the spectral-norm map ||A(I, P)|| with its ||A|| = 1 contour (SVG).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    /// How many control periods old the force the controller sees is (0 to 20).
    #[arg(
        long,
        value_name = "D",
        default_value = "0",
        allow_hyphen_values = true
    )]
    delay_steps: String,
    /// The normalised gains "P,I" (P = K_P T, I = K_I T; the paper's 1,0.5), or "h2": the
    /// noise-optimal gains of controller pi:h2, shown beside the paper's, or (with --lag)
    /// "lag": the gains of controller pi:lag designed for that lag.
    #[arg(
        long,
        value_name = "P,I|h2|lag",
        default_value = "1,0.5",
        allow_hyphen_values = true
    )]
    gains: String,
    /// Analyse the loop on a rig's lag instead of a whole delay: the force read DELAY_MS late
    /// through a first-order filter of corner BANDWIDTH_HZ (0: none), the drive's velocity
    /// loop VELOCITY_LAG_MS (default the benchmark's 5 ms), at the benchmark's 10 ms period.
    #[arg(
        long,
        value_name = "DELAY_MS:BANDWIDTH_HZ[:VELOCITY_LAG_MS]",
        allow_hyphen_values = true
    )]
    lag: Option<String>,
}

/// Which gains were asked for.
enum Gains {
    Given(PiGains),
    H2,
    Lag,
}

fn parse_delay(text: &str) -> anyhow::Result<usize> {
    let refuse = || {
        anyhow!(
            "`--delay-steps` must be a whole number in {} ({}), got \"{text}\"",
            DELAY_STEPS,
            DELAY_STEPS.why
        )
    };
    let v: f64 = text.trim().parse().map_err(|_| refuse())?;
    if !DELAY_STEPS.contains(v) || v.fract() != 0.0 {
        return Err(refuse());
    }
    Ok(v as usize)
}

fn parse_gains(text: &str) -> anyhow::Result<Gains> {
    if text.trim() == "h2" {
        return Ok(Gains::H2);
    }
    if text.trim() == "lag" {
        return Ok(Gains::Lag);
    }
    let malformed = || {
        anyhow!(
            "`--gains` must be \"P,I\" (two numbers: P = K_P T in {PI_GAIN_P}, I = K_I T in {PI_GAIN_I}, e.g. 1,0.5), \"h2\" or \"lag\", got \"{text}\""
        )
    };
    let (p, i) = text.split_once(',').ok_or_else(malformed)?;
    let p: f64 = p.trim().parse().map_err(|_| malformed())?;
    let i: f64 = i.trim().parse().map_err(|_| malformed())?;
    let p = PI_GAIN_P
        .check("--gains P", p)
        .map_err(|e| anyhow!("{e} ({})", PI_GAIN_P.why))?;
    let i = PI_GAIN_I
        .check("--gains I", i)
        .map_err(|e| anyhow!("{e} ({})", PI_GAIN_I.why))?;
    Ok(Gains::Given(PiGains::new(p, i)))
}

/// The delayed-loop analysis of `gains` as JSON and as text lines.
fn analyse(gains: PiGains, delay_steps: usize) -> anyhow::Result<(Value, Vec<String>)> {
    delayed_loop(gains, delay_steps).map_err(anyhow::Error::msg)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let delay_steps = parse_delay(&args.delay_steps)?;
    let gains = parse_gains(&args.gains)?;
    if let Some(text) = &args.lag {
        anyhow::ensure!(
            delay_steps == 0,
            "--lag and --delay-steps both give the delay: use one"
        );
        let lag = parse_lag(text)?;
        let (value, lines) = analyse_lagged(&gains, lag)?;
        return print(&args, value, &lines);
    }
    match gains {
        Gains::Lag => Err(anyhow!("`--gains lag` needs --lag DELAY_MS:BANDWIDTH_HZ")),
        Gains::Given(g) if g == PiGains::PAPER && delay_steps == 0 => paper(&args),
        Gains::Given(g) => {
            let (value, lines) = analyse(g, delay_steps)?;
            print(&args, value, &lines)
        }
        Gains::H2 => {
            let design = H2Design::DEFAULT;
            let h2 = PiGains::new(H2_P, H2_I);
            let (mut value, mut lines) = analyse(h2, delay_steps)?;
            let (paper_value, paper_lines) = analyse(PiGains::PAPER, delay_steps)?;
            value["design"] = json!({
                "objective": "noise gain (H2 norm from sensor noise to force) at eta = 1",
                "delay_steps": design.delay_steps,
                "eta_range": [design.eta_range.0, design.eta_range.1],
                "max_spectral_radius": design.max_spectral_radius,
            });
            value["paper"] = paper_value;
            lines.insert(
                0,
                format!(
                    "pi:h2, the noise-optimal gains: least noise gain at eta = 1 with spectral radius <= {} for every constant eta in [{}, {}] (no delay; a bound for a fixed bias: the time-varying certificate is the contraction interval below)",
                    design.max_spectral_radius, design.eta_range.0, design.eta_range.1
                ),
            );
            lines.push("the paper's gains, for comparison:".into());
            lines.extend(paper_lines);
            print(&args, value, &lines)
        }
    }
}

/// `--lag DELAY_MS:BANDWIDTH_HZ[:VELOCITY_LAG_MS]` at the benchmark's period.
fn parse_lag(text: &str) -> anyhow::Result<LoopLag> {
    let refuse = |why: String| {
        anyhow!("`--lag` must be DELAY_MS:BANDWIDTH_HZ[:VELOCITY_LAG_MS] (e.g. 15:20), {why}, got \"{text}\"")
    };
    let parts: Vec<&str> = text.split(':').collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(refuse("two or three numbers".into()));
    }
    let number = |name: &str, t: &str, range: &adaptigrip::plants::Range| -> anyhow::Result<f64> {
        let v: f64 = t
            .trim()
            .parse()
            .map_err(|_| refuse(format!("{name} is not a number")))?;
        range.check(name, v).map_err(|e| anyhow!("--lag {e}"))
    };
    use adaptigrip::plants::ranges;
    let defaults = Conditions::default();
    let delay_ms = number("DELAY_MS", parts[0], &ranges::LAG_DELAY_MS)?;
    let bandwidth_hz = number("BANDWIDTH_HZ", parts[1], &ranges::FORCE_BANDWIDTH_HZ)?;
    let velocity_lag_s = match parts.get(2) {
        Some(t) => number("VELOCITY_LAG_MS", t, &ranges::LAG_DELAY_MS)? * 1e-3,
        None => defaults.velocity_lag_s,
    };
    let lag = LoopLag {
        period_s: defaults.period_s,
        force_delay_s: delay_ms * 1e-3,
        force_bandwidth_hz: bandwidth_hz,
        velocity_lag_s,
    };
    lag.validate().map_err(|e| anyhow!("--lag: {e}"))?;
    Ok(lag)
}

/// The lagged-loop analysis of `gains` (the designed ones for [`Gains::Lag`]) on `lag`.
fn analyse_lagged(gains: &Gains, lag: LoopLag) -> anyhow::Result<(Value, Vec<String>)> {
    let gains = match gains {
        Gains::Given(g) => Some(*g),
        Gains::H2 => Some(PiGains::new(H2_P, H2_I)),
        Gains::Lag => None,
    };
    lagged_loop(gains, lag).map_err(|e| anyhow!(e))
}

fn print(args: &Args, value: Value, lines: &[String]) -> anyhow::Result<()> {
    if args.plot.is_some() {
        write_plot(args)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        for line in lines {
            outln!("{line}");
        }
        if let Some(p) = &args.plot {
            outln!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The 201-point grid of the paper's spectral-norm map.
fn grid() -> NormGrid {
    // 0.5 and 1.0 are grid points of a 201-point grid over [0, 2] x [0, 2].
    NormGrid::uniform((0.0, 2.0), (0.0, 2.0), 201)
}

fn write_plot(args: &Args) -> anyhow::Result<()> {
    if let Some(path) = &args.plot {
        let grid = grid();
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
        )
        .with_context(|| format!("--plot {}", path.display()))?;
    }
    Ok(())
}

/// The paper's case, D = 0 and P = 1, I = 0.5: what the command printed before it took
/// `--delay-steps` and `--gains` (the JSON adds the delayed-loop analysis under "delayed").
fn paper(args: &Args) -> anyhow::Result<()> {
    let (lo, hi) = stable_interval();
    let grid = grid();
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
    write_plot(args)?;
    if args.json {
        let (delayed, _) = analyse(PiGains::PAPER, 0)?;
        outln!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "interval": [lo, hi],
                "interval_closed_form": [(3.0 - 3f64.sqrt()) / 2.0, (3.0 + 3f64.sqrt()) / 2.0],
                "min_norm": min_norm,
                "min_norm_at": { "i": [i_lo, i_hi], "p": [p_lo, p_hi] },
                "constant_eta_bound": constant,
                "grid": { "i": [0.0, 2.0], "p": [0.0, 2.0], "points_per_axis": 201 },
                "delayed": delayed,
            }))?
        );
    } else {
        outln!("time-varying contraction interval of eta = k̂/k (||A(eta)||_2 < 1: any eta(t) inside it contracts the error): ({lo:.7}, {hi:.7})");
        outln!(
            "  closed form ((3 - sqrt 3)/2, (3 + sqrt 3)/2) = ({:.7}, {:.7})",
            (3.0 - 3f64.sqrt()) / 2.0,
            (3.0 + 3f64.sqrt()) / 2.0
        );
        outln!("minimum ||A(I, P)|| = {min_norm:.4} at I = {i_lo}..{i_hi}, P = {p_lo}..{p_hi} (grid step 0.01)");
        outln!("constant eta (a fixed estimate bias): spectral radius < 1 for every eta > {constant:.4}: the constant-eta stable set ({constant:.4}, inf)");
        let (best, rbest) = DelayedLoop::new(PiGains::PAPER, 0)
            .map(|l| l.smallest_radius())
            .map_err(|e| anyhow!("{e}"))?;
        outln!("smallest spectral radius {rbest:.6} at eta = {best:.6} (exactly 1/3 at 9/8)");
        if let Some(p) = &args.plot {
            outln!("wrote {}", p.display());
        }
    }
    Ok(())
}
