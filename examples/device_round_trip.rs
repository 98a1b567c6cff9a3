//! The round trip on the device, on rigs whose conditions nobody told the identification:
//! the firmware in the loop (its `hil` build under QEMU, on a plant computed here under the
//! rig's conditions) records a relay experiment in host mode on a spring; `identify` finds
//! the rig's lag from that recording; the loop designed for it
//! (`lstm@lag:D:B+pi:lag:D:B`) is configured onboard by parameter; and the firmware in the
//! loop runs it on the 14 paper objects under the same conditions. Beside it, the simulated
//! bench of the same design (what a user would have benched before deploying).
//!
//! `make firmware`, then `cargo run --release --example device_round_trip --features
//! deploy,identify,lstm` (`make device-round-trip`).

use adaptigrip::deploy::hil::{bench_hil, find_hil_firmware, run_hil_in_mode, HilBenchSettings};
use adaptigrip::hardware::protocol::Mode;
use adaptigrip::identify::{identify, Recording};
use adaptigrip::plants::{library, Conditions, ModelSpec, ObjectSpec, ReferenceSpec};
use adaptigrip::sim::{bench, Combination, CombinationSpec};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Three rigs other than the preset: (delay s, bandwidth Hz, noise N, backlash mm, bias
    // drift N/√s). The device's tick is its own clock: no host period jitter in the loop.
    let rigs = [
        (0.010, 40.0, 0.03, 0.02, 0.001),
        (0.025, 15.0, 0.05, 0.05, 0.002),
        (0.005, 10.0, 0.08, 0.0, 0.0),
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
    let image = find_hil_firmware("lsm+pi")?;
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let native = |name: &str| -> Result<Combination, String> {
        name.parse::<CombinationSpec>()
            .and_then(Combination::with_native_lstm)
            .map_err(|e| e.to_string())
    };
    println!(
        "| rig: delay, bandwidth, noise, backlash, bias drift | identified in the loop | designed | onboard in the loop, 14 objects, 8 s | simulated, 5 seeds | wall time |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for (delay, bandwidth, noise, backlash, drift) in rigs {
        let started = Instant::now();
        let truth = Conditions {
            force_delay_s: delay,
            force_bandwidth_hz: bandwidth,
            force_noise_n: noise,
            backlash_mm: backlash,
            force_bias_drift_n_per_sqrt_s: drift,
            duration_s: 8.0,
            ..Conditions::default()
        };
        // 1. The relay recording: 30 s on a spring, the firmware in the loop in host mode
        // under the recorder of the simulated round trip.
        let recorder: Combination = "fixed:8+pi".parse()?;
        let recording = run_hil_in_mode(
            &image,
            &spring,
            &Conditions {
                duration_s: 30.0,
                ..truth
            },
            &ReferenceSpec::default(),
            &recorder.excited(),
            Mode::Host,
        )?;
        // 2. Identification, told nothing of `truth`.
        let rig = identify(&Recording::from(recording.records.as_slice()))?;
        let (d_ms, b_hz) = (rig.force_delay_s.value * 1e3, rig.force_bandwidth_hz.value);
        // 3. The loop designed for what was identified: configured onboard by parameter.
        let designed = format!("lstm@lag:{d_ms:.1}:{b_hz:.1}+pi:lag:{d_ms:.1}:{b_hz:.1}");
        let mut scenario = library::builtin_scenario();
        scenario.objects = library::paper_objects();
        scenario.conditions = truth;
        let images = vec![(designed.clone(), image.clone())];
        let settings = HilBenchSettings {
            seeds: 1,
            jobs,
            mode: Mode::Onboard,
            combination: &native,
        };
        // 4. The bench of that combination, onboard in the loop, under the same conditions.
        let device = bench_hil(&scenario, &images, &settings, &|_, _, _| {})?;
        let wall_s = started.elapsed().as_secs_f64();
        let simulated = bench(&scenario, &[native(&designed)?], 5, &|| {}, &|_| {})?;
        let (d, s) = (&device.averages[0], &simulated.averages[0]);
        println!(
            "| {:.0} ms, {bandwidth} Hz, {noise} N, {backlash} mm, {drift} N/√s | {d_ms:.1} ± {:.1} ms, {b_hz:.1} ± {:.1} Hz | `{designed}` | {:.3} N, {:.1}× floor, {} of {} unsettled | {:.3} ± {:.3} N, {:.1}× floor | {wall_s:.0} s |",
            delay * 1e3,
            rig.force_delay_s.uncertainty * 1e3,
            rig.force_bandwidth_hz.uncertainty,
            d.asymptotic_error_n,
            d.asymptotic_error_floor_multiple.unwrap_or(f64::NAN),
            d.unsettled_runs,
            d.runs,
            s.asymptotic_error_n,
            s.asymptotic_error_ci95_n.unwrap_or(0.0),
            s.asymptotic_error_floor_multiple.unwrap_or(f64::NAN),
        );
    }
    Ok(())
}
