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
use adaptigrip_plants::{Conditions, ObjectSpec, ReferenceSpec, Scenario, VelocityLoopModel};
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

/// One run of an image on a plant, in the loop.
#[derive(Debug, Clone)]
pub struct HilRun {
    /// Who ran the force loop.
    pub mode: Mode,
    /// What the firmware said about itself at the handshake.
    pub device: DeviceInfo,
    /// Onboard: the device's summary of its run.
    pub record: Option<RecordSummary>,
    /// The run's trace, one row per recorded step: onboard, the device's record; in host
    /// and split mode, the host's loop.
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
    FirmwareSettings::default().velocity_loop.motor_speed_mm_s() as f64
}

/// The plant's conditions in the loop: `conditions` stepped at the tick, with the motor
/// alone as its actuator (the firmware closes the velocity loop, whatever loop the
/// conditions name: a simulated bench of them with `velocity_loop = "firmware"` runs this
/// same loop) and no period jitter (the device's tick is its own clock; the jitter of a
/// host's period is what a simulated bench models for host mode, and a run in lockstep has
/// none).
fn plant_conditions(conditions: &Conditions) -> Conditions {
    Conditions {
        period_s: TICK_S,
        velocity_loop: VelocityLoopModel::FirstOrder,
        period_jitter_s: 0.0,
        ..*conditions
    }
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
    let mut plant = simulated_plant(object, &plant_conditions(conditions))?;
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
    let bound_ticks = ((APPROACH_TIMEOUT_S + plan.duration_s) * 1000.0) as u32 + 2000;
    let mut decoder = FrameDecoder::<HilActuation>::new();
    let mut done_at: Option<u32> = None;
    let mut tick = 0u32;
    while tick < bound_ticks {
        tick += 1;
        step_tick(
            &mut plant,
            &mut plant_link,
            &mut decoder,
            tick,
            &object.name,
        )?;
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
        mode: Mode::Onboard,
        device,
        record: Some(record),
        records,
        metrics,
        ticks: tick,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// One tick of the plant in the loop: its sample for tick `tick` out, the duty the firmware
/// set back, applied for the tick.
fn step_tick<L: ByteLink>(
    plant: &mut adaptigrip_plants::SimulatedPlant,
    plant_link: &mut L,
    decoder: &mut FrameDecoder<HilActuation>,
    tick: u32,
    object: &str,
) -> Result<(), HilError> {
    let plant_error = |error| HilError::Plant {
        object: object.to_string(),
        error,
    };
    let sample = plant.read().map_err(plant_error)?;
    let message = HilSample {
        tick,
        force_n: sample.force_n as f32,
        tangential_force_n: sample.tangential_force_n as f32,
        position_mm: sample.position_mm as f32,
    };
    let duty = exchange(plant_link, decoder, &message)?;
    plant
        .actuate(duty as f64 * motor_speed_mm_s())
        .map_err(plant_error)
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

/// How a bench in the loop runs ([`bench_hil`]).
#[derive(Clone, Copy)]
pub struct HilBenchSettings<'a> {
    /// Plant seeds per object and combination.
    pub seeds: u64,
    /// QEMUs at once.
    pub jobs: usize,
    /// Who runs the force loop: onboard the device (the image's parts, or a built-in
    /// combination's design), or the host (host mode; split: the host's estimator, the
    /// device's controller).
    pub mode: Mode,
    /// Host and split mode: the host's combination of a name, as the simulated bench builds
    /// it (the error says why a name has none).
    pub combination: &'a (dyn Fn(&str) -> Result<adaptigrip_sim::Combination, String> + Sync),
}

/// Every object of `scenario` with every combination and its image, `seeds` plant seeds
/// each (seed `s` is `conditions.seed + s`, as in the simulated bench), run in the loop in
/// the settings' mode on `jobs` QEMUs at once (at least one); `on_run` sees each run as it
/// ends, from the thread that ran it. Each run is in lockstep with its own plant, so the report is the same for
/// any `jobs`. A built-in combination is sent as its
/// design for the scenario's conditions ([`device_design`]: `pi:lag` designed for their lag,
/// the Kalman filter for their noise); another must be what its image runs. The report is
/// the simulated bench's ([`bench_report`]), so its table is `bench`'s; its conditions name
/// the firmware's velocity loop, the one that ran (`bench` under the same conditions with
/// `velocity_loop = "firmware"`, the default, predicts it).
pub fn bench_hil(
    scenario: &Scenario,
    images: &[(String, PathBuf)],
    settings: &HilBenchSettings,
    on_run: &(dyn Fn(&ObjectSpec, &str, &HilRun) + Sync),
) -> Result<BenchReport, HilError> {
    check_period(&scenario.conditions)?;
    let HilBenchSettings {
        seeds,
        jobs,
        mode,
        combination,
    } = *settings;
    let seeds = seeds.max(1);
    let designs = images
        .iter()
        .map(|(combo, _)| match combo.parse::<CombinationSpec>() {
            Ok(spec) if mode == Mode::Onboard => {
                device_design(&spec, &scenario.conditions, Mode::Onboard).map(Some)
            }
            _ => Ok(None),
        })
        .collect::<Result<Vec<_>, _>>()?;
    // Host and split mode run the host's loop: the built-in combination by name.
    let combinations = images
        .iter()
        .map(|(combo, _)| match mode {
            Mode::Onboard => Ok(None),
            _ => combination(combo)
                .map(Some)
                .map_err(|e| HilError::Deploy(DeployError::Invalid(e))),
        })
        .collect::<Result<Vec<_>, _>>()?;
    // The runs in the report's order: object, then combination, then seed.
    let mut runs = Vec::new();
    for object in &scenario.objects {
        for (index, _) in images.iter().enumerate() {
            for s in 0..seeds {
                runs.push((object, index, s));
            }
        }
    }
    let run_one = |&(object, index, s): &(&ObjectSpec, usize, u64)| {
        let (combo, image) = &images[index];
        let design = designs[index];
        let conditions = Conditions {
            seed: scenario.conditions.seed.wrapping_add(s),
            ..scenario.conditions
        };
        let run = match &combinations[index] {
            Some(combination) => run_hil_in_mode(
                image,
                object,
                &conditions,
                &scenario.reference,
                combination,
                mode,
            )?,
            None => run_hil(image, object, &conditions, &scenario.reference, design)?,
        };
        if mode == Mode::Onboard && design.is_none() && run.device.combo != *combo {
            return Err(HilError::Failed {
                object: object.name.clone(),
                combo: combo.clone(),
                why: format!("the image runs {}", run.device.combo),
            });
        }
        on_run(object, combo, &run);
        Ok(run.metrics)
    };
    let results = in_parallel(&runs, jobs, &run_one);
    let metrics = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let names: Vec<&str> = images.iter().map(|(c, _)| c.as_str()).collect();
    // The report's conditions are the ones that ran: the firmware closed the velocity loop,
    // whatever the scenario named (a simulated bench of them is `bench`'s prediction).
    let ran = Scenario {
        conditions: Conditions {
            velocity_loop: VelocityLoopModel::Firmware,
            ..scenario.conditions
        },
        ..scenario.clone()
    };
    Ok(bench_report(&ran, &names, seeds, &metrics))
}

/// `work` on every item, on up to `jobs` threads, the results in the items' order. After an
/// error no new item starts (the ones running end) and the results stop at the first item
/// not started, so the first error in order is the one a caller collecting them reports.
fn in_parallel<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    work: &(dyn Fn(&T) -> Result<R, HilError> + Sync),
) -> Vec<Result<R, HilError>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<Result<R, HilError>>>> =
        items.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, items.len().max(1)) {
            scope.spawn(|| loop {
                if failed.load(Ordering::SeqCst) {
                    break;
                }
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(item) = items.get(i) else { break };
                let result = work(item);
                if result.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                *slots[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(result);
            });
        }
    });
    let mut results = Vec::with_capacity(items.len());
    for slot in slots {
        match slot.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(result) => results.push(result),
            // Not started after an error: the error stands for the run.
            None => break,
        }
    }
    results
}

/// The protocol link of a firmware in the loop for host and split mode, where the host's
/// loop reads the device's telemetry and sends a command every control period: the link
/// steps the plant whenever the host waits for the device.
///
/// Lockstep, as onboard: once the device has answered the host's `Configure` (the session is
/// set up), a `recv` that has nothing to hand over runs the plant's ticks (sample out, duty
/// back) up to the next control period's tick, reads the device's messages up to that tick's
/// telemetry record and hands over exactly those bytes, so the host sees each period's
/// sample at the same tick in every run. A command the host sends (`Velocity`, `Split`) is
/// followed by a `Ping`, and the link waits for its `Pong` before anything else runs: the
/// device handles messages in order, so the `Pong` confirms the command was taken before
/// the next sample; without it, the next tick could run before the command's bytes were in.
struct LockstepLink {
    protocol: std::net::TcpStream,
    plant_link: std::net::TcpStream,
    plant: adaptigrip_plants::SimulatedPlant,
    object: String,
    duties: FrameDecoder<HilActuation>,
    /// What the device sent, decoded as it passes (for `Configured`, telemetry, `Pong`).
    from_device: FrameDecoder<adaptigrip_hw_stm32::protocol::DeviceMessage>,
    /// What the host sends, decoded as it passes (for its commands).
    from_host: FrameDecoder<adaptigrip_hw_stm32::protocol::HostMessage>,
    /// Device bytes for the host: up to the end of the message the link waited for.
    ready: std::collections::VecDeque<u8>,
    /// Device bytes read past that message, for the next round.
    ahead: std::collections::VecDeque<u8>,
    configured: bool,
    tick: u32,
    /// The ticks run, for the caller (the link goes into the host's run).
    ticks_run: std::sync::Arc<std::sync::atomic::AtomicU32>,
    bound_ticks: u32,
    nonce: u32,
    /// Why the plant stopped, when it did (the link then reads as closed).
    failure: Option<HilError>,
}

/// What the link waits for on the protocol link.
enum Awaited {
    /// The telemetry record of the tick, by its device time in µs.
    Telemetry(u64),
    /// The `Pong` of a nonce.
    Pong(u32),
}

impl LockstepLink {
    /// Reads the protocol link into `ready` up to the end of the awaited message (the bytes
    /// after it go to `ahead`).
    fn read_until(&mut self, awaited: Awaited) -> std::io::Result<()> {
        use adaptigrip_hw_stm32::protocol::DeviceMessage;
        let started = Instant::now();
        let mut buf = [0u8; 256];
        loop {
            while let Some(byte) = self.ahead.pop_front() {
                self.ready.push_back(byte);
                let found = match self.from_device.push(byte) {
                    Some(Ok(DeviceMessage::Configured { .. })) => {
                        self.configured = true;
                        false
                    }
                    Some(Ok(DeviceMessage::Telemetry(t))) => {
                        matches!(awaited, Awaited::Telemetry(at) if t.time_us >= at)
                    }
                    Some(Ok(DeviceMessage::Pong { nonce })) => {
                        matches!(awaited, Awaited::Pong(n) if n == nonce)
                    }
                    _ => false,
                };
                if found {
                    return Ok(());
                }
            }
            if started.elapsed() > ANSWER_TIMEOUT {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "the firmware sent no telemetry record of the tick (or no answer to a ping)",
                ));
            }
            let n = self.protocol.recv(&mut buf, Duration::from_millis(50))?;
            self.ahead.extend(&buf[..n]);
        }
    }

    /// Runs the plant's ticks up to the next control period's tick, then reads the device's
    /// messages up to its telemetry record.
    fn next_period(&mut self) -> std::io::Result<()> {
        let every = FirmwareSettings::default().control_every_ticks.max(1) as u32;
        loop {
            if self.tick >= self.bound_ticks {
                return Err(self.fail(HilError::Failed {
                    object: self.object.clone(),
                    combo: "the host's loop".into(),
                    why: format!("still running after {} ticks", self.bound_ticks),
                }));
            }
            self.tick += 1;
            self.ticks_run
                .store(self.tick, std::sync::atomic::Ordering::Relaxed);
            let (tick, object) = (self.tick, self.object.as_str());
            if let Err(e) = step_tick(
                &mut self.plant,
                &mut self.plant_link,
                &mut self.duties,
                tick,
                object,
            ) {
                return Err(self.fail(e));
            }
            if self.tick.is_multiple_of(every) {
                return self.read_until(Awaited::Telemetry(u64::from(self.tick) * 1000));
            }
        }
    }

    fn fail(&mut self, error: HilError) -> std::io::Error {
        let e = std::io::Error::other(error.to_string());
        self.failure = Some(error);
        e
    }
}

impl ByteLink for LockstepLink {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use adaptigrip_hw_stm32::protocol::HostMessage;
        self.protocol.send(bytes)?;
        // Every byte goes through the decoder (no short cut: a frame after a command in the
        // same write must be decoded whole too).
        let mut commanded = false;
        for &b in bytes {
            commanded |= matches!(
                self.from_host.push(b),
                Some(Ok(HostMessage::Velocity { .. } | HostMessage::Split { .. }))
            );
        }
        if commanded && self.configured {
            self.nonce = self.nonce.wrapping_add(1);
            let mut frame = [0u8; MAX_FRAME];
            let n = encode(&HostMessage::Ping { nonce: self.nonce }, &mut frame)
                .map_err(|_| std::io::Error::other("a ping does not fit in a frame"))?;
            self.protocol.send(&frame[..n])?;
            self.read_until(Awaited::Pong(self.nonce))?;
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        if self.ready.is_empty() {
            if self.failure.is_some() {
                return Err(std::io::Error::other("the plant stopped"));
            }
            if self.configured {
                self.next_period()?;
            } else {
                // The handshake: the device answers without ticks.
                let n = self.protocol.recv(buf, timeout)?;
                self.ahead.extend(&buf[..n]);
                self.read_pending_without_waiting();
            }
        }
        let n = buf.len().min(self.ready.len());
        for (slot, byte) in buf.iter_mut().zip(self.ready.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }
}

impl LockstepLink {
    /// Before the session is set up: hands over what was read (watching for `Configured`).
    fn read_pending_without_waiting(&mut self) {
        use adaptigrip_hw_stm32::protocol::DeviceMessage;
        while let Some(byte) = self.ahead.pop_front() {
            self.ready.push_back(byte);
            if let Some(Ok(DeviceMessage::Configured { .. })) = self.from_device.push(byte) {
                self.configured = true;
                // What follows waits for the first period.
                return;
            }
        }
    }
}

/// Runs `combination` in `mode` (host or split) on the `hil` image `image` on `object`
/// under `conditions`, tracking `reference` after the conditions' approach: the host's loop
/// ([`crate::run_on_gripper`]) over a protocol link that steps the plant in lockstep (one
/// control period of ticks per sample the host reads, every command confirmed before the
/// next tick). The same seed gives the same run. Onboard mode is [`run_hil`].
pub fn run_hil_in_mode(
    image: &Path,
    object: &ObjectSpec,
    conditions: &Conditions,
    reference: &ReferenceSpec,
    combination: &adaptigrip_sim::Combination,
    mode: Mode,
) -> Result<HilRun, HilError> {
    check_period(conditions)?;
    if mode == Mode::Onboard {
        let design = match combination.spec() {
            Some(spec) => Some(device_design(spec, conditions, Mode::Onboard)?),
            None => None,
        };
        return run_hil(image, object, conditions, reference, design);
    }
    let started = Instant::now();
    let plant = simulated_plant(object, &plant_conditions(conditions))?;
    let (_qemu, protocol, plant_link) = EmulatedGripper::boot_hil(image)?;
    let ticks = std::sync::Arc::new(std::sync::atomic::AtomicU32::new(0));
    let link = LockstepLink {
        protocol,
        plant_link,
        plant,
        object: object.name.clone(),
        duties: FrameDecoder::new(),
        from_device: FrameDecoder::new(),
        from_host: FrameDecoder::new(),
        ready: Default::default(),
        ahead: Default::default(),
        configured: false,
        tick: 0,
        ticks_run: ticks.clone(),
        bound_ticks: ((APPROACH_TIMEOUT_S as f64 + conditions.duration_s) * 1000.0) as u32 + 2000,
        nonce: 0,
        failure: None,
    };
    let settings = adaptigrip_hw_stm32::runner::RunSettings {
        period_s: FirmwareSettings::default().control_period_s(),
        duration_s: conditions.duration_s,
        approach: adaptigrip_core::ApproachSettings {
            velocity_mm_s: conditions.approach_velocity_mm_s,
            contact_force_n: conditions.contact_force_n,
            timeout_s: APPROACH_TIMEOUT_S as f64,
        },
        config: Config {
            mode,
            watchdog_ms: Config::MAX_WATCHDOG_MS,
            ..Config::default()
        },
        link_timeout_s: 5.0,
        ..Default::default()
    };
    let failed = |why: String| HilError::Failed {
        object: object.name.clone(),
        combo: combination.name().to_string(),
        why,
    };
    let report = crate::run_on_gripper(link, combination, mode, reference, conditions, &settings)
        .map_err(|e| failed(e.to_string()))?;
    let records = report.trace.records.clone();
    let metrics = evaluate(
        &records,
        settings.period_s,
        &metrics_settings(reference, conditions),
    );
    Ok(HilRun {
        mode,
        device: report.device.clone(),
        record: None,
        records,
        metrics,
        ticks: ticks.load(std::sync::atomic::Ordering::Relaxed),
        wall_s: started.elapsed().as_secs_f64(),
    })
}
