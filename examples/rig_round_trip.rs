//! A user's round trip on a rig whose lag nobody told them: record one run with the
//! identification experiment on a spring, identify the rig from the recording, design the
//! loop for what was identified (`ESTIMATOR@lag:D:B+pi:lag:D:B`), and bench it on the 14
//! paper objects under the rig's true conditions, beside the same loop designed for the
//! true lag and the undesigned `lstm+pi:h2`.
//!
//! `cargo run --release --example rig_round_trip --features sim,identify,lstm`
//! (`make round-trip`).

use adaptigrip::identify::{identify, Recording};
use adaptigrip::plants::{library, Conditions, ModelSpec, ObjectSpec, ReferenceSpec};
use adaptigrip::sim::{bench, simulate, Combination};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Three rigs other than the preset: (delay s, bandwidth Hz, noise N, backlash mm,
    // jitter s, bias drift N/√s).
    let rigs = [
        (0.010, 40.0, 0.03, 0.02, 0.0005, 0.001),
        (0.025, 15.0, 0.05, 0.05, 0.001, 0.002),
        (0.005, 10.0, 0.08, 0.0, 0.0, 0.0),
    ];
    let spring = ObjectSpec {
        name: "spring".into(),
        model: ModelSpec::Linear {
            stiffness_n_per_mm: 1.0,
        },
        fingertip_n_per_mm: None,
        drift: None,
        break_force_n: None,
        friction_mu: None,
        mass_kg: None,
    };
    println!(
        "| true delay, bandwidth, noise, backlash, jitter, drift | identified delay, bandwidth | floor | designed for the identified lag | designed for the true lag | lstm+pi:h2 |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for (delay, bandwidth, noise, backlash, jitter, drift) in rigs {
        let truth = Conditions {
            force_delay_s: delay,
            force_bandwidth_hz: bandwidth,
            force_noise_n: noise,
            backlash_mm: backlash,
            period_jitter_s: jitter,
            force_bias_drift_n_per_sqrt_s: drift,
            ..Conditions::default()
        };
        // 1. One 30 s recording with the relay experiment, under a slow, safe loop.
        let recording_conditions = Conditions {
            duration_s: 30.0,
            ..truth
        };
        let recorder: Combination = "fixed:8+pi".parse()?;
        let run = simulate(
            &spring,
            &recorder.excited(),
            &recording_conditions,
            &ReferenceSpec::default(),
        )?;
        // 2. Identification, told nothing of `truth`.
        let rig = identify(&Recording::from(run.trace.records.as_slice()))?;
        let (d_ms, b_hz) = (rig.force_delay_s.value * 1e3, rig.force_bandwidth_hz.value);
        // 3. The loop designed for what was identified, and for the truth.
        let identified = format!("lstm@lag:{d_ms:.1}:{b_hz:.1}+pi:lag:{d_ms:.1}:{b_hz:.1}");
        let combos: Vec<Combination> = [identified.as_str(), "lstm@lag+pi:lag", "lstm+pi:h2"]
            .iter()
            .map(|name| name.parse())
            .collect::<Result<_, _>>()?;
        // 4. The benchmark under the rig's true conditions, 3 seeds.
        let mut scenario = library::builtin_scenario();
        scenario.conditions = truth;
        let report = bench(&scenario, &combos, 3, &|| {}, &|_| {})?;
        let cell = |i: usize| {
            let a = &report.averages[i];
            format!(
                "{:.3}±{:.3} N / {:.2} s, {:.1}× floor, {} of {} unsettled",
                a.asymptotic_error_n,
                a.asymptotic_error_ci95_n.unwrap_or(0.0),
                a.probing_time_s,
                a.asymptotic_error_floor_multiple.unwrap_or(f64::NAN),
                a.unsettled_runs,
                a.runs
            )
        };
        println!(
            "| {:.0} ms, {bandwidth} Hz, {noise} N, {backlash} mm, {:.1} ms, {drift} N/√s | {d_ms:.1} ± {:.1} ms, {b_hz:.1} ± {:.1} Hz | {noise} N | {} | {} | {} |",
            delay * 1e3,
            jitter * 1e3,
            rig.force_delay_s.uncertainty * 1e3,
            rig.force_bandwidth_hz.uncertainty,
            cell(0),
            cell(1),
            cell(2)
        );
    }
    Ok(())
}
