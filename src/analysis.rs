//! The command line's JSON as data, for the command line and the Python package alike: the
//! `stability` command's analyses, and the rule that a key of what did not happen is left
//! out rather than printed as null.

use crate::stability::{
    delayed_system_matrix, design_for_lag, smallest_delayed_radius, spectral_radius_of,
    DelayedLoop, DelayedLoopError, LaggedLoop, LoopLag, PiGains,
};
use serde_json::{json, Value};

/// A finite number, or the string "inf" for an unbounded end or an infinite gain (JSON has
/// no infinity, and the project's JSON has no null).
pub fn end(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        json!("inf")
    }
}

/// [`end`] as text: seven decimals, or `inf`.
pub fn fmt_end(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.7}")
    } else {
        "inf".into()
    }
}

/// A number as a person reads it: to 12 significant digits (no float noise: `22.7`, not
/// `22.700000000000003`), plain in [0.01, 1e4), in exponent form outside (`1e-300`, not
/// three hundred digits).
///
/// ```
/// assert_eq!(adaptigrip::analysis::short(0.5), "0.5");
/// assert_eq!(adaptigrip::analysis::short(1e-300), "1e-300");
/// assert_eq!(adaptigrip::analysis::short(0.0227 * 1e3), "22.7");
/// assert_eq!(adaptigrip::analysis::short(0.0), "0");
/// ```
pub fn short(v: f64) -> String {
    let v = format!("{v:.11e}").parse::<f64>().unwrap_or(v);
    if v.is_finite() && v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The delayed-loop analysis of the stiffness-scaled PI with `gains`, the force measured
/// `delay_steps` periods late: as JSON (the keys of `adaptigrip stability --json`) and as the
/// text lines the command prints. An error says why the loop cannot be analysed.
///
/// ```
/// let (json, _) = adaptigrip::analysis::delayed_loop(adaptigrip::stability::PiGains::PAPER, 0).unwrap();
/// assert_eq!(json["stable"], true);
/// ```
pub fn delayed_loop(gains: PiGains, delay_steps: usize) -> Result<(Value, Vec<String>), String> {
    let head = format!(
        "gains P = K_P T = {}, I = K_I T = {}; force measured {delay_steps} period(s) late",
        short(gains.p),
        short(gains.i)
    );
    let l = match DelayedLoop::new(gains, delay_steps) {
        Ok(l) => l,
        Err(DelayedLoopError::NeverStable) => {
            let why = format!(
                "unstable for every constant eta in [0.01, 1000] (small gains need P > D I: here {} vs {})",
                short(gains.p),
                short(delay_steps as f64 * gains.i)
            );
            let r1 = spectral_radius_of(&delayed_system_matrix(1.0, gains, delay_steps));
            let (best, rbest) = smallest_delayed_radius(gains, delay_steps);
            return Ok((
                // No interval and no noise gain: their keys are left out.
                json!({
                    "gains": { "p": gains.p, "i": gains.i },
                    "delay_steps": delay_steps,
                    "stable": false,
                    "why": why,
                    "spectral_radius_at_eta_1": end(r1),
                    "min_spectral_radius": end(rbest),
                    "min_spectral_radius_at_eta": best,
                }),
                vec![
                    head,
                    format!("  {why}"),
                    format!("  spectral radius at eta = 1: {r1:.6}; smallest {rbest:.6} at eta = {best:.6}"),
                ],
            ));
        }
        Err(e) => {
            return Err(format!(
                "cannot analyse gains P = {}, I = {} with {delay_steps} period(s) of delay: {e}",
                short(gains.p),
                short(gains.i)
            ))
        }
    };
    let (clo, chi) = l.constant_eta_interval();
    let (tlo, thi) = l.contraction_interval();
    let r1 = l.spectral_radius(1.0);
    let (best, rbest) = l.smallest_radius();
    let noise = l.noise_gain(1.0);
    let norm_name = if delay_steps == 0 && l.weight().is_identity(0.0) {
        "||A(eta)||_2 < 1, the paper's norm".to_string()
    } else {
        format!(
            "||A(eta)||_W < 1, W the Lyapunov weight at eta = {:.4}",
            l.reference_eta()
        )
    };
    let mut lines = vec![
        head,
        format!(
            "  constant eta = k̂/k (a fixed estimate bias): spectral radius < 1 for eta in ({}, {}){}",
            fmt_end(clo),
            fmt_end(chi),
            if l.constant_eta_set_is_interval() {
                ""
            } else {
                " (and other disjoint parts)"
            }
        ),
        format!(
            "  time-varying eta(t): contracts ({norm_name}) for eta(t) in ({}, {})",
            fmt_end(tlo),
            fmt_end(thi)
        ),
        format!(
            "  spectral radius at eta = 1: {r1:.6}{}; smallest {rbest:.6} at eta = {best:.6}",
            if r1 < 1.0 { "" } else { " (unstable)" }
        ),
    ];
    if noise.is_finite() {
        lines.push(format!(
            "  noise gain at eta = 1 (H2): std of F per std of sensor noise = {noise:.4}"
        ));
    } else {
        lines.push("  noise gain at eta = 1 (H2): infinite (unstable at eta = 1)".into());
    }
    let value = json!({
        "gains": { "p": gains.p, "i": gains.i },
        "delay_steps": delay_steps,
        "stable": true,
        "constant_eta_interval": [end(clo), end(chi)],
        "constant_eta_set_is_interval": l.constant_eta_set_is_interval(),
        "contraction_interval": [end(tlo), end(thi)],
        "contraction_reference_eta": l.reference_eta(),
        "spectral_radius_at_eta_1": end(r1),
        "min_spectral_radius": rbest,
        "min_spectral_radius_at_eta": best,
        "weighted_norm_at_eta_1": end(l.weighted_norm(1.0)),
        "noise_gain_at_eta_1": end(noise),
    });
    Ok((value, lines))
}

/// `value` without its nulls, at every depth: the project's JSON leaves out the key of what
/// did not happen (no silence injected, no metrics of a run that did not finish) rather than
/// printing it as null.
///
/// ```
/// let v = adaptigrip::analysis::without_nulls(serde_json::json!({"a": null, "b": [{"c": null, "d": 1}]}));
/// assert_eq!(v, serde_json::json!({"b": [{"d": 1}]}));
/// ```
pub fn without_nulls(value: Value) -> Value {
    match value {
        Value::Object(map) => Value::Object(
            map.into_iter()
                .filter(|(_, v)| !v.is_null())
                .map(|(k, v)| (k, without_nulls(v)))
                .collect(),
        ),
        Value::Array(items) => Value::Array(items.into_iter().map(without_nulls).collect()),
        other => other,
    }
}

/// The analysis of the stiffness-scaled PI on a rig's lag (`adaptigrip stability --lag`):
/// `gains`, or (`None`) the gains designed for the lag (`pi:lag`), as JSON (the command's
/// keys) and as the text lines it prints. An error says why no gains were found.
///
/// ```
/// use adaptigrip::stability::{LoopLag, PiGains};
/// let lag = LoopLag { period_s: 0.01, force_delay_s: 0.015, force_bandwidth_hz: 20.0, velocity_lag_s: 0.005 };
/// let (paper, _) = adaptigrip::analysis::lagged_loop(Some(PiGains::PAPER), lag).unwrap();
/// assert_eq!(paper["stable"], false);
/// let (designed, _) = adaptigrip::analysis::lagged_loop(None, lag).unwrap();
/// assert_eq!(designed["stable"], true);
/// ```
pub fn lagged_loop(gains: Option<PiGains>, lag: LoopLag) -> Result<(Value, Vec<String>), String> {
    let mut value = json!({});
    let mut lines = Vec::new();
    let g = match gains {
        Some(g) => g,
        None => {
            let (design, g, _) = design_for_lag(lag)
                .ok_or_else(|| format!("no PI gains meet the lag design for {lag:?}"))?;
            value["design"] = json!({
                "objective": "noise gain (H2 norm from sensor noise to force) at eta = 1",
                "nominal_spectral_radius": design.nominal_spectral_radius,
                "max_spectral_radius": design.max_spectral_radius,
                "eta_range": [design.eta_range.0, design.eta_range.1],
                "delay_margin_s": design.delay_margin_s,
            });
            lines.push(format!(
                "pi:lag, designed for this lag: least noise gain at eta = 1 with spectral radius <= {:.4} at eta = 1 and <= {:.4} for every constant eta in [{}, {}] and every delay within +-{} ms (bounds for a fixed bias)",
                design.nominal_spectral_radius,
                design.max_spectral_radius,
                design.eta_range.0,
                design.eta_range.1,
                design.delay_margin_s * 1e3
            ));
            g
        }
    };
    let l = LaggedLoop::new(g, lag);
    lines.push(format!(
        "gains P = K_P T = {}, I = K_I T = {}; force read {} ms late through a {} Hz filter, drive lag {} ms, period {} ms",
        short(g.p),
        short(g.i),
        short(lag.force_delay_s * 1e3),
        short(lag.force_bandwidth_hz),
        short(lag.velocity_lag_s * 1e3),
        short(lag.period_s * 1e3)
    ));
    value["gains"] = json!({ "p": g.p, "i": g.i });
    value["lag"] = json!({
        "period_s": lag.period_s,
        "force_delay_s": lag.force_delay_s,
        "force_bandwidth_hz": lag.force_bandwidth_hz,
        "velocity_lag_s": lag.velocity_lag_s,
    });
    match l.constant_eta_interval() {
        Some((lo, hi)) => {
            value["constant_eta_interval"] = json!([end(lo), end(hi)]);
            lines.push(format!(
                "  constant eta = k̂/k (a fixed estimate bias): spectral radius < 1 for eta in ({}, {})",
                fmt_end(lo),
                fmt_end(hi)
            ));
        }
        None => lines.push("  unstable for every constant eta in [0.01, 1000]".into()),
    }
    value["stable"] = json!(l.constant_eta_interval().is_some());
    match l.contraction_interval() {
        Some((lo, hi)) => {
            value["contraction_interval"] = json!([end(lo), end(hi)]);
            lines.push(format!(
                "  time-varying eta(t): contracts (||A(eta)||_W < 1, W the Lyapunov weight at the reference eta) for eta(t) in ({}, {})",
                fmt_end(lo),
                fmt_end(hi)
            ));
        }
        None => lines.push("  time-varying eta(t): no contraction certificate found".into()),
    }
    let r1 = l.spectral_radius(1.0);
    let (best, rbest) = l.smallest_radius();
    value["spectral_radius_at_eta_1"] = end(r1);
    value["min_spectral_radius"] = end(rbest);
    value["min_spectral_radius_at_eta"] = json!(best);
    lines.push(format!(
        "  spectral radius at eta = 1: {r1:.6}{}; smallest {rbest:.6} at eta = {best:.6}",
        if r1 < 1.0 { "" } else { " (unstable)" }
    ));
    let noise = l.noise_gain(1.0);
    value["noise_gain_at_eta_1"] = end(noise);
    lines.push(if noise.is_finite() {
        format!("  noise gain at eta = 1 (H2): std of F per std of sensor noise = {noise:.4}")
    } else {
        "  noise gain at eta = 1 (H2): infinite (unstable at eta = 1)".into()
    });
    Ok((value, lines))
}
