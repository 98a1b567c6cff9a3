//! The firmware's logic, independent of the chip: the 1 kHz loop, the motor's velocity loop,
//! the watchdog, the force limit, the three modes and the protocol session. The board glue
//! (`firmware/` for the STM32F405) only moves bytes between the UART and [`Firmware::receive`]
//! / [`Firmware::pop_tx`] and calls [`Firmware::tick`] from its 1 kHz timer; everything that
//! decides what the motor does is here, tested on the host.
//!
//! `Firmware<B, E, C>` is generic over the board and over the combination it runs: any
//! `no_std` [`StiffnessEstimator`] and [`Controller`], the built-in ones or a user's. Its
//! control step is `adaptigrip_core::ClosedLoop`'s step API, the same code a simulated or
//! host-mode run executes:
//!
//! - **host** mode: the host runs the combination and sends a velocity command every period;
//!   the device only closes the velocity loop and supervises.
//! - **split** mode: the host sends F_d and k̂ every period; every control period the device
//!   runs [`ClosedLoop::control`] (its controller) on the newest sample.
//! - **onboard** mode: after [`HostMessage::Start`] the device runs
//!   [`ClosedLoop::approach_step`] until contact, then [`ClosedLoop::tracking_step`]
//!   (estimator and controller) every control period for the plan's duration, and holds
//!   ([`Phase::Done`]). No host is needed after the start: the device's own supervision (the
//!   force limit, sensor sanity, the plan's duration) ends the run, and a `Hello` (a host
//!   reconnecting) keeps it. Every tracking step goes into a RAM record
//!   ([`RECORD_CAPACITY`] steps, evenly decimated for a longer run) that the host reads with
//!   [`HostMessage::RecordSummary`] and [`HostMessage::RecordSteps`], live or afterwards.
//!
//! In every mode the velocity loop runs every tick (1 kHz) and the supervision comes first,
//! overriding whatever a controller asks:
//!
//! - **sessions**: each `Hello` opens a session whose identifier the device chooses; a
//!   command of another session, or not newer than the session's newest, is refused and
//!   stops the motor. A `Hello` ends every motion but an onboard run, the force limit's
//!   back-off included; a session opened during an onboard run may stop it, and must
//!   configure before it commands anything else.
//! - **the watchdog**: no valid command for `watchdog_ms`, at most
//!   [`Config::MAX_WATCHDOG_MS`]: the motor stops, whatever the host drove (in onboard mode
//!   only a host's `Open` or `Velocity` is the host's; the run and its back-off are the
//!   device's own).
//! - **the force limit is a bound**: the device brakes when the force plus what a stop from
//!   the current velocity can still add on the stiffest contact it can meet
//!   ([`FirmwareSettings::stopping_force_n`]) would pass the limit, then backs off; and it
//!   caps the closing velocity so that such a stop fits under the limit even when the finger
//!   meets that contact in free space ([`FirmwareSettings::safe_closing_mm_s`]).
//! - **the NaN policy**: a non-finite sensor reading stops the motor, and nothing drives it
//!   toward the object (no command, no back-off) until the readings are finite again. A
//!   closing finger is still braked to rest on the encoder when only the force (or the
//!   tangential force) reading is bad, so a failing force sensor cannot push it past the
//!   limit; with the encoder bad too, nothing measures the motion, and the motor gets no
//!   duty at all.

use crate::frame::{encode, FrameDecoder, MAX_FRAME};
use crate::protocol::{
    status, CombinationName, Config, DesignParameter, DesignProblem, DeviceMessage,
    EstimatorDesign, FaultKind, HostMessage, Mode, OnboardPlan, OnboardReference, PartsDesign,
    Phase, RecordSummary, RecordedStep, RunEnd, StepEntry, Telemetry, PROTOCOL_VERSION,
};
use adaptigrip_core::velocity_loop::{VelocityLoop, VelocityLoopSettings};
use adaptigrip_core::{
    Approach, ApproachSettings, ClosedLoop, Controller, Estimate, LoopError, LoopSettings, Plant,
    PlantError, Reference, Sample, Step, StepRecord, StiffnessEstimator, Trapezoid,
};

/// One reading of the board's sensors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorReading {
    /// Normal force, in N.
    pub force_n: f32,
    /// Tangential force, in N.
    pub tangential_force_n: f32,
    /// Finger position from the encoder, in mm (positive closed).
    pub position_mm: f32,
}

/// The board's sensors and motor driver, in physical units; a port implements it over its
/// ADC / encoder timer / PWM (see the crate's porting notes).
pub trait Board {
    /// Reads force sensor and encoder, converted to physical units.
    fn read_sensors(&mut self) -> SensorReading;
    /// Sets the motor drive, a duty cycle in [-1, 1] (positive closes).
    fn set_motor_duty(&mut self, duty: f32);
    /// A free-running cycle counter (wrapping), to measure the control step's cost; `None`
    /// (the default) where the board has none.
    fn cycles(&mut self) -> Option<u32> {
        None
    }
    /// The frequency of [`cycles`](Self::cycles), in Hz (0 without a counter).
    fn cycle_hz(&self) -> u32 {
        0
    }
}

/// Settings of the firmware loop (compiled in; the host changes only [`Config`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirmwareSettings {
    /// Loop rate, in Hz.
    pub tick_hz: f32,
    /// The control period in ticks: split and onboard mode run the combination every this
    /// many ticks (10 at 1 kHz: the 10 ms its parts are built for).
    pub control_every_ticks: u16,
    /// The velocity loop of every tick (the code the simulated plant runs too, so a bench
    /// closes the loop the device closes).
    pub velocity_loop: VelocityLoopSettings,
    /// Opening speed while the force is above the limit, in mm/s.
    pub backoff_mm_s: f32,
    /// Fraction of `max_force_n` below which a force-limit event ends.
    pub force_release_fraction: f32,
    /// The board's own force limit, in N: a `Configure` may set `max_force_n` below it,
    /// never above (refused with `BadConfig`); the hardware's rating, not the host's.
    pub hard_max_force_n: f32,
    /// Braking after a stop of a closing finger: the duty opposing its motion, per (mm/s of
    /// velocity x `velocity_loop.duty_per_mm_s`), until it is at rest (below `rest_mm_s`) or opens. An
    /// opening finger stops on the motor's own braking, with no duty.
    pub brake_gain: f32,
    /// Speed below which the finger counts as at rest, in mm/s.
    pub rest_mm_s: f32,
    /// The stiffest contact the finger can meet, in N/mm: the fingertip pad in series with
    /// a rigid object (nothing in series with the pad is stiffer than the pad itself).
    pub stiffest_contact_n_per_mm: f32,
    /// From a sensor reading to the brake acting on the motor, in s: the tick the reading
    /// waits for, and the velocity estimate's lag.
    pub stop_latency_s: f32,
    /// The least deceleration a full brake gives from any speed up to the motor's, in
    /// mm/s^2 (a board constant: measure it on the gripper with a full-duty stop).
    pub brake_decel_mm_s2: f32,
    /// Force kept free under the limit for sensor noise, in N.
    pub force_margin_n: f32,
    /// Share of the force limit a closing finger may still see before it must brake when it
    /// meets the stiffest contact at its highest allowed velocity (the first contact has to
    /// be sensed before the brake starts).
    pub contact_headroom_fraction: f32,
}

impl Default for FirmwareSettings {
    /// A 1 kHz loop with a 10 ms control period, for a motor of 125 mm/s no-load speed and
    /// a gripper rated for 20 N.
    fn default() -> Self {
        Self {
            tick_hz: 1000.0,
            control_every_ticks: 10,
            velocity_loop: VelocityLoopSettings::default(),
            backoff_mm_s: 5.0,
            force_release_fraction: 0.9,
            hard_max_force_n: 20.0,
            brake_gain: 5.0,
            rest_mm_s: 0.5,
            stiffest_contact_n_per_mm: 8.0,
            stop_latency_s: 0.002,
            brake_decel_mm_s2: 20_000.0,
            force_margin_n: 0.05,
            contact_headroom_fraction: 0.2,
        }
    }
}

impl FirmwareSettings {
    /// The control period, in s.
    pub fn control_period_s(&self) -> f64 {
        self.control_every_ticks as f64 / self.tick_hz as f64
    }

    /// How far the finger travels from `closing_mm_s` (positive closes) before a full brake
    /// holds it, in mm: the latency at that speed, then the deceleration.
    ///
    /// ```
    /// use adaptigrip_hw_stm32::firmware::FirmwareSettings;
    /// let s = FirmwareSettings::default();
    /// // 100 mm/s: 0.2 mm of latency, 0.25 mm of braking.
    /// assert!((s.stopping_distance_mm(100.0) - 0.45).abs() < 1e-6);
    /// assert_eq!(s.stopping_distance_mm(-10.0), 0.0);
    /// ```
    pub fn stopping_distance_mm(&self, closing_mm_s: f32) -> f32 {
        let v = closing_mm_s.max(0.0);
        v * self.stop_latency_s + v * v / (2.0 * self.brake_decel_mm_s2)
    }

    /// The force a stop from `closing_mm_s` can still add on the stiffest contact, with the
    /// noise margin, in N: the device brakes once the force plus this reaches the limit.
    pub fn stopping_force_n(&self, closing_mm_s: f32) -> f32 {
        self.stiffest_contact_n_per_mm * self.stopping_distance_mm(closing_mm_s)
            + self.force_margin_n
    }

    /// The fastest closing velocity the device allows under the force limit `max_force_n`,
    /// in mm/s: a stop from it adds at most `1 - contact_headroom_fraction` of the limit on
    /// the stiffest contact, so a finger that meets that contact in free space has sensed it
    /// before the brake must start.
    ///
    /// ```
    /// use adaptigrip_hw_stm32::firmware::FirmwareSettings;
    /// let s = FirmwareSettings::default();
    /// let v = s.safe_closing_mm_s(2.0);
    /// assert!(v > 50.0 && v < 60.0, "{v}");
    /// // A stop from it fits in 80 % of the limit.
    /// assert!((s.stopping_force_n(v) - 0.8 * 2.0).abs() < 1e-3);
    /// ```
    pub fn safe_closing_mm_s(&self, max_force_n: f32) -> f32 {
        let budget_n = (1.0 - self.contact_headroom_fraction) * max_force_n - self.force_margin_n;
        let distance_mm = (budget_n / self.stiffest_contact_n_per_mm).max(0.0);
        // v L + v^2 / (2 a) = d, solved for v >= 0.
        let (l, a) = (self.stop_latency_s, self.brake_decel_mm_s2);
        a * (libm::sqrtf(l * l + 2.0 * distance_mm / a) - l)
    }
}

/// What the motor's duty is for in a tick (see [`Firmware::drive`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Drive {
    /// No duty: the motor is off and the finger holds (or the readings are not finite).
    Off,
    /// A duty opposing the finger's motion, until it is at rest.
    Brake,
    /// The velocity loop on a command, a split or an onboard run's controller.
    Command,
    /// The force limit: braking to a stop, then opening at the back-off speed.
    BackOff,
}

/// The combination a firmware image runs in split and onboard mode, with its name.
///
/// ```
/// use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
/// use adaptigrip_estimators::{Lsm, LsmSettings};
/// use adaptigrip_hw_stm32::firmware::DeviceParts;
/// let parts = DeviceParts {
///     design: None,
///     designer: None,
///     name: "lsm+pi",
///     controller_name: "pi",
///     estimator: Lsm::new(LsmSettings::default()).unwrap(),
///     controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
/// };
/// assert_eq!(parts.name, "lsm+pi");
/// ```
///
/// A designable image (the built-in one) gives a `designer` instead of fixed parts' only
/// description: the host's design then rebuilds them on `Configure`
/// ([`crate::designed`], [`DeviceParts::designed`]).
pub struct DeviceParts<E, C> {
    /// The name reported at the handshake (at most 24 bytes), e.g. `lsm+pi`.
    pub name: &'static str,
    /// The controller's name, reported at the handshake (at most 24 bytes), e.g. `pi`: a
    /// split-mode host checks that it runs the controller it was asked for.
    pub controller_name: &'static str,
    /// The estimator (onboard mode).
    pub estimator: E,
    /// The controller (split and onboard mode).
    pub controller: C,
    /// The design `estimator` and `controller` were built from (`None`: parts of the
    /// image's own, which no design describes).
    pub design: Option<PartsDesign>,
    /// Builds the parts of a design the host sends with `Configure` (`None`: the image's
    /// parts are fixed, and a design is refused).
    pub designer: Option<Designer<E, C>>,
}

/// Parts a new design replaced, with the design they were built from (`None`: nothing was
/// replaced), kept until the rest of the configuration is taken.
type Replaced<E, C> = Option<(E, C, Option<PartsDesign>)>;

/// Builds an estimator and a controller from a design for a control period in s, or names
/// the design's value it refuses.
pub type Designer<E, C> = fn(&PartsDesign, f64) -> Result<(E, C), DesignProblem>;

impl<E, C> DeviceParts<E, C> {
    /// The parts of a designable image: `boot` built by `designer` for `period_s` (what
    /// runs until a host sends a design of its own, and again after each `Configure` that
    /// sends none).
    ///
    /// ```
    /// use adaptigrip_hw_stm32::designed::build;
    /// use adaptigrip_hw_stm32::firmware::DeviceParts;
    /// use adaptigrip_hw_stm32::protocol::{EstimatorDesign, PartsDesign};
    /// let parts = DeviceParts::designed(
    ///     "lsm+pi", "pi", PartsDesign::paper_pi(EstimatorDesign::Lsm),
    ///     |design, period_s| build(design, period_s, None), 0.01,
    /// ).unwrap();
    /// assert!(parts.designer.is_some());
    /// ```
    pub fn designed(
        name: &'static str,
        controller_name: &'static str,
        boot: PartsDesign,
        designer: Designer<E, C>,
        period_s: f64,
    ) -> Result<Self, DesignProblem> {
        let (estimator, controller) = designer(&boot, period_s)?;
        Ok(Self {
            name,
            controller_name,
            estimator,
            controller,
            design: Some(boot),
            designer: Some(designer),
        })
    }
}

/// The plant the device's `ClosedLoop` sees: the newest sensor sample, and the velocity it
/// was last asked for. The loop never blocks on it; the firmware feeds it every period.
#[derive(Clone, Copy, Debug)]
pub struct DevicePlant {
    period_s: f64,
    sample: Sample,
    velocity_mm_s: f64,
}

impl Plant for DevicePlant {
    fn period_s(&self) -> f64 {
        self.period_s
    }
    fn read(&mut self) -> Result<Sample, PlantError> {
        Ok(self.sample)
    }
    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        self.velocity_mm_s = velocity_mm_s;
        Ok(())
    }
    fn stop(&mut self) -> Result<(), PlantError> {
        self.velocity_mm_s = 0.0;
        Ok(())
    }
}

/// A reference the device can compute: the core references the protocol can name (an
/// onboard plan's, and what the host runners track in every mode). Default: the paper's
/// trapezoid.
///
/// ```
/// use adaptigrip_core::{Sample, Reference, Step};
/// use adaptigrip_hw_stm32::firmware::DeviceReference;
/// let step = DeviceReference::from(Step { before_n: 1.0, after_n: 3.0, at_s: 2.0 });
/// assert_eq!(step.target_force_n(2.5, &Sample::new(0.0, 0.0, 0.0)), 3.0);
/// assert!(matches!(DeviceReference::default(), DeviceReference::Trapezoid(_)));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DeviceReference {
    /// A trapezoid.
    Trapezoid(Trapezoid),
    /// A step.
    Step(Step),
}

impl Default for DeviceReference {
    fn default() -> Self {
        Self::Trapezoid(Trapezoid::default())
    }
}

impl From<Trapezoid> for DeviceReference {
    fn from(r: Trapezoid) -> Self {
        Self::Trapezoid(r)
    }
}

impl From<Step> for DeviceReference {
    fn from(r: Step) -> Self {
        Self::Step(r)
    }
}

/// The wire form (f32) of a device reference, for an onboard plan.
impl From<DeviceReference> for OnboardReference {
    fn from(r: DeviceReference) -> Self {
        match r {
            DeviceReference::Trapezoid(t) => Self::Trapezoid {
                low_n: t.low_n as f32,
                high_n: t.high_n as f32,
                rise_s: t.rise_s as f32,
                hold_high_s: t.hold_high_s as f32,
                fall_s: t.fall_s as f32,
                hold_low_s: t.hold_low_s as f32,
            },
            DeviceReference::Step(s) => Self::Step {
                before_n: s.before_n as f32,
                after_n: s.after_n as f32,
                at_s: s.at_s as f32,
            },
        }
    }
}

impl From<OnboardReference> for DeviceReference {
    fn from(r: OnboardReference) -> Self {
        match r {
            OnboardReference::Trapezoid {
                low_n,
                high_n,
                rise_s,
                hold_high_s,
                fall_s,
                hold_low_s,
            } => Self::Trapezoid(Trapezoid {
                low_n: low_n as f64,
                high_n: high_n as f64,
                rise_s: rise_s as f64,
                hold_high_s: hold_high_s as f64,
                fall_s: fall_s as f64,
                hold_low_s: hold_low_s as f64,
            }),
            OnboardReference::Step {
                before_n,
                after_n,
                at_s,
            } => Self::Step(Step {
                before_n: before_n as f64,
                after_n: after_n as f64,
                at_s: at_s as f64,
            }),
        }
    }
}

impl Reference for DeviceReference {
    fn target_force_n(&self, time_s: f64, sample: &Sample) -> f64 {
        match self {
            Self::Trapezoid(r) => r.target_force_n(time_s, sample),
            Self::Step(r) => r.target_force_n(time_s, sample),
        }
    }
    fn preview_n(&self, time_s: f64, period_s: f64, sample: &Sample, out: &mut [f64]) {
        match self {
            Self::Trapezoid(r) => r.preview_n(time_s, period_s, sample, out),
            Self::Step(r) => r.preview_n(time_s, period_s, sample, out),
        }
    }
    fn cycle_s(&self) -> Option<f64> {
        match self {
            Self::Trapezoid(r) => r.cycle_s(),
            Self::Step(r) => r.cycle_s(),
        }
    }
}

/// Where the onboard run is.
#[derive(Clone, Copy, Debug)]
enum Onboard {
    Idle,
    /// Started; the approach state begins at the first control period.
    Approach(Option<Approach>),
    Tracking {
        step: u32,
        steps: u32,
    },
    Done,
}

impl Onboard {
    fn phase(&self) -> Phase {
        match self {
            Self::Idle => Phase::Idle,
            Self::Approach(_) => Phase::Approach,
            Self::Tracking { .. } => Phase::Tracking,
            Self::Done => Phase::Done,
        }
    }
    fn active(&self) -> bool {
        matches!(self, Self::Approach(_) | Self::Tracking { .. })
    }
}

/// What the last control step decided (reported in telemetry).
#[derive(Clone, Copy, Debug, Default)]
struct ControlReport {
    control_step: u32,
    target_force_n: f32,
    stiffness_n_per_mm: f32,
    step_cycles: u32,
}

/// Bytes waiting for the UART; when full, the oldest whole frames are not overwritten: the
/// newest frame is dropped instead (telemetry is periodic, the next one follows).
struct TxQueue {
    buf: [u8; 1024],
    head: usize,
    len: usize,
    dropped_frames: u32,
}

impl TxQueue {
    const fn new() -> Self {
        Self {
            buf: [0; 1024],
            head: 0,
            len: 0,
            dropped_frames: 0,
        }
    }

    fn push_frame(&mut self, frame: &[u8]) {
        if self.len + frame.len() > self.buf.len() {
            self.dropped_frames = self.dropped_frames.saturating_add(1);
            return;
        }
        for &b in frame {
            let i = (self.head + self.len) % self.buf.len();
            self.buf[i] = b;
            self.len += 1;
        }
    }

    /// Bytes the queue can still take.
    fn free(&self) -> usize {
        self.buf.len() - self.len
    }

    fn pop(&mut self) -> Option<u8> {
        if self.len == 0 {
            return None;
        }
        let b = self.buf[self.head];
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(b)
    }
}

/// Steps an onboard run's record holds by default: 2048 steps of 24 bytes (48 KiB of the
/// STM32F405's 128 KiB), 20.48 s at every 10 ms step; a longer run is decimated
/// ([`RecordSummary::stride`]).
pub const RECORD_CAPACITY: usize = 2048;

/// Bytes of the UART queue a record download leaves free, so that telemetry and faults
/// always fit beside it.
const DOWNLOAD_RESERVE: usize = 3 * MAX_FRAME;

/// The device's record of its newest onboard run: the summary and up to `N` steps. When it is
/// full, every second step is dropped and the stride doubles, so a run of any length keeps an
/// evenly spaced record of it within a fixed RAM budget. Entry `i` is step `i * stride`.
struct RunRecord<const N: usize> {
    summary: RecordSummary,
    entries: [StepEntry; N],
}

impl<const N: usize> RunRecord<N> {
    fn new(control_period_us: u32) -> Self {
        Self {
            summary: RecordSummary {
                stride: 1,
                capacity: N as u32,
                control_period_us,
                ..RecordSummary::default()
            },
            entries: [StepEntry::default(); N],
        }
    }

    /// A new run, started at `now_us`, of `planned_steps` tracking steps.
    fn start(&mut self, now_us: u64, planned_steps: u32, design: Option<PartsDesign>) {
        self.summary = RecordSummary {
            run: self.summary.run.wrapping_add(1).max(1),
            end: RunEnd::Running,
            started_us: now_us,
            contact_us: 0,
            steps: 0,
            planned_steps,
            stride: 1,
            entries: 0,
            design,
            ..self.summary
        };
    }

    /// Records tracking step `step` (the steps come in order from 0).
    fn push(&mut self, step: u32, entry: StepEntry) {
        let s = &mut self.summary;
        s.steps = s.steps.max(step.saturating_add(1));
        if !step.is_multiple_of(s.stride) {
            return;
        }
        if s.entries as usize >= N {
            // Full: keep every second entry (the steps at twice the stride).
            let kept = N.div_ceil(2);
            for i in 0..kept {
                self.entries[i] = self.entries[2 * i];
            }
            s.entries = kept as u32;
            s.stride = s.stride.saturating_mul(2);
            if !step.is_multiple_of(s.stride) {
                return;
            }
        }
        if let Some(slot) = self.entries.get_mut(s.entries as usize) {
            *slot = entry;
            s.entries += 1;
        }
    }

    /// The first recorded step at or after `step`, with its entry.
    fn recorded_from(&self, step: u32) -> Option<(u32, StepEntry)> {
        let stride = self.summary.stride.max(1);
        let index = step.div_ceil(stride);
        let entry = self.entries.get(index as usize)?;
        (index < self.summary.entries).then(|| (index * stride, *entry))
    }
}

/// A record download in progress: the run, and the steps still to send.
#[derive(Clone, Copy, Debug)]
struct Download {
    run: u32,
    next_step: u32,
    end_step: u32,
}

/// The device's closed loop: [`DevicePlant`], the image's parts and the onboard reference.
type DeviceLoop<E, C> = ClosedLoop<DevicePlant, E, C, DeviceReference>;

/// The firmware: protocol session, safety supervision, the velocity loop and the
/// combination's control step.
///
/// ```
/// use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
/// use adaptigrip_estimators::{Lsm, LsmSettings};
/// use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
/// use adaptigrip_hw_stm32::firmware::{DeviceParts, Firmware, FirmwareSettings};
/// let parts = DeviceParts {
///     design: None,
///     designer: None,
///     name: "lsm+pi",
///     controller_name: "pi",
///     estimator: Lsm::new(LsmSettings::default()).unwrap(),
///     controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
/// };
/// let board = EmulatedBoard::new(EmulatedObject::default(), 1);
/// let mut fw = Firmware::new(board, FirmwareSettings::default(), parts);
/// for t in 0..20u64 {
///     fw.tick(t * 1000);
/// }
/// // Unconfigured: the motor is never driven, and telemetry still flows.
/// assert_eq!(fw.board().duty(), 0.0);
/// assert!(fw.pop_tx().is_some());
/// ```
pub struct Firmware<
    B: Board,
    E: StiffnessEstimator,
    C: Controller,
    const RECORD: usize = RECORD_CAPACITY,
> {
    board: B,
    settings: FirmwareSettings,
    name: CombinationName,
    controller_name: CombinationName,
    control: DeviceLoop<E, C>,
    /// Rebuilds the parts from a host's design (a designable image).
    designer: Option<Designer<E, C>>,
    /// The design the image boots with, which a `Configure` without one restores.
    boot_design: Option<PartsDesign>,
    /// The design of the parts in force.
    design: Option<PartsDesign>,
    onboard: Onboard,
    report: ControlReport,
    decoder: FrameDecoder<HostMessage>,
    tx: TxQueue,
    version_ok: bool,
    /// The session the newest `Hello` opened (0 before the first).
    session: u32,
    /// The nonce of the `Hello` that opened it.
    hello_nonce: u32,
    /// Commands refused for another session, since boot.
    wrong_session: u32,
    config: Option<Config>,
    /// Whether the session in force sent the configuration (a session opened during an
    /// onboard run keeps the run's configuration, but must configure before it commands).
    session_configured: bool,
    /// Whether the force limit in force latched during an onboard run (its back-off is then
    /// the device's own, and needs no host).
    run_force_limit: bool,
    /// The newest onboard run's record.
    record: RunRecord<RECORD>,
    /// The record download in progress.
    download: Option<Download>,
    motor_active: bool,
    velocity_setpoint_mm_s: f32,
    split_target_n: f32,
    split_stiffness_n_per_mm: f32,
    split_active: bool,
    last_command_us: u64,
    last_command_seq: u32,
    watchdog_tripped: bool,
    force_limited: bool,
    braking: bool,
    /// The sign of the motion a brake opposes (0 before its first tick): a brake never
    /// reverses the finger, it ends when the motion does.
    brake_direction: f32,
    drive: Drive,
    /// A supervision event (the watchdog's trip, the finger at rest after it) to report in
    /// this tick's telemetry instead of the next periodic one.
    pending_event: bool,
    ticks: u64,
    telemetry_seq: u32,
    /// The velocity estimate (its raw encoder difference is what a brake ends on) and the
    /// velocity loop's integral.
    velocity_loop: VelocityLoop,
    last_reading: SensorReading,
    now_us: u64,
}

impl<B: Board, E: StiffnessEstimator, C: Controller> Firmware<B, E, C> {
    /// Firmware on `board` running `parts` in split and onboard mode, with a record of
    /// [`RECORD_CAPACITY`] steps; unconfigured, motor off.
    pub fn new(board: B, settings: FirmwareSettings, parts: DeviceParts<E, C>) -> Self {
        Self::with_record_capacity(board, settings, parts)
    }
}

impl<B: Board, E: StiffnessEstimator, C: Controller, const RECORD: usize>
    Firmware<B, E, C, RECORD>
{
    /// As [`Firmware::new`], with a record of `RECORD` steps (at least 2), for a board with
    /// less RAM to spare, or a test of the record's decimation.
    pub fn with_record_capacity(
        board: B,
        settings: FirmwareSettings,
        parts: DeviceParts<E, C>,
    ) -> Self {
        let plant = DevicePlant {
            period_s: settings.control_period_s(),
            sample: Sample::new(0.0, 0.0, 0.0),
            velocity_mm_s: 0.0,
        };
        let control = ClosedLoop::new(
            plant,
            parts.estimator,
            parts.controller,
            DeviceReference::Step(Step {
                before_n: 0.0,
                after_n: 0.0,
                at_s: 0.0,
            }),
            LoopSettings::default(),
        );
        Self {
            board,
            settings,
            name: CombinationName::new(parts.name),
            controller_name: CombinationName::new(parts.controller_name),
            control,
            designer: parts.designer,
            boot_design: parts.design,
            design: parts.design,
            onboard: Onboard::Idle,
            report: ControlReport::default(),
            decoder: FrameDecoder::new(),
            tx: TxQueue::new(),
            version_ok: false,
            session: 0,
            hello_nonce: 0,
            wrong_session: 0,
            config: None,
            session_configured: false,
            run_force_limit: false,
            record: RunRecord::new((settings.control_period_s() * 1e6) as u32),
            download: None,
            motor_active: false,
            velocity_setpoint_mm_s: 0.0,
            split_target_n: 0.0,
            split_stiffness_n_per_mm: 1.0,
            split_active: false,
            last_command_us: 0,
            last_command_seq: 0,
            watchdog_tripped: false,
            force_limited: false,
            braking: false,
            brake_direction: 0.0,
            drive: Drive::Off,
            pending_event: false,
            ticks: 0,
            telemetry_seq: 0,
            velocity_loop: VelocityLoop::new(settings.velocity_loop),
            last_reading: SensorReading::default(),
            now_us: 0,
        }
    }

    /// The design of the parts in force (`None`: an image's own parts).
    pub fn design(&self) -> Option<PartsDesign> {
        self.design
    }

    /// The board (e.g. to inspect an emulated object in tests).
    pub fn board(&self) -> &B {
        &self.board
    }

    /// The board, to change (e.g. to inject a sensor fault into an emulated board in tests).
    pub fn board_mut(&mut self) -> &mut B {
        &mut self.board
    }

    /// The configuration in force, if any.
    pub fn config(&self) -> Option<&Config> {
        self.config.as_ref()
    }

    /// The newest command sequence number of the session (the one telemetry echoes).
    pub fn last_command_seq(&self) -> u32 {
        self.last_command_seq
    }

    /// The session the newest `Hello` opened (0 before the first).
    pub fn session(&self) -> u32 {
        self.session
    }

    /// Commands refused since boot because they carried another session.
    pub fn wrong_session_commands(&self) -> u32 {
        self.wrong_session
    }

    /// What the duty of the last tick was for.
    pub fn drive(&self) -> Drive {
        self.drive
    }

    /// Whether the force limit's back-off is latched.
    pub fn force_limited(&self) -> bool {
        self.force_limited
    }

    /// The fastest closing velocity the configuration in force allows, in mm/s: its
    /// `max_velocity_mm_s`, capped so that a stop fits under its force limit
    /// ([`FirmwareSettings::safe_closing_mm_s`]); 0 unconfigured.
    pub fn closing_limit_mm_s(&self) -> f32 {
        let limit_mm_s = self.config.map_or(0.0, |c| {
            c.max_velocity_mm_s
                .min(self.settings.safe_closing_mm_s(c.max_force_n))
        });
        // Settings that make no sense (a brake of no deceleration) allow no closing at all,
        // rather than a NaN bound.
        if limit_mm_s.is_finite() {
            limit_mm_s.max(0.0)
        } else {
            0.0
        }
    }

    /// The onboard run's phase.
    pub fn phase(&self) -> Phase {
        self.onboard.phase()
    }

    /// The summary of the newest onboard run's record (what `RecordSummary` answers).
    pub fn record_summary(&self) -> RecordSummary {
        self.record.summary
    }

    /// The combination's closed loop (its estimator and controller).
    pub fn control_loop(&self) -> &DeviceLoop<E, C> {
        &self.control
    }

    /// Frames received, dropped for a bad CRC, and otherwise malformed.
    pub fn link_stats(&self) -> crate::frame::FrameStats {
        self.decoder.stats()
    }

    /// Outgoing frames dropped because the UART could not keep up.
    pub fn tx_dropped_frames(&self) -> u32 {
        self.tx.dropped_frames
    }

    /// The next byte for the UART. A record download in progress refills the queue as it
    /// drains, so the download goes as fast as the UART, between ticks as well as in them
    /// (a device whose ticks wait on something, the plant of a run in the loop, still
    /// answers).
    pub fn pop_tx(&mut self) -> Option<u8> {
        if self.tx.len == 0 && self.download.is_some() {
            self.send_record_steps();
        }
        self.tx.pop()
    }

    /// One byte from the UART; a complete valid frame is acted on at once.
    pub fn receive(&mut self, byte: u8) {
        if let Some(Ok(message)) = self.decoder.push(byte) {
            self.handle(message);
        }
    }

    fn send(&mut self, message: &DeviceMessage) {
        let mut frame = [0u8; MAX_FRAME];
        if let Ok(n) = encode(message, &mut frame) {
            self.tx.push_frame(&frame[..n]);
        }
    }

    fn fault(&mut self, kind: FaultKind) {
        self.fault_about(kind, f32::NAN);
    }

    /// A fault about a value a part produced (the estimate, the command), which it carries.
    fn fault_about(&mut self, kind: FaultKind, value: f32) {
        let message = DeviceMessage::Fault {
            kind,
            time_us: self.now_us,
            force_n: self.last_reading.force_n,
            last_command_us: self.last_command_us,
            value,
        };
        self.send(&message);
    }

    fn status(&self) -> u8 {
        let mut s = 0;
        if self.config.is_some() && self.session_configured {
            s |= status::CONFIGURED;
        }
        if self.motor_active {
            s |= status::MOTOR_ACTIVE;
        }
        if self.watchdog_tripped {
            s |= status::WATCHDOG;
        }
        if self.force_limited {
            s |= status::FORCE_LIMIT;
        }
        if self.split_active {
            s |= status::SPLIT;
        }
        if self.onboard.active() {
            s |= status::ONBOARD;
        }
        s
    }

    /// Ends an onboard run in progress for `end` (its record says so); the motor is
    /// stopped by the caller.
    fn end_run(&mut self, end: RunEnd) {
        if self.onboard.active() {
            self.onboard = Onboard::Done;
            self.record.summary.end = end;
        }
    }

    /// Stops the motor (the fingers hold position) and ends a split or onboard run (one
    /// not ended for another reason first: by a host's stop).
    fn stop_motor(&mut self) {
        self.braking |= self.motor_active || self.force_limited;
        self.motor_active = false;
        self.split_active = false;
        self.velocity_setpoint_mm_s = 0.0;
        self.end_run(RunEnd::Stopped);
    }

    /// A command the device will not carry out: the motor stops (whatever drove it before is
    /// not trusted either), and the host is told why.
    fn refuse(&mut self, kind: FaultKind) {
        self.end_run(RunEnd::Fault(kind));
        self.stop_motor();
        self.fault(kind);
    }

    /// Whether a command's sequence number is newer than every one this session has seen
    /// (commands are monotonic per session: a replayed or reordered one is stale).
    fn fresh(&self, seq: u32) -> bool {
        seq > self.last_command_seq
    }

    /// A valid command from the host: feeds the watchdog and re-arms it.
    fn commanded(&mut self, seq: Option<u32>) {
        self.last_command_us = self.now_us;
        self.watchdog_tripped = false;
        if let Some(seq) = seq {
            self.last_command_seq = seq;
        }
    }

    /// Whether the image's parts were built for the device's control period (a part that
    /// declares another is refused before anything moves, as on the host).
    /// A `Configure` outside an onboard run: the design's parts ([`Self::take_design`]),
    /// then the configuration, taken whole or refused whole (`BadConfig`: the parts and the
    /// configuration in force stay).
    fn configure(&mut self, config: Config, design: Option<PartsDesign>) {
        let Some(previous) = self.take_design(design, config.mode) else {
            return;
        };
        // Split mode carries only the newest target: a controller that asks for a
        // preview would get a flat one, so it runs in host or onboard mode only.
        let device_modes_fit = config.mode == Mode::Host
            || (self.parts_fit_the_period()
                && (config.mode != Mode::Onboard
                    || config.telemetry_every_ticks == self.settings.control_every_ticks)
                && (config.mode != Mode::Split || self.control.preview_steps() == 0));
        let within_board = config.max_force_n <= self.settings.hard_max_force_n;
        if config.problem().is_some() || !device_modes_fit || !within_board {
            // Refused as a whole: the parts and the configuration in force stay.
            if let Some((estimator, controller, design)) = previous {
                self.control.replace_parts(estimator, controller);
                self.design = design;
            }
            self.refuse(FaultKind::BadConfig);
            return;
        }
        self.config = Some(config);
        self.session_configured = true;
        self.end_motion();
        self.commanded(None);
        self.send(&DeviceMessage::Configured {
            config,
            design: self.design,
        });
    }

    /// Puts the parts of a `Configure`'s design in force, for a configuration in `mode`:
    /// the design asked for, else the image's own (`boot_design`). Returns the parts it
    /// replaced and their design (`Some(None)` where nothing was replaced), for a refusal of
    /// the rest of the configuration to restore. A design the image cannot build, or the
    /// host's estimate outside split mode, is refused naming the value
    /// ([`DeviceMessage::DesignRefused`], then a `BadConfig` fault) with nothing changed:
    /// `None` then.
    fn take_design(&mut self, asked: Option<PartsDesign>, mode: Mode) -> Option<Replaced<E, C>> {
        let Some(designer) = self.designer else {
            // Fixed parts: only their own (no design) is theirs to run.
            if asked.is_some() {
                self.refuse(FaultKind::BadConfig);
                return None;
            }
            return Some(None);
        };
        let Some(design) = asked.or(self.boot_design) else {
            return Some(None);
        };
        let host_estimate = design.estimator == EstimatorDesign::Host && mode != Mode::Split;
        if self.design == Some(design) && !host_estimate {
            // In force already (a host repeating its `Configure`, or the image's own parts
            // again): nothing to rebuild, and the network's blob is not checked again.
            return Some(None);
        }
        let built = match design.problem() {
            Some(problem) => Err(problem),
            None if host_estimate => Err(DesignProblem {
                parameter: DesignParameter::Estimator,
                value: f32::NAN,
                min: f32::NAN,
                max: f32::NAN,
            }),
            None => designer(&design, self.settings.control_period_s()),
        };
        match built {
            Ok((estimator, controller)) => {
                let (estimator, controller) = self.control.replace_parts(estimator, controller);
                let previous = self.design.replace(design);
                Some(Some((estimator, controller, previous)))
            }
            Err(problem) => {
                self.send(&DeviceMessage::DesignRefused(problem));
                self.refuse(FaultKind::BadConfig);
                None
            }
        }
    }

    fn parts_fit_the_period(&self) -> bool {
        self.control.check().is_ok()
    }

    /// A new session's identifier: never 0, never the previous one. Mixed from the host's
    /// nonce, the device's clock and cycle counter and the previous session, so that a
    /// replayed recording of an earlier session (this boot's or another's) does not carry
    /// it. (A guard against stale commands, not against an adversary on the wire.)
    fn next_session(&mut self, nonce: u32) -> u32 {
        let cycles = self.cycles();
        let mut x = (self.now_us ^ ((nonce as u64) << 32) ^ self.ticks.rotate_left(17))
            .wrapping_add(((cycles as u64) << 16) ^ self.session as u64)
            .wrapping_add(0x9E37_79B9_7F4A_7C15);
        // splitmix64's finaliser: every input bit reaches every output bit.
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
        let mut session = (x ^ (x >> 32)) as u32;
        if session == 0 || session == self.session {
            session = self.session.wrapping_add(1).max(1);
        }
        session
    }

    /// Ends every motion: the motor stops (and brakes), a split or onboard run ends, and the
    /// force limit's back-off is let go (it belongs to the session that configured it).
    fn end_motion(&mut self) {
        self.stop_motor();
        self.onboard = Onboard::Idle;
        self.force_limited = false;
    }

    fn handle(&mut self, message: HostMessage) {
        let session = match message {
            HostMessage::Hello { version, nonce } => {
                self.version_ok = version == PROTOCOL_VERSION;
                self.session_configured = false;
                // An onboard run is the device's: it goes on under its configuration, whoever
                // opens a session (a host that reconnects to download it). Every other motion
                // ends with the session that commanded it.
                if !self.onboard.active() {
                    self.config = None;
                    self.end_motion();
                }
                // A host repeats its Hello (with one nonce) until it hears the answer: the
                // repeats keep the session, so the answer to any of them names it. Another
                // nonce (a host reconnecting, a replayed recording) opens a new one.
                if self.session == 0 || nonce != self.hello_nonce {
                    self.session = self.next_session(nonce);
                    self.hello_nonce = nonce;
                }
                // A new session: its commands count from its own first sequence number.
                self.last_command_seq = 0;
                let control_period_us = (self.settings.control_period_s() * 1e6) as u32;
                let cycle_hz = self.board.cycle_hz();
                self.send(&DeviceMessage::Hello {
                    version: PROTOCOL_VERSION,
                    accepted: self.version_ok,
                    nonce,
                    session: self.session,
                    combo: self.name,
                    controller: self.controller_name,
                    preview_steps: self.control.preview_steps().min(u16::MAX as usize) as u16,
                    control_period_us,
                    cycle_hz,
                    state_bytes: core::mem::size_of::<Self>() as u32,
                    hard_max_force_n: self.settings.hard_max_force_n,
                    takes_design: self.designer.is_some(),
                });
                if !self.version_ok {
                    self.fault(FaultKind::VersionMismatch);
                }
                return;
            }
            HostMessage::Ping { nonce } => {
                self.send(&DeviceMessage::Pong { nonce });
                return;
            }
            // Read-only, so of no session: any host may read the record, and a request of an
            // old session is no reason to stop anything.
            HostMessage::RecordSummary { nonce } => {
                let summary = self.record.summary;
                self.send(&DeviceMessage::Summary { nonce, summary });
                return;
            }
            HostMessage::RecordSteps { from_step, count } => {
                self.download = Some(Download {
                    run: self.record.summary.run,
                    next_step: from_step,
                    end_step: from_step.saturating_add(count),
                });
                return;
            }
            HostMessage::Configure { session, .. }
            | HostMessage::Velocity { session, .. }
            | HostMessage::Start { session, .. }
            | HostMessage::Split { session, .. }
            | HostMessage::Stop { session }
            | HostMessage::Open { session, .. } => session,
        };
        if !self.version_ok {
            self.refuse(FaultKind::NotConfigured);
            return;
        }
        if session != self.session {
            self.wrong_session = self.wrong_session.saturating_add(1);
            self.refuse(FaultKind::WrongSession);
            return;
        }
        match message {
            HostMessage::Hello { .. }
            | HostMessage::Ping { .. }
            | HostMessage::RecordSummary { .. }
            | HostMessage::RecordSteps { .. } => {}
            HostMessage::Configure { .. } if self.onboard.active() => {
                // The run's configuration holds until it ends: a new one would change its
                // limits under it.
                self.refuse(FaultKind::BadConfig);
            }
            HostMessage::Configure { config, design, .. } => self.configure(config, design),
            // A stop is obeyed from the session in force even before it configured: a host
            // that reconnected during an onboard run may end it.
            HostMessage::Stop { .. } if self.config.is_none() => {
                self.refuse(FaultKind::NotConfigured)
            }
            HostMessage::Stop { .. } => {
                self.stop_motor();
                self.commanded(None);
            }
            _ if self.config.is_none() || !self.session_configured => {
                self.refuse(FaultKind::NotConfigured)
            }
            HostMessage::Open {
                seq, velocity_mm_s, ..
            } => {
                if !self.fresh(seq) {
                    self.refuse(FaultKind::StaleCommand);
                    return;
                }
                if !(velocity_mm_s.is_finite() && velocity_mm_s > 0.0) {
                    self.refuse(FaultKind::BadCommand);
                    return;
                }
                let limit = self.config.map_or(0.0, |c| c.max_velocity_mm_s);
                self.stop_motor();
                self.velocity_setpoint_mm_s = -velocity_mm_s.min(limit);
                self.motor_active = true;
                self.commanded(Some(seq));
            }
            // Accepted in every mode but during an onboard run (the device drives then):
            // split mode approaches the object by velocity commands before it hands the
            // force loop to the device.
            HostMessage::Velocity {
                seq, velocity_mm_s, ..
            } => {
                let Some(config) = self.config else { return };
                if !self.fresh(seq) {
                    self.refuse(FaultKind::StaleCommand);
                    return;
                }
                if !velocity_mm_s.is_finite() || self.onboard.active() {
                    self.refuse(FaultKind::BadCommand);
                    return;
                }
                self.velocity_setpoint_mm_s =
                    velocity_mm_s.clamp(-config.max_velocity_mm_s, self.closing_limit_mm_s());
                self.motor_active = true;
                self.split_active = false;
                self.report = ControlReport::default();
                self.commanded(Some(seq));
            }
            HostMessage::Split {
                seq,
                target_force_n,
                stiffness_n_per_mm,
                ..
            } => {
                let Some(config) = self.config else { return };
                let valid = target_force_n.is_finite()
                    && target_force_n >= 0.0
                    && target_force_n <= config.max_force_n
                    && stiffness_n_per_mm.is_finite()
                    && stiffness_n_per_mm > 0.0;
                if !self.fresh(seq) {
                    self.refuse(FaultKind::StaleCommand);
                    return;
                }
                if config.mode != Mode::Split || !valid {
                    self.refuse(FaultKind::BadCommand);
                    return;
                }
                if !self.split_active {
                    self.control.controller_mut().reset();
                }
                self.split_target_n = target_force_n;
                self.split_stiffness_n_per_mm = stiffness_n_per_mm;
                self.motor_active = true;
                self.split_active = true;
                self.commanded(Some(seq));
            }
            HostMessage::Start { seq, plan, .. } => {
                let Some(config) = self.config else { return };
                if !self.fresh(seq) {
                    self.refuse(FaultKind::StaleCommand);
                    return;
                }
                if config.mode != Mode::Onboard
                    || self.onboard.active()
                    || plan.problem(&config).is_some()
                {
                    self.refuse(FaultKind::BadCommand);
                    return;
                }
                self.start_onboard(&plan);
                self.commanded(Some(seq));
            }
        }
    }

    fn start_onboard(&mut self, plan: &OnboardPlan) {
        let settings = LoopSettings {
            duration_s: plan.duration_s as f64,
            approach: Some(ApproachSettings {
                velocity_mm_s: plan.approach_velocity_mm_s as f64,
                contact_force_n: plan.contact_force_n as f64,
                timeout_s: plan.approach_timeout_s as f64,
            }),
        };
        self.control.restart(plan.reference.into(), settings);
        let steps = libm::round(plan.duration_s as f64 / self.settings.control_period_s()) as u32;
        self.record.start(self.now_us, steps, self.design);
        self.download = None;
        self.onboard = Onboard::Approach(None);
        self.report = ControlReport::default();
        self.split_active = false;
        self.motor_active = true;
        self.velocity_setpoint_mm_s = 0.0;
    }

    /// The velocity command in force, in mm/s (0 with the motor stopped).
    fn velocity_command_mm_s(&self) -> f32 {
        if self.motor_active {
            self.velocity_setpoint_mm_s
        } else {
            0.0
        }
    }

    /// The cycle counter now (0 without one).
    fn cycles(&mut self) -> u32 {
        self.board.cycles().unwrap_or(0)
    }

    /// The control step of split and onboard mode, once per control period, on `sample`.
    fn control_period(&mut self, sample: Sample) {
        let Some(config) = self.config else { return };
        let limit = config.max_velocity_mm_s;
        if self.split_active && self.motor_active {
            let started = self.cycles();
            let estimate = Estimate {
                target_force_n: self.split_target_n as f64,
                stiffness_n_per_mm: self.split_stiffness_n_per_mm as f64,
                preview_steps: self.control.preview_steps(),
            };
            // The device knows only the newest target (split mode is refused for a
            // controller that asks for a preview); the preview holds it all the same.
            self.control.set_preview(&[estimate.target_force_n]);
            let v = self.control.control(&sample, &estimate);
            let cycles = self.cycles().wrapping_sub(started);
            self.report = ControlReport {
                control_step: self.report.control_step.wrapping_add(1),
                target_force_n: self.split_target_n,
                stiffness_n_per_mm: self.split_stiffness_n_per_mm,
                step_cycles: cycles,
            };
            self.command(v, limit);
            return;
        }
        if !(self.onboard.active() && self.motor_active) {
            return;
        }
        self.control.plant_mut().sample = sample;
        let started = self.cycles();
        let Ok(sample) = self.control.read(sample.time_s) else {
            self.stop_motor();
            return;
        };
        if let Onboard::Approach(state) = self.onboard {
            let mut approach = state.unwrap_or_else(|| {
                let settings = self.control.settings().approach.unwrap_or_default();
                Approach::new(settings, &sample)
            });
            match self.control.approach_step(&mut approach, &sample) {
                Ok(Some(v)) => {
                    self.onboard = Onboard::Approach(Some(approach));
                    self.report.step_cycles = self.cycles().wrapping_sub(started);
                    self.command(v, limit);
                    return;
                }
                Ok(None) => {
                    let steps = self.record.summary.planned_steps;
                    self.record.summary.contact_us = self.now_us;
                    self.onboard = Onboard::Tracking { step: 0, steps };
                }
                Err(error) => {
                    let (kind, value) = match error {
                        LoopError::InvalidEstimate { value, .. } => {
                            (FaultKind::EstimateInvalid, value as f32)
                        }
                        _ => (FaultKind::ContactNotReached, f32::NAN),
                    };
                    self.end_run(RunEnd::Fault(kind));
                    self.stop_motor();
                    self.fault_about(kind, value);
                    return;
                }
            }
        }
        if let Onboard::Tracking { step, steps } = self.onboard {
            if step >= steps {
                // The plan's duration is tracked: hold, and say so.
                self.end_run(RunEnd::Completed);
                self.stop_motor();
                return;
            }
            let period_s = self.settings.control_period_s();
            let time_s = step as f64 * period_s;
            let estimate = self.control.estimate(time_s, period_s, &sample);
            let k = estimate.stiffness_n_per_mm;
            if LoopError::check_estimate(time_s, k).is_err() {
                // The estimator's fault: the run ends here, before the controller divides by
                // it, and the record keeps the steps before it (as the host's loop does).
                self.end_run(RunEnd::Fault(FaultKind::EstimateInvalid));
                self.stop_motor();
                self.fault_about(FaultKind::EstimateInvalid, k as f32);
                return;
            }
            let v = self.control.control(&sample, &estimate);
            let record = StepRecord::of_period(time_s, &sample, &estimate, v);
            let _ = self.control.actuate(time_s, v);
            self.report = ControlReport {
                control_step: step,
                target_force_n: record.target_force_n as f32,
                stiffness_n_per_mm: record.stiffness_estimate_n_per_mm as f32,
                step_cycles: self.cycles().wrapping_sub(started),
            };
            self.command(v, limit);
            // What the step saw and decided, as its telemetry reports it (the command within
            // the limits, or 0 where it failed).
            let entry = StepEntry {
                force_n: self.last_reading.force_n,
                tangential_force_n: self.last_reading.tangential_force_n,
                position_mm: self.last_reading.position_mm,
                target_force_n: self.report.target_force_n,
                stiffness_n_per_mm: self.report.stiffness_n_per_mm,
                velocity_command_mm_s: self.velocity_command_mm_s(),
            };
            self.record.push(step, entry);
            if let Onboard::Tracking { step, .. } = &mut self.onboard {
                *step += 1;
            }
        }
    }

    /// Applies a controller's velocity command, within the limit; a non-finite one stops
    /// the motor and is reported.
    fn command(&mut self, velocity_mm_s: f64, limit_mm_s: f32) {
        if velocity_mm_s.is_finite() {
            let closing_mm_s = self.closing_limit_mm_s();
            self.velocity_setpoint_mm_s = (velocity_mm_s as f32).clamp(-limit_mm_s, closing_mm_s);
        } else {
            self.end_run(RunEnd::Fault(FaultKind::ControlFailed));
            self.stop_motor();
            self.fault_about(FaultKind::ControlFailed, velocity_mm_s as f32);
        }
    }

    /// Whether a stop's brake drives this tick: the finger was closing on the brake's
    /// first tick and still closes, on the filtered and on the newest encoder difference (the
    /// brake's lag may overshoot into opening, never the other way). The direction is fixed
    /// on that first tick, not at the stop: a stop between ticks sees an estimate up to a
    /// tick old, which the property test showed is too stale near the force limit.
    ///
    /// The closing speed is the larger of the filtered and the newest difference: the filter
    /// lags a finger that reverses, and a stop that read the filter alone saw a finger
    /// closing at 7 mm/s as at rest and let it coast past the force limit (the property
    /// test's case, kept as a regression test).
    fn brake_holds(&mut self) -> bool {
        let closing_mm_s = self.closing_mm_s();
        if self.brake_direction == 0.0 {
            self.brake_direction = if closing_mm_s > 0.0 { 1.0 } else { -1.0 };
        }
        self.brake_direction > 0.0
            && closing_mm_s > self.settings.rest_mm_s
            && self.velocity_loop.raw_velocity_mm_s() > 0.0
    }

    /// The measured closing speed a stop brakes on, in mm/s: the larger of the filtered
    /// velocity and the newest encoder difference.
    fn closing_mm_s(&self) -> f32 {
        self.velocity_loop
            .velocity_mm_s()
            .max(self.velocity_loop.raw_velocity_mm_s())
    }

    /// A stop's braking duty on a closing finger (`brake_holds`): opposing the motion in
    /// proportion to the measured closing speed, never closing.
    fn brake_duty(&self) -> f32 {
        -self.settings.brake_gain
            * self.closing_mm_s().max(0.0)
            * self.settings.velocity_loop.duty_per_mm_s
    }

    /// One period of the 1 kHz loop at device time `now_us`: read the sensors, supervise,
    /// run the control step when a control period is complete, close the velocity loop, and
    /// queue telemetry.
    pub fn tick(&mut self, now_us: u64) {
        self.now_us = now_us;
        let dt_s = 1.0 / self.settings.tick_hz;
        let reading = self.board.read_sensors();
        self.last_reading = reading;
        let encoder_finite = reading.position_mm.is_finite();
        let finite =
            reading.force_n.is_finite() && encoder_finite && reading.tangential_force_n.is_finite();
        // Velocity from encoder differences, lightly filtered, on every encoder reading (a
        // stop brakes on it even while the force reading is bad).
        self.velocity_loop.observe(reading.position_mm, dt_s);
        self.ticks += 1;

        // A configured session whose host was heard from within the watchdog time, or a
        // device that needs no host: in onboard mode, nothing but a host's `Open` or
        // `Velocity` is driven from the host, so only those need the host alive; an onboard
        // run, and the back-off of its force limit, are the device's own.
        let mut within_watchdog = false;
        if let Some(config) = self.config {
            // Watchdog: host silent longer than the timeout stops the motor, and whatever
            // else drove it (the force limit's back-off too).
            let silent_us = now_us.saturating_sub(self.last_command_us);
            // The device's own: its run, and the back-off of a force limit its run hit (a
            // back-off after a host's command is the host's, under the watchdog).
            let autonomous = config.mode == Mode::Onboard
                && (self.onboard.active()
                    || (self.force_limited && self.run_force_limit && !self.motor_active));
            within_watchdog = autonomous || silent_us <= config.watchdog_ms as u64 * 1000;
            if (self.motor_active || self.force_limited) && !within_watchdog {
                self.end_run(RunEnd::Fault(FaultKind::Watchdog));
                self.stop_motor();
                self.force_limited = false;
                self.watchdog_tripped = true;
                self.fault(FaultKind::Watchdog);
                // Reported at once, not at the next 10 ms record: the stop is observed to
                // the tick (and again when the finger is at rest, below).
                self.pending_event = true;
            }
            // Force limit, as a bound: brake once the force plus what a stop from the
            // current closing velocity can still add reaches the limit; back off until the
            // force is clearly below it. The closing velocity is the larger of the measured
            // one and the one asked for (the measurement lags an accelerating finger).
            let asked_mm_s = if self.motor_active {
                self.velocity_setpoint_mm_s
            } else {
                0.0
            };
            let closing_mm_s = self.velocity_loop.velocity_mm_s().max(asked_mm_s);
            let predicted_n = reading.force_n + self.settings.stopping_force_n(closing_mm_s);
            if finite && within_watchdog && predicted_n >= config.max_force_n && !self.force_limited
            {
                self.force_limited = true;
                self.run_force_limit = self.onboard.active();
                self.velocity_loop.reset_integrator();
                self.fault(FaultKind::ForceLimit);
            } else if self.force_limited
                && finite
                && self.velocity_loop.velocity_mm_s() <= self.settings.rest_mm_s
                && reading.force_n < config.max_force_n * self.settings.force_release_fraction
            {
                self.force_limited = false;
                // The controller's integrator wound up while the device backed off.
                self.control.controller_mut().reset();
            }
            if !finite {
                // A sensor that reads NaN cannot be controlled on: hold still.
                self.end_run(RunEnd::SensorInvalid);
                self.stop_motor();
            }
            // The control step runs on its clock even while the force limit backs off (whose
            // opening velocity overrides the command below): an onboard run keeps its
            // duration, and the estimator keeps seeing the samples.
            let every = self.settings.control_every_ticks.max(1) as u64;
            if finite && self.ticks.is_multiple_of(every) {
                let sample = Sample::new(
                    now_us as f64 * 1e-6,
                    reading.force_n as f64,
                    reading.position_mm as f64,
                )
                .with_tangential_force(reading.tangential_force_n as f64);
                self.control_period(sample);
            }
        }

        // Nothing drives the motor without a finite reading (the first branch) and a
        // configured session heard from within the watchdog time; a stop brakes only on a
        // velocity it measured.
        let (drive, duty) = if !finite {
            self.braking |= self.motor_active || self.force_limited;
            self.velocity_loop.reset_integrator();
            if encoder_finite && self.braking && self.brake_holds() {
                // The force is not known, the motion is: a closing finger brakes to rest.
                (Drive::Brake, self.brake_duty())
            } else {
                (Drive::Off, 0.0)
            }
        } else if self.force_limited && within_watchdog {
            self.braking = false;
            self.brake_direction = 0.0;
            if self.velocity_loop.velocity_mm_s() > self.settings.rest_mm_s {
                // Still closing: the full brake the stopping distance was computed for.
                self.velocity_loop.reset_integrator();
                (Drive::BackOff, -1.0)
            } else {
                let setpoint = -self.settings.backoff_mm_s;
                (Drive::BackOff, self.velocity_loop.duty(setpoint, dt_s))
            }
        } else if self.motor_active && within_watchdog {
            self.braking = false;
            self.brake_direction = 0.0;
            let setpoint = self.velocity_setpoint_mm_s;
            (Drive::Command, self.velocity_loop.duty(setpoint, dt_s))
        } else if self.braking && self.brake_holds() {
            // A stop of a closing finger brakes (the duty opposes the motion) until it is at
            // rest, so that it stops within a few ms instead of running on into the object.
            self.velocity_loop.reset_integrator();
            (Drive::Brake, self.brake_duty())
        } else if self.braking && self.velocity_loop.velocity_mm_s().abs() > self.settings.rest_mm_s
        {
            // An opening finger stops on the motor's own braking (no duty): a reversed duty
            // could overshoot into closing, and an opening never presses harder.
            self.velocity_loop.reset_integrator();
            (Drive::Off, 0.0)
        } else {
            if self.braking && self.watchdog_tripped {
                self.pending_event = true; // at rest after the watchdog: reported at once
            }
            self.braking = false;
            self.brake_direction = 0.0;
            self.velocity_loop.reset_integrator();
            (Drive::Off, 0.0)
        };
        self.drive = drive;
        self.board.set_motor_duty(duty.clamp(-1.0, 1.0));

        let every = self.config.map_or(10, |c| c.telemetry_every_ticks) as u64;
        let event = core::mem::take(&mut self.pending_event);
        if self.ticks.is_multiple_of(every) || event {
            let telemetry = Telemetry {
                seq: self.telemetry_seq,
                time_us: now_us,
                force_n: reading.force_n,
                tangential_force_n: reading.tangential_force_n,
                position_mm: reading.position_mm,
                velocity_mm_s: self.velocity_loop.velocity_mm_s(),
                last_command_seq: self.last_command_seq,
                status: self.status(),
                phase: self.onboard.phase(),
                control_step: self.report.control_step,
                target_force_n: self.report.target_force_n,
                stiffness_n_per_mm: self.report.stiffness_n_per_mm,
                velocity_command_mm_s: self.velocity_command_mm_s(),
                step_cycles: self.report.step_cycles,
                wrong_session: self.wrong_session,
            };
            self.telemetry_seq = self.telemetry_seq.wrapping_add(1);
            self.send(&DeviceMessage::Telemetry(telemetry));
        }
        self.send_record_steps();
    }

    /// Queues the download's next recorded steps while the UART queue has room beside the
    /// telemetry's reserve; the download ends at its last step, at the record's end, or
    /// when a new run replaces the record.
    fn send_record_steps(&mut self) {
        while let Some(download) = self.download {
            if self.tx.free() < MAX_FRAME + DOWNLOAD_RESERVE {
                return;
            }
            let recorded = (download.run == self.record.summary.run)
                .then(|| self.record.recorded_from(download.next_step))
                .flatten()
                .filter(|(step, _)| *step < download.end_step);
            let Some((step, entry)) = recorded else {
                self.download = None;
                return;
            };
            self.download = Some(Download {
                next_step: step + 1,
                ..download
            });
            let message = DeviceMessage::Step(RecordedStep {
                run: download.run,
                step,
                entry,
            });
            self.send(&message);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulation::{EmulatedBoard, EmulatedObject};
    use crate::frame::{encode, MAX_FRAME};
    use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
    use adaptigrip_estimators::{Lsm, LsmSettings};
    use proptest::prelude::*;

    type TestFirmware = Firmware<FakeBoard, Lsm, StiffnessScaledPi>;

    fn parts() -> DeviceParts<Lsm, StiffnessScaledPi> {
        DeviceParts {
            design: None,
            designer: None,
            name: "lsm+pi",
            controller_name: "pi",
            estimator: Lsm::new(LsmSettings::default()).unwrap(),
            controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
        }
    }

    /// A board whose force sensor reads `force_n` (NaN to fake a broken sensor).
    struct FakeBoard {
        force_n: f32,
        duty: f32,
    }

    impl Board for FakeBoard {
        fn read_sensors(&mut self) -> SensorReading {
            SensorReading {
                force_n: self.force_n,
                tangential_force_n: 0.0,
                position_mm: 0.0,
            }
        }
        fn set_motor_duty(&mut self, duty: f32) {
            self.duty = duty;
        }
    }

    /// `m` as a command of `session` (tests write session 0 for "the current one").
    fn in_session(m: &HostMessage, session: u32) -> HostMessage {
        let mut m = *m;
        match &mut m {
            HostMessage::Configure { session: s, .. }
            | HostMessage::Velocity { session: s, .. }
            | HostMessage::Start { session: s, .. }
            | HostMessage::Split { session: s, .. }
            | HostMessage::Stop { session: s }
            | HostMessage::Open { session: s, .. } => *s = session,
            HostMessage::Hello { .. }
            | HostMessage::Ping { .. }
            | HostMessage::RecordSummary { .. }
            | HostMessage::RecordSteps { .. } => {}
        }
        m
    }

    /// A velocity command of the current session (see [`send`]).
    fn velocity(seq: u32, velocity_mm_s: f32) -> HostMessage {
        HostMessage::Velocity {
            session: 0,
            seq,
            velocity_mm_s,
        }
    }

    /// Sends `m` in the firmware's current session.
    fn send(fw: &mut TestFirmware, m: &HostMessage) {
        let m = in_session(m, fw.session());
        send_raw(fw, &m);
    }

    /// Sends `m` as it is.
    fn send_raw(fw: &mut TestFirmware, m: &HostMessage) {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(m, &mut buf).unwrap();
        for &b in &buf[..n] {
            fw.receive(b);
        }
    }

    fn configured(force_n: f32) -> TestFirmware {
        let mut fw = Firmware::new(
            FakeBoard { force_n, duty: 0.0 },
            FirmwareSettings::default(),
            parts(),
        );
        send(
            &mut fw,
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
                nonce: 0,
            },
        );
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config: Config::default(),
                design: None,
            },
        );
        assert!(fw.config().is_some());
        fw
    }

    #[test]
    fn a_velocity_command_drives_the_motor_and_stop_ends_it() {
        let mut fw = configured(1.0);
        send(&mut fw, &velocity(1, 10.0));
        fw.tick(1000);
        assert!(fw.board().duty > 0.0);
        send(&mut fw, &HostMessage::Stop { session: 0 });
        fw.tick(2000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn a_nan_force_reading_stops_the_motor() {
        let mut fw = configured(f32::NAN);
        send(&mut fw, &velocity(1, 10.0));
        fw.tick(1000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn commands_before_the_handshake_are_refused() {
        let mut fw = Firmware::new(
            FakeBoard {
                force_n: 1.0,
                duty: 0.0,
            },
            FirmwareSettings::default(),
            parts(),
        );
        send(&mut fw, &velocity(1, 10.0));
        fw.tick(1000);
        assert_eq!(fw.board().duty, 0.0);
        send(
            &mut fw,
            &HostMessage::Split {
                session: 0,
                seq: 2,
                target_force_n: 1.0,
                stiffness_n_per_mm: 1.0,
            },
        );
        fw.tick(2000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn split_commands_out_of_range_are_ignored() {
        let mut fw = configured(1.0);
        let config = Config {
            mode: Mode::Split,
            ..Config::default()
        };
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config,
                design: None,
            },
        );
        for (target, k) in [
            (f32::NAN, 1.0),
            (1.0, 0.0),
            (1.0, f32::INFINITY),
            (-1.0, 1.0),
            (1e6, 1.0),
        ] {
            send(
                &mut fw,
                &HostMessage::Split {
                    session: 0,
                    seq: 3,
                    target_force_n: target,
                    stiffness_n_per_mm: k,
                },
            );
            fw.tick(1000);
            assert_eq!(fw.board().duty, 0.0, "acted on target {target}, k {k}");
        }
        // A valid one moves the finger toward the target (1.5 N > 1 N measured) from the
        // next control period on.
        send(
            &mut fw,
            &HostMessage::Split {
                session: 0,
                seq: 4,
                target_force_n: 1.5,
                stiffness_n_per_mm: 1.0,
            },
        );
        for t in 2..=11 {
            fw.tick(t * 1000);
        }
        assert!(fw.board().duty > 0.0);
    }

    fn onboard(force_n: f32) -> TestFirmware {
        let mut fw = configured(force_n);
        let config = Config {
            mode: Mode::Onboard,
            ..Config::default()
        };
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config,
                design: None,
            },
        );
        assert_eq!(fw.config().map(|c| c.mode), Some(Mode::Onboard));
        fw
    }

    fn plan() -> OnboardPlan {
        OnboardPlan {
            reference: OnboardReference::Step {
                before_n: 2.0,
                after_n: 2.0,
                at_s: 0.0,
            },
            approach_velocity_mm_s: 2.0,
            contact_force_n: 0.5,
            approach_timeout_s: 5.0,
            duration_s: 1.0,
        }
    }

    /// An onboard-configured firmware that has just taken the run of [`plan`].
    fn started(force_n: f32) -> TestFirmware {
        let mut fw = onboard(force_n);
        send(
            &mut fw,
            &HostMessage::Start {
                session: 0,
                seq: 1,
                plan: plan(),
            },
        );
        fw
    }

    /// Every message the firmware has queued for the host.
    fn replies(fw: &mut TestFirmware) -> Vec<DeviceMessage> {
        let mut decoder = FrameDecoder::<DeviceMessage>::new();
        let mut out = Vec::new();
        while let Some(b) = fw.pop_tx() {
            if let Some(Ok(m)) = decoder.push(b) {
                out.push(m);
            }
        }
        out
    }

    #[test]
    fn an_onboard_run_approaches_tracks_for_its_duration_and_holds_with_no_host() {
        // The fake sensor reads 1 N: contact (0.5 N) at the first control period, then 1 s
        // of tracking toward 2 N, then the motor stops. The host says nothing after the
        // start: an onboard run needs no host.
        let mut fw = started(1.0);
        assert_eq!(fw.phase(), Phase::Approach);
        assert_eq!(fw.record_summary().end, RunEnd::Running);
        for t in 1..=10 {
            fw.tick(t * 1000);
        }
        assert_eq!(fw.phase(), Phase::Tracking);
        assert_eq!(fw.record_summary().contact_us, 10_000);
        for t in 11..=1000 {
            fw.tick(t * 1000);
        }
        assert_eq!(fw.phase(), Phase::Tracking, "the watchdog stopped a run");
        assert!(fw.board().duty > 0.0, "closing toward 2 N");
        for t in 1001..=1020 {
            fw.tick(t * 1000);
        }
        assert_eq!(fw.phase(), Phase::Done);
        assert_eq!(fw.board().duty, 0.0);
        let summary = fw.record_summary();
        assert_eq!(summary.end, RunEnd::Completed);
        assert_eq!((summary.steps, summary.planned_steps), (100, 100));
        assert_eq!((summary.entries, summary.stride), (100, 1));
        assert_eq!(summary.run, 1);
    }

    /// The record downloaded after the run holds every step, with the values the live
    /// telemetry carried; a `Hello` (a host reconnecting) keeps the run going and its
    /// record, and the new session may stop the run but not command it.
    #[test]
    fn an_onboard_record_survives_a_reconnect_and_matches_the_telemetry() {
        let mut fw = started(1.0);
        let mut live = std::collections::BTreeMap::new();
        for t in 1..=400 {
            fw.tick(t * 1000);
            for m in replies(&mut fw) {
                if let DeviceMessage::Telemetry(t) = m {
                    if t.phase == Phase::Tracking {
                        live.insert(t.control_step, t);
                    }
                }
            }
        }
        // A host reconnects mid-run: a new session, the run goes on.
        let old = fw.session();
        send(
            &mut fw,
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
                nonce: 77,
            },
        );
        assert_ne!(fw.session(), old);
        assert_eq!(
            fw.phase(),
            Phase::Tracking,
            "a Hello ended the device's run"
        );
        for t in 401..=1100 {
            fw.tick(t * 1000);
        }
        replies(&mut fw);
        assert_eq!(fw.record_summary().end, RunEnd::Completed);
        send(&mut fw, &HostMessage::RecordSummary { nonce: 5 });
        let summary = replies(&mut fw).into_iter().find_map(|m| match m {
            DeviceMessage::Summary { nonce: 5, summary } => Some(summary),
            _ => None,
        });
        assert_eq!(summary, Some(fw.record_summary()));
        send(
            &mut fw,
            &HostMessage::RecordSteps {
                from_step: 0,
                count: 1000,
            },
        );
        let mut downloaded = Vec::new();
        for t in 1101..=1400 {
            fw.tick(t * 1000);
            for m in replies(&mut fw) {
                if let DeviceMessage::Step(s) = m {
                    downloaded.push(s);
                }
            }
        }
        let steps: Vec<u32> = downloaded.iter().map(|s| s.step).collect();
        assert_eq!(
            steps,
            (0..100).collect::<Vec<_>>(),
            "every step, once, in order"
        );
        assert!(downloaded.iter().all(|s| s.run == 1));
        assert!(!live.is_empty());
        for (step, t) in &live {
            let e = downloaded[*step as usize].entry;
            assert_eq!(
                (
                    e.force_n,
                    e.position_mm,
                    e.target_force_n,
                    e.stiffness_n_per_mm
                ),
                (
                    t.force_n,
                    t.position_mm,
                    t.target_force_n,
                    t.stiffness_n_per_mm
                ),
                "step {step}"
            );
            assert_eq!(
                e.velocity_command_mm_s, t.velocity_command_mm_s,
                "step {step}"
            );
        }
    }

    #[test]
    fn a_session_opened_during_an_onboard_run_may_stop_it_but_not_command_it() {
        for command in [velocity(5, 1.0), HostMessage::Stop { session: 0 }] {
            let mut fw = started(1.0);
            for t in 1..=50 {
                fw.tick(t * 1000);
            }
            send(
                &mut fw,
                &HostMessage::Hello {
                    version: PROTOCOL_VERSION,
                    nonce: 9,
                },
            );
            assert_eq!(fw.phase(), Phase::Tracking);
            send(&mut fw, &command);
            fw.tick(51_000);
            assert_eq!(fw.phase(), Phase::Done, "{command:?}");
            let expected = match command {
                HostMessage::Stop { .. } => RunEnd::Stopped,
                _ => RunEnd::Fault(FaultKind::NotConfigured),
            };
            assert_eq!(fw.record_summary().end, expected);
        }
        // A configuration during the run would change its limits: refused, and it stops
        // the run too.
        let mut fw = started(1.0);
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config: Config::default(),
                design: None,
            },
        );
        assert_eq!(fw.record_summary().end, RunEnd::Fault(FaultKind::BadConfig));
    }

    /// Record requests are of no session: one from an old session, or before any Hello of
    /// this host, is answered and stops nothing.
    #[test]
    fn a_record_request_of_any_session_stops_no_run() {
        let mut fw = started(1.0);
        for t in 1..=30 {
            fw.tick(t * 1000);
        }
        send_raw(&mut fw, &HostMessage::RecordSummary { nonce: 77 });
        send_raw(
            &mut fw,
            &HostMessage::RecordSteps {
                from_step: 0,
                count: 10,
            },
        );
        fw.tick(31_000);
        assert_eq!(fw.phase(), Phase::Tracking);
        assert_eq!(fw.wrong_session_commands(), 0);
        let answered = replies(&mut fw).into_iter().any(|m| {
            matches!(
                m,
                DeviceMessage::Summary { nonce: 77, summary } if summary.run == 1
            )
        });
        assert!(answered);
    }

    /// In onboard mode a force limit that a host's command ran into is the host's: after its
    /// `Stop`, the back-off stops at the watchdog when the host falls silent (only a run's
    /// back-off is the device's own).
    #[test]
    fn a_back_off_after_a_host_command_stays_under_the_watchdog_in_onboard_mode() {
        let mut fw = onboard(1.0);
        send(&mut fw, &velocity(1, 10.0));
        fw.board_mut().force_n = 30.0;
        fw.tick(1000);
        assert!(fw.force_limited());
        send(&mut fw, &HostMessage::Stop { session: 0 });
        for t in 2..=100 {
            fw.tick(t * 1000);
        }
        assert!(!fw.force_limited(), "the back-off outlived the watchdog");
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn a_nan_reading_ends_an_onboard_run_and_its_record_says_so() {
        let mut fw = started(1.0);
        for t in 1..=30 {
            fw.tick(t * 1000);
        }
        fw.board_mut().force_n = f32::NAN;
        fw.tick(31_000);
        assert_eq!(fw.phase(), Phase::Done);
        assert_eq!(fw.board().duty, 0.0);
        assert_eq!(fw.record_summary().end, RunEnd::SensorInvalid);
        assert_eq!(fw.record_summary().steps, 3);
    }

    proptest! {
        /// The record of a run of any length within any capacity: at most the capacity,
        /// evenly decimated (entry i is step i x stride), from step 0 to the last step at
        /// the stride, and the stride the least power of two that fits.
        #[test]
        fn a_record_keeps_an_evenly_decimated_run_within_its_capacity(
            steps in 0u32..5000,
            small in any::<bool>(),
        ) {
            fn check<const N: usize>(steps: u32) -> Result<(), TestCaseError> {
                let mut record = RunRecord::<N>::new(10_000);
                record.start(0, steps, None);
                for step in 0..steps {
                    let entry = StepEntry { force_n: step as f32, ..StepEntry::default() };
                    record.push(step, entry);
                }
                let s = record.summary;
                prop_assert_eq!(s.steps, steps);
                prop_assert!(s.entries as usize <= N);
                prop_assert!(s.stride.is_power_of_two());
                let expected = steps.div_ceil(s.stride);
                prop_assert_eq!(s.entries, expected);
                // The least stride: at half of it the run would not fit.
                if s.stride > 1 {
                    prop_assert!(steps.div_ceil(s.stride / 2) as usize > N);
                }
                for i in 0..s.entries {
                    prop_assert_eq!(record.entries[i as usize].force_n, (i * s.stride) as f32);
                    let found = record.recorded_from(i * s.stride).map(|(step, _)| step);
                    prop_assert_eq!(found, Some(i * s.stride));
                }
                prop_assert!(record.recorded_from(s.entries * s.stride).is_none());
                Ok(())
            }
            if small { check::<7>(steps)? } else { check::<64>(steps)? }
        }
    }

    #[test]
    fn onboard_commands_out_of_place_are_refused() {
        let mut fw = configured(1.0);
        // Start in host mode: refused, nothing moves.
        send(
            &mut fw,
            &HostMessage::Start {
                session: 0,
                seq: 1,
                plan: plan(),
            },
        );
        assert_eq!(fw.phase(), Phase::Idle);
        // Read-only requests do not keep a host-mode velocity alive past the watchdog.
        send(&mut fw, &velocity(2, 10.0));
        for t in 1..=60 {
            fw.tick(t * 1000);
            send(&mut fw, &HostMessage::RecordSummary { nonce: 5 });
        }
        assert_eq!(fw.board().duty, 0.0, "a record request fed the watchdog");
        // In onboard mode, a plan with a non-finite level is refused; during a run, a velocity
        // command is refused and stops the run.
        let mut fw = onboard(1.0);
        let mut nonsense = plan();
        nonsense.reference = OnboardReference::Step {
            before_n: f32::NAN,
            after_n: 1.0,
            at_s: 0.0,
        };
        send(
            &mut fw,
            &HostMessage::Start {
                session: 0,
                seq: 1,
                plan: nonsense,
            },
        );
        assert_eq!(fw.phase(), Phase::Idle);
        send(
            &mut fw,
            &HostMessage::Start {
                session: 0,
                seq: 2,
                plan: plan(),
            },
        );
        send(&mut fw, &velocity(3, -50.0));
        for t in 1..=10 {
            fw.tick(t * 1000);
        }
        // Refused, and a refusal stops the motor: the run ends, nothing opens.
        assert_eq!(fw.phase(), Phase::Done);
        assert_eq!(
            fw.board().duty,
            0.0,
            "a refused command left the motor running"
        );
    }

    #[test]
    fn parts_built_for_another_period_refuse_split_and_onboard_configuration() {
        let mut fw = Firmware::new(
            FakeBoard {
                force_n: 1.0,
                duty: 0.0,
            },
            FirmwareSettings::default(),
            DeviceParts {
                design: None,
                designer: None,
                name: "lsm+pi@1ms",
                controller_name: "pi",
                estimator: Lsm::new(LsmSettings::default()).unwrap(),
                controller: StiffnessScaledPi::new(PiSettings::for_period(0.001)).unwrap(),
            },
        );
        send(
            &mut fw,
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
                nonce: 0,
            },
        );
        for mode in [Mode::Split, Mode::Onboard] {
            send(
                &mut fw,
                &HostMessage::Configure {
                    session: 0,
                    config: Config {
                        mode,
                        ..Config::default()
                    },
                    design: None,
                },
            );
            assert!(fw.config().is_none(), "{mode:?} accepted");
        }
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config: Config::default(),
                design: None,
            },
        );
        assert_eq!(fw.config().map(|c| c.mode), Some(Mode::Host));
    }

    #[test]
    fn a_stop_is_not_undone_by_an_older_command_and_a_refusal_stops_the_motor() {
        let mut fw = configured(1.0);
        send(&mut fw, &velocity(6, 10.0));
        fw.tick(1000);
        assert!(fw.board().duty > 0.0);
        send(&mut fw, &HostMessage::Stop { session: 0 });
        send(&mut fw, &velocity(5, 10.0));
        fw.tick(2000);
        assert_eq!(fw.board().duty, 0.0, "a replayed command undid the stop");
        assert_eq!(
            fw.last_command_seq(),
            6,
            "the session's newest command went backwards"
        );
        // A newer command drives again; a NaN one after it stops the motor at once.
        send(&mut fw, &velocity(7, 10.0));
        fw.tick(3000);
        assert!(fw.board().duty > 0.0);
        send(&mut fw, &velocity(8, f32::NAN));
        fw.tick(4000);
        assert_eq!(fw.board().duty, 0.0, "the previous command kept driving");
    }

    /// Drives the finger of `fw` at `velocity_mm_s` for `ticks` ms from `from_ms`, with a
    /// fresh command every 10 ms (so the watchdog never fires), calling `each` after every
    /// tick.
    fn drive_for<B: Board>(
        fw: &mut Firmware<B, Lsm, StiffnessScaledPi>,
        from_ms: u64,
        ticks: u64,
        velocity_mm_s: f32,
        mut each: impl FnMut(&Firmware<B, Lsm, StiffnessScaledPi>),
    ) {
        for t in from_ms..from_ms + ticks {
            if t % 10 == 0 {
                let seq = fw.last_command_seq() + 1;
                let m = HostMessage::Velocity {
                    session: fw.session(),
                    seq,
                    velocity_mm_s,
                };
                let mut buf = [0u8; MAX_FRAME];
                let n = encode(&m, &mut buf).unwrap();
                for &b in &buf[..n] {
                    fw.receive(b);
                }
            }
            fw.tick(t * 1000);
            each(fw);
        }
    }

    #[test]
    fn a_nan_reading_during_a_force_limit_back_off_drives_nothing() {
        // 16 N measured against a 15 N limit: the device backs off ...
        let mut fw = configured(16.0);
        drive_for(&mut fw, 1, 20, 10.0, |_| {});
        assert!(fw.force_limited());
        assert!(fw.board().duty < 0.0, "not backing off");
        // ... and a NaN reading, for two seconds, gets no duty at all.
        fw.board_mut().force_n = f32::NAN;
        drive_for(&mut fw, 21, 2000, 10.0, |fw| {
            assert_eq!(fw.board().duty, 0.0, "driven on a NaN reading");
            assert_eq!(fw.drive(), Drive::Off);
        });
    }

    #[test]
    fn a_hello_ends_the_force_limit_back_off() {
        let mut fw = configured(16.0);
        drive_for(&mut fw, 1, 20, 10.0, |_| {});
        assert!(fw.force_limited() && fw.board().duty < 0.0);
        // A host reconnecting (or speaking another version): no configuration, no motion.
        for version in [PROTOCOL_VERSION, PROTOCOL_VERSION + 1] {
            send(&mut fw, &HostMessage::Hello { version, nonce: 9 });
            assert!(!fw.force_limited(), "the back-off outlived a Hello");
            for t in 0..2000 {
                fw.tick((100 + t) * 1000);
                assert!(
                    matches!(fw.drive(), Drive::Off | Drive::Brake),
                    "{:?} after a Hello",
                    fw.drive()
                );
            }
        }
    }

    /// The firmware on the emulated gripper (noise-free), configured in host mode with
    /// `max_force_n`.
    fn emulated(
        object: EmulatedObject,
        max_force_n: f32,
    ) -> Firmware<EmulatedBoard, Lsm, StiffnessScaledPi> {
        let mut fw = Firmware::new(
            EmulatedBoard::new(object, 3),
            FirmwareSettings::default(),
            parts(),
        );
        let mut buf = [0u8; MAX_FRAME];
        let hello = HostMessage::Hello {
            version: PROTOCOL_VERSION,
            nonce: 1,
        };
        let n = encode(&hello, &mut buf).unwrap();
        buf[..n].iter().for_each(|&b| fw.receive(b));
        let configure = HostMessage::Configure {
            session: fw.session(),
            config: Config {
                max_force_n,
                ..Config::default()
            },
            design: None,
        };
        let n = encode(&configure, &mut buf).unwrap();
        buf[..n].iter().for_each(|&b| fw.receive(b));
        assert_eq!(fw.config().map(|c| c.max_force_n), Some(max_force_n));
        fw
    }

    #[test]
    fn the_force_limit_is_a_bound_at_the_highest_velocity_on_the_stiffest_objects() {
        for stiffness in [10.0, 50.0, 1e4] {
            for max_force_n in [2.0, 10.0, 20.0] {
                let object = EmulatedObject {
                    gap_mm: 1.0,
                    stiffness,
                    force_noise_n: 0.0,
                    ..EmulatedObject::default()
                };
                let mut fw = emulated(object, max_force_n);
                let mut peak_n = 0.0f32;
                let mut fastest_mm_s = 0.0f32;
                // Closing at the highest velocity there is, for 1.5 s.
                drive_for(&mut fw, 1, 1500, 100.0, |fw| {
                    peak_n = peak_n.max(fw.board().true_force_n());
                    fastest_mm_s = fastest_mm_s.max(fw.board().velocity_mm_s());
                });
                assert!(
                    peak_n <= max_force_n,
                    "{peak_n} N past the {max_force_n} N limit on {stiffness} N/mm"
                );
                // It did press (the limit was reached, not avoided by never moving), at the
                // velocity the device allows under this limit.
                // (the device brakes once the force is within a stop from its velocity of
                // the limit: at 100 mm/s, 3.65 N).
                let allowed = fw.closing_limit_mm_s();
                let trip_n = max_force_n - FirmwareSettings::default().stopping_force_n(allowed);
                assert!(
                    peak_n >= trip_n,
                    "peak {peak_n} N below the trip at {trip_n} N"
                );
                let allowed = fw.closing_limit_mm_s();
                assert!(
                    fastest_mm_s > 0.9 * allowed,
                    "{fastest_mm_s} of {allowed} mm/s"
                );
            }
        }
    }

    #[test]
    fn a_command_recorded_in_an_old_session_is_refused_and_counted() {
        let mut fw = configured(1.0);
        let session_a = fw.session();
        let recorded = HostMessage::Velocity {
            session: session_a,
            seq: 25,
            velocity_mm_s: 10.0,
        };
        send_raw(&mut fw, &recorded);
        fw.tick(1000);
        assert!(fw.board().duty > 0.0);
        // Session B: a new Hello and Configure; the host starts again at seq 1.
        send(
            &mut fw,
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
                nonce: 2,
            },
        );
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config: Config::default(),
                design: None,
            },
        );
        assert_ne!(fw.session(), session_a);
        assert!(fw.config().is_some());
        send_raw(&mut fw, &recorded);
        for t in 2..=60 {
            fw.tick(t * 1000);
            assert_eq!(fw.board().duty, 0.0, "the replayed command drove the motor");
        }
        assert_eq!(fw.wrong_session_commands(), 1);
        // The session's own commands still work, from seq 1.
        send(&mut fw, &velocity(1, 10.0));
        fw.tick(61_000);
        assert!(fw.board().duty > 0.0);
    }

    #[test]
    fn the_watchdog_range_is_the_devices() {
        let mut fw = configured(1.0);
        for (watchdog_ms, accepted) in [
            (1, true),
            (200, true),
            (201, false),
            (u16::MAX, false),
            (0, false),
        ] {
            let config = Config {
                watchdog_ms,
                max_force_n: 12.0,
                ..Config::default()
            };
            send(
                &mut fw,
                &HostMessage::Configure {
                    session: 0,
                    config,
                    design: None,
                },
            );
            assert_eq!(
                fw.config().is_some_and(|c| c.watchdog_ms == watchdog_ms),
                accepted,
                "watchdog_ms {watchdog_ms}"
            );
        }
        // 200 ms of host silence at most: the motor stops.
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config: Config {
                    watchdog_ms: 200,
                    ..Config::default()
                },
                design: None,
            },
        );
        send(&mut fw, &velocity(1, 10.0));
        for t in 1..=200 {
            fw.tick(t * 1000);
            assert!(fw.board().duty > 0.0);
        }
        fw.tick(201_000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn a_force_limit_above_the_boards_own_is_refused() {
        let mut fw = configured(1.0);
        let hard = FirmwareSettings::default().hard_max_force_n;
        for max_force_n in [hard * 1.01, 1e30, f32::INFINITY] {
            let config = Config {
                max_force_n,
                ..Config::default()
            };
            send(
                &mut fw,
                &HostMessage::Configure {
                    session: 0,
                    config,
                    design: None,
                },
            );
            // Refused: the configuration in force stays.
            let in_force = fw.config().map(|c| c.max_force_n);
            assert_eq!(in_force, Some(15.0), "{max_force_n} N accepted");
        }
        let config = Config {
            max_force_n: hard,
            ..Config::default()
        };
        send(
            &mut fw,
            &HostMessage::Configure {
                session: 0,
                config,
                design: None,
            },
        );
        assert_eq!(fw.config().map(|c| c.max_force_n), Some(hard));
    }

    /// What a host can send in a session, replays and reorderings included.
    #[derive(Clone, Debug)]
    enum Op {
        Velocity { seq: u32, velocity_mm_s: f32 },
        Stop,
        Tick,
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            4 => (0u32..12, prop_oneof![4 => -20.0f32..20.0, 1 => Just(f32::NAN)])
                .prop_map(|(seq, velocity_mm_s)| Op::Velocity { seq, velocity_mm_s }),
            1 => Just(Op::Stop),
            4 => Just(Op::Tick),
        ]
    }

    proptest! {
        /// For any sequence of commands, replayed and reordered: the session's newest
        /// sequence number never goes backwards, the motor never runs on a command older
        /// than the newest seen, and never after a Stop or a refusal until a newer command.
        #[test]
        fn the_motor_never_runs_on_a_stale_command(ops in proptest::collection::vec(op(), 1..40)) {
            let mut fw = configured(1.0);
            let (mut newest, mut running) = (0u32, false);
            let mut now_us = 0;
            for op in ops {
                match op {
                    Op::Velocity { seq, velocity_mm_s } => {
                        send(&mut fw, &HostMessage::Velocity { session: 0,  seq, velocity_mm_s });
                        if seq > newest && velocity_mm_s.is_finite() {
                            newest = seq;
                            running = true;
                        } else {
                            running = false;
                        }
                    }
                    Op::Stop => {
                        send(&mut fw, &HostMessage::Stop { session: 0 });
                        running = false;
                    }
                    Op::Tick => {
                        // 1 ms a tick, at most 40: inside the 50 ms watchdog.
                        now_us += 1000;
                        fw.tick(now_us);
                        if !running {
                            prop_assert_eq!(fw.board().duty, 0.0);
                        }
                    }
                }
                prop_assert_eq!(fw.last_command_seq(), newest);
            }
        }
    }
}
