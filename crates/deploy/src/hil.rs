//! Hardware in the loop under QEMU: a combination onboard, on a plant of `adaptigrip-plants`
//! computed here: a built-in combination on the built-in image, configured with the design
//! the host makes of it for the run's conditions ([`crate::device_design`]), or an image's
//! own combination.
//!
//! The image is a `hil` build (`make firmware` builds the built-in one): its
//! sensors and motor are USART2, QEMU's second serial port. Each 1 kHz tick the host sends
//! the plant's sample for that tick ([`HilSample`]), the firmware runs the tick on it (the
//! velocity loop, supervision and, every 10th tick, its estimator and controller), and
//! answers the motor duty it set ([`HilActuation`]); the host applies the duty to the plant
//! for one millisecond and sends the next sample. The firmware runs no tick without a sample,
//! so the run is in lockstep with the plant: it does not depend on how fast QEMU or the host
//! go, and the same seed gives the same run.
//!
//! The plant is the benchmark's ([`adaptigrip_sim::simulated_plant`]): any object of the
//! library or a scenario file, under the scenario's conditions (sensor noise, lag and
//! bandwidth, the actuator's lag and play), stepped at the tick. Its actuator takes the duty
//! times the motor's no-load speed as its velocity command. The protocol link (USART1) is the
//! one every run uses: the host configures, sends the plan and, when the device reports its
//! run done, downloads the device's record as the run's trace.

use crate::{device_design, device_reference, DeployError};
use adaptigrip_core::metrics::{evaluate, TrackingMetrics};
use adaptigrip_core::{Plant, PlantError, StepRecord};
use adaptigrip_hw_stm32::firmware::FirmwareSettings;
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::host::{DeviceInfo, DriverSettings, GripperError, Stm32Gripper};
use adaptigrip_hw_stm32::link::ByteLink;
use adaptigrip_hw_stm32::protocol::{
    Config, HilActuation, HilSample, Mode, OnboardPlan, PartsDesign, Phase, RecordSummary, RunEnd,
};
use adaptigrip_hw_stm32::qemu::{
    image_name, EmulatedGripper, QemuError, CHECKOUT_HIL_FIRMWARE_DIR, DESIGNED_IMAGE,
};
use adaptigrip_hw_stm32::runner::download_trace;
use adaptigrip_plants::{Conditions, ObjectSpec, ReferenceSpec, Scenario};
use adaptigrip_sim::{
    bench_report, metrics_settings, simulated_plant, BenchReport, CombinationSpec, SimError,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The firmware's tick, in s: the plant's step.
const TICK_S: f64 = 0.001;

/// How long the host waits for the firmware's answer to a sample, in wall time.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// Ticks the host keeps the loop going after the device reports its run done (the fingers
/// come to rest; the record is complete).
const AFTER_RUN_TICKS: u32 = 100;

/// The longest approach before contact a hardware-in-the-loop plan allows, in s.
const APPROACH_TIMEOUT_S: f32 = 30.0;

/// Why a run in the loop gave no result.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HilError {
    /// The reference cannot run on the device.
    #[error(transparent)]
    Deploy(#[from] DeployError),
    /// No `hil` image of the combination.
    #[error("no hardware-in-the-loop image of {combo}: looked at {} (`make firmware` in an adaptigrip checkout builds the built-in one, adaptigrip-firmware-designed, which runs every built-in combination the device carries; run from the checkout's root, or set ADAPTIGRIP_HIL_FIRMWARE_DIR to the folder of the `hil` images)", looked.display())]
    NoImage {
        /// The combination.
        combo: String,
        /// Where it looked.
        looked: PathBuf,
    },
    /// The image could not be booted.
    #[error(transparent)]
    Emulation(#[from] QemuError),
    /// The object or the conditions are out of range.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The protocol link failed.
    #[error("the firmware's protocol link: {0}")]
    Link(#[from] GripperError),
    /// The plant link failed.
    #[error("the firmware's plant link (USART2): {0}")]
    PlantLink(std::io::Error),
    /// The plant refused a step.
    #[error("{object}: the plant: {error}")]
    Plant {
        /// The object.
        object: String,
        /// What the plant said.
        error: PlantError,
    },
    /// The firmware did not answer a sample.
    #[error("the firmware did not answer the sample of tick {tick} within {ANSWER_TIMEOUT:?}: is the image a `hil` build?")]
    NoAnswer {
        /// The tick.
        tick: u32,
    },
    /// The device did not run its plan to the end.
    #[error("{object} with {combo}: {why}")]
    Failed {
        /// The object.
        object: String,
        /// The image's combination.
        combo: String,
        /// How the run ended.
        why: String,
    },
}

/// One onboard run of an image on a plant, in the loop.
#[derive(Debug, Clone)]
pub struct HilRun {
    /// What the firmware said about itself at the handshake.
    pub device: DeviceInfo,
    /// The device's summary of its run.
    pub record: RecordSummary,
    /// The device's record of the run, one row per recorded step.
    pub records: Vec<StepRecord>,
    /// The benchmark's metrics of the record (under the conditions' noise floor).
    pub metrics: TrackingMetrics,
    /// Ticks the firmware ran.
    pub ticks: u32,
    /// Wall time of the run, boot included, in s.
    pub wall_s: f64,
}

/// The motor's no-load speed at full duty, in mm/s: the firmware's feed-forward, so that a
/// duty of `v / speed` asks the plant's actuator for `v`.
fn motor_speed_mm_s() -> f64 {
    1.0 / FirmwareSettings::default().duty_per_mm_s as f64
}

/// Runs the `hil` image `image` onboard on `object` under `conditions`, tracking
/// `reference` after the conditions' approach, for the conditions' duration: the parts of
/// `design` (the built-in image), or the image's own (`None`).
pub fn run_hil(
    image: &Path,
    object: &ObjectSpec,
    conditions: &Conditions,
    reference: &ReferenceSpec,
    design: Option<PartsDesign>,
) -> Result<HilRun, HilError> {
    check_period(conditions)?;
    let started = Instant::now();
    let plan = OnboardPlan {
        reference: device_reference(reference)?.into(),
        approach_velocity_mm_s: conditions.approach_velocity_mm_s as f32,
        contact_force_n: conditions.contact_force_n as f32,
        approach_timeout_s: APPROACH_TIMEOUT_S,
        duration_s: conditions.duration_s as f32,
    };
    let mut plant = simulated_plant(
        object,
        &Conditions {
            period_s: TICK_S,
            ..*conditions
        },
    )?;
    let (_qemu, protocol, mut plant_link) = EmulatedGripper::boot_hil(image)?;
    let driver = DriverSettings {
        config: Config {
            mode: Mode::Onboard,
            watchdog_ms: Config::MAX_WATCHDOG_MS,
            ..Config::default()
        },
        period_s: 0.01,
        link_timeout_s: 5.0,
        design,
        ..DriverSettings::default()
    };
    let mut gripper = Stm32Gripper::connect(protocol, driver)?;
    let combo = gripper.device().combo.clone();
    let failed = |why: String| HilError::Failed {
        object: object.name.clone(),
        combo: combo.clone(),
        why,
    };
    // The device takes the plan before its first tick: it runs none without a sample.
    gripper
        .start_onboard(plan)
        .map_err(|e| failed(e.to_string()))?;
    let plant_error = |error| HilError::Plant {
        object: object.name.clone(),
        error,
    };
    let bound_ticks = ((APPROACH_TIMEOUT_S + plan.duration_s) * 1000.0) as u32 + 2000;
    let mut decoder = FrameDecoder::<HilActuation>::new();
    let mut done_at: Option<u32> = None;
    let mut tick = 0u32;
    while tick < bound_ticks {
        tick += 1;
        let sample = plant.read().map_err(plant_error)?;
        let message = HilSample {
            tick,
            force_n: sample.force_n as f32,
            tangential_force_n: sample.tangential_force_n as f32,
            position_mm: sample.position_mm as f32,
        };
        let duty = exchange(&mut plant_link, &mut decoder, &message)?;
        plant
            .actuate(duty as f64 * motor_speed_mm_s())
            .map_err(plant_error)?;
        if tick.is_multiple_of(10) {
            // The telemetry of this tick follows its duty on the protocol link: waiting for
            // it keeps the host's view in lockstep too, so the run ends at the same tick
            // every time.
            let now_us = u64::from(tick) * 1000;
            let waited = Instant::now();
            while gripper.latest().is_none_or(|t| t.time_us < now_us)
                && waited.elapsed() < ANSWER_TIMEOUT
            {
                gripper.poll(Duration::from_millis(1))?;
            }
            if done_at.is_none() && gripper.latest().is_some_and(|t| t.phase == Phase::Done) {
                done_at = Some(tick);
            }
        }
        if done_at.is_some_and(|at| tick >= at + AFTER_RUN_TICKS) {
            break;
        }
    }
    let record = gripper.record_summary()?;
    if record.end != RunEnd::Completed {
        return Err(failed(record.end.to_string()));
    }
    let period_s = record.control_period_us as f64 * 1e-6;
    let records = download_trace(&mut gripper, &record, period_s)?;
    if records.len() != record.entries as usize {
        return Err(failed(format!(
            "{} of the record's {} steps arrived",
            records.len(),
            record.entries
        )));
    }
    let trace_period_s = period_s * record.stride.max(1) as f64;
    let metrics = evaluate(
        &records,
        trace_period_s,
        &metrics_settings(reference, conditions),
    );
    let device = gripper.device().clone();
    // The run is over: a stop changes nothing, and QEMU goes with `_qemu`.
    Ok(HilRun {
        device,
        record,
        records,
        metrics,
        ticks: tick,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Sends `sample` and waits for the firmware's answer to its tick: the duty it set.
fn exchange<L: ByteLink>(
    link: &mut L,
    decoder: &mut FrameDecoder<HilActuation>,
    sample: &HilSample,
) -> Result<f32, HilError> {
    let mut frame = [0u8; MAX_FRAME];
    let n = encode(sample, &mut frame).map_err(|_| {
        HilError::PlantLink(std::io::Error::other("a sample does not fit in a frame"))
    })?;
    link.send(&frame[..n]).map_err(HilError::PlantLink)?;
    let start = Instant::now();
    let mut buf = [0u8; 64];
    while start.elapsed() < ANSWER_TIMEOUT {
        let got = link
            .recv(&mut buf, Duration::from_millis(50))
            .map_err(HilError::PlantLink)?;
        for &b in &buf[..got] {
            if let Some(Ok(answer)) = decoder.push(b) {
                if answer.tick == sample.tick {
                    return Ok(answer.duty);
                }
            }
        }
    }
    Err(HilError::NoAnswer { tick: sample.tick })
}

/// The `hil` image of each combination, by name, found as [`find_hil_firmware`] finds it.
pub fn hil_images(combos: &[&str]) -> Result<Vec<(String, PathBuf)>, HilError> {
    combos
        .iter()
        .map(|c| find_hil_firmware(c).map(|p| (c.to_string(), p)))
        .collect()
}

/// The `hil` image of `combo`: [`DESIGNED_IMAGE`] for a built-in combination (its name
/// parses), else `adaptigrip-firmware-<combo>` ([`image_name`]), in
/// `$ADAPTIGRIP_HIL_FIRMWARE_DIR`, else in the checkout's `make firmware` build,
/// [`CHECKOUT_HIL_FIRMWARE_DIR`] relative to the current directory (run from the checkout's
/// root).
pub fn find_hil_firmware(combo: &str) -> Result<PathBuf, HilError> {
    let dir = std::env::var_os("ADAPTIGRIP_HIL_FIRMWARE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(CHECKOUT_HIL_FIRMWARE_DIR));
    let image = match combo.parse::<CombinationSpec>() {
        Ok(_) => DESIGNED_IMAGE.to_string(),
        Err(_) => image_name(combo),
    };
    let path = dir.join(image);
    if path.is_file() {
        Ok(path)
    } else {
        Err(HilError::NoImage {
            combo: combo.to_string(),
            looked: path,
        })
    }
}

/// Refuses conditions whose control period is not the firmware's own (its images run their
/// parts every 10 ticks of its 1 kHz loop): a run in the loop cannot honour another, and a
/// report that named one would not be the run's.
fn check_period(conditions: &Conditions) -> Result<(), HilError> {
    let device_s = FirmwareSettings::default().control_period_s();
    if (conditions.period_s - device_s).abs() > 1e-9 * device_s {
        return Err(HilError::Deploy(DeployError::Invalid(format!(
            "the scenario's `period_s` = {} s: the firmware's control period is {device_s} s, which a run in the loop keeps; set `period_s = {device_s}` or leave it out",
            conditions.period_s
        ))));
    }
    Ok(())
}

/// Every object of `scenario` with every combination and its image, `seeds` plant seeds
/// each (seed `s` is `conditions.seed + s`, as in the simulated bench), run in the loop one
/// after the other; `on_run` sees each run as it ends. A built-in combination is sent as its
/// design for the scenario's conditions ([`device_design`]: `pi:lag` designed for their lag,
/// the Kalman filter for their noise); another must be what its image runs. The report is
/// the simulated bench's ([`bench_report`]), so its table is `bench`'s.
pub fn bench_hil(
    scenario: &Scenario,
    images: &[(String, PathBuf)],
    seeds: u64,
    on_run: &dyn Fn(&ObjectSpec, &str, &HilRun),
) -> Result<BenchReport, HilError> {
    check_period(&scenario.conditions)?;
    let seeds = seeds.max(1);
    let designs = images
        .iter()
        .map(|(combo, _)| match combo.parse::<CombinationSpec>() {
            Ok(spec) => device_design(&spec, &scenario.conditions, Mode::Onboard).map(Some),
            Err(_) => Ok(None),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut metrics = Vec::new();
    for object in &scenario.objects {
        for ((combo, image), design) in images.iter().zip(&designs) {
            for s in 0..seeds {
                let conditions = Conditions {
                    seed: scenario.conditions.seed.wrapping_add(s),
                    ..scenario.conditions
                };
                let run = run_hil(image, object, &conditions, &scenario.reference, *design)?;
                if design.is_none() && run.device.combo != *combo {
                    return Err(HilError::Failed {
                        object: object.name.clone(),
                        combo: combo.clone(),
                        why: format!("the image runs {}", run.device.combo),
                    });
                }
                on_run(object, combo, &run);
                metrics.push(run.metrics);
            }
        }
    }
    let names: Vec<&str> = images.iter().map(|(c, _)| c.as_str()).collect();
    Ok(bench_report(scenario, &names, seeds, &metrics))
}
