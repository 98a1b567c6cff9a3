//! The host driver: [`Stm32Gripper`] is a [`Plant`] over any [`ByteLink`].
//!
//! Safety first: every error path and `Drop` send `Stop`; a gripper that has gone silent for
//! `link_timeout` is declared lost (after a `Stop` is sent) rather than waited on; corrupt
//! bytes cost only the frame they fall in (COBS resynchronises at the next delimiter).

use crate::frame::{encode, FrameDecoder, MAX_FRAME};
use crate::link::ByteLink;
use crate::protocol::{
    status, Config, DesignProblem, DeviceMessage, FaultKind, HostMessage, Mode, OnboardPlan,
    PartsDesign, Phase, RecordSummary, RecordedStep, RunEnd, Telemetry, PROTOCOL_VERSION,
};
use adaptigrip_core::{Plant, PlantError, Sample};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// Why the gripper could not be driven.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GripperError {
    /// The byte link failed.
    #[error("link error: {0}")]
    Io(std::io::Error),
    /// No valid frame from the gripper for the link timeout.
    #[error("no telemetry from the gripper for {0:?}: link lost (stop sent)")]
    LinkLost(Duration),
    /// The gripper speaks another protocol version.
    #[error("the gripper speaks protocol version {device}, this host {host}")]
    VersionMismatch {
        /// The gripper's version.
        device: u16,
        /// Ours.
        host: u16,
    },
    /// The handshake or configuration got no answer.
    #[error("the gripper did not answer {0} within {1:?}")]
    NoAnswer(&'static str, Duration),
    /// The gripper refused the configuration.
    #[error("the gripper refused the configuration: {0}")]
    Refused(&'static str),
    /// The driver's own settings were unusable (the message names the field and its range).
    #[error("invalid driver settings: {0}")]
    InvalidSettings(String),
    /// A value handed to the driver was unusable.
    #[error("invalid command: {0}")]
    InvalidCommand(&'static str),
    /// The device's record summary does not hold together (a foreign or broken image).
    #[error("the gripper's record summary is inconsistent: {0}")]
    Inconsistent(&'static str),
    /// The force limit asked for exceeds the board's own.
    #[error("a force limit of {asked_n} N is above this gripper's own limit: --max-force must be in (0, {board_n}] N")]
    ForceLimitAboveBoard {
        /// The limit asked for, in N.
        asked_n: f32,
        /// The board's, in N.
        board_n: f32,
    },
    /// The firmware's control period is not the host's.
    #[error("the gripper's control period is {device_us} µs, the host's {host_us} µs: the parts on both sides must be built for one period")]
    PeriodMismatch {
        /// The device's control period, in µs.
        device_us: u32,
        /// The host's, in µs.
        host_us: u32,
    },
    /// Split mode was asked of an image whose controller wants a target preview: split
    /// mode sends only the newest target, so the controller would track a flat preview.
    #[error("the gripper's controller {controller} asks for {preview_steps} periods of target preview, and split mode sends only the newest target: run it in host or onboard mode")]
    PreviewInSplitMode {
        /// The image's controller.
        controller: String,
        /// The preview it asks for, in periods.
        preview_steps: u16,
    },
    /// A design was sent to an image of fixed parts.
    #[error("the gripper's image runs parts of its own ({combo}) and takes no design: run it under that name, or flash the built-in image, which builds every designed combination")]
    TakesNoDesign {
        /// What the image runs.
        combo: String,
    },
    /// The gripper refused a value of the design, naming it.
    #[error("the gripper refused the design: {0}")]
    DesignRefused(DesignProblem),
}

/// How often a request (the handshake, the configuration) is sent again until it is
/// answered: often enough that a link that corrupts a few bytes in a hundred still gets one
/// whole answer within the handshake's time, seldom enough that the answers (about 5 ms of
/// a 115200-baud link each) leave the link mostly idle.
const RESEND: Duration = Duration::from_millis(25);

/// The most control-step costs and telemetry records a driver keeps (hours of a 100 Hz run).
const MAX_STEP_COSTS: usize = 1 << 20;

/// The most telemetry records waiting for [`Stm32Gripper::next_telemetry`] (a driver whose
/// caller reads only the newest, as host mode does, keeps the newest of them).
const MAX_QUEUED_TELEMETRY: usize = 4096;

/// How long a record download waits for the next step before it asks again for what is
/// missing.
const DOWNLOAD_QUIET: Duration = Duration::from_millis(300);

/// How many rounds in a row that brought no step a record download makes before it gives
/// up on the steps still missing.
const DOWNLOAD_ROUNDS: usize = 3;

/// What the gripper said about itself at the handshake.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceInfo {
    /// The combination its image runs in split and onboard mode: an image's own parts, or
    /// what a designable image boots with (once configured it runs [`DeviceInfo::design`]).
    pub combo: String,
    /// The name of its image's controller (`pi`), which split mode runs.
    pub controller: String,
    /// The target preview its controller asks for, in periods (split mode is refused when
    /// it is not 0).
    pub preview_steps: u16,
    /// Its control period, in µs.
    pub control_period_us: u32,
    /// The frequency of its cycle counter, in Hz (0: none; step costs are then 0).
    pub cycle_hz: u32,
    /// Bytes of its firmware state (in RAM beside statics and call stack).
    pub state_bytes: u32,
    /// Its own force limit, in N (a configuration may only lower it).
    pub hard_max_force_n: f32,
    /// Whether its image builds its parts from a design sent with the configuration.
    pub takes_design: bool,
    /// The design of the parts in force, as the device echoed it when it took the
    /// configuration (`None`: before that, or an image's own parts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub design: Option<PartsDesign>,
}

// Not `#[from]`: that would also return the I/O error as `source()`, and an error chain
// (`{:#}`) would print it twice.
impl From<std::io::Error> for GripperError {
    fn from(error: std::io::Error) -> Self {
        Self::Io(error)
    }
}

/// How the driver talks to the gripper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriverSettings {
    /// The configuration sent at connect.
    pub config: Config,
    /// The host's control period (the telemetry period), in s.
    pub period_s: f64,
    /// No frame for this long: the link is lost, in s.
    pub link_timeout_s: f64,
    /// Time allowed for the handshake and the configuration, in s.
    pub handshake_timeout_s: f64,
    /// Fault injection: stop sending commands this long after the first telemetry read, in
    /// device seconds (the host keeps reading), to exercise the firmware's watchdog.
    pub silence_at_s: Option<f64>,
    /// The parts for a designable image to build (split and onboard mode), sent with the
    /// configuration; `None`: the image's own.
    pub design: Option<PartsDesign>,
}

impl Default for DriverSettings {
    fn default() -> Self {
        Self {
            config: Config::default(),
            period_s: 0.01,
            link_timeout_s: 0.2,
            handshake_timeout_s: 5.0,
            silence_at_s: None,
            design: None,
        }
    }
}

/// What the link has carried (`--json`'s `link`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Valid frames received.
    pub frames_ok: u64,
    /// Frames dropped: bad CRC, bad framing or not a message.
    pub frames_dropped: u64,
    /// Of those, CRC mismatches.
    pub crc_errors: u64,
    /// Receive waits that ended without any byte.
    pub timeouts: u64,
    /// Telemetry records missing from the sequence (lost or corrupted on the way).
    pub telemetry_gaps: u64,
    /// Commands the device refused since boot because they carried another session (as its
    /// newest telemetry counts them).
    pub wrong_session_commands: u32,
}

/// A fault the gripper reported.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReportedFault {
    /// What happened (serialized by name, `"force_limit"`).
    pub kind: FaultKind,
    /// Device time, in s.
    pub time_s: f64,
    /// Force at the time, in N.
    pub force_n: f64,
    /// Device time of the newest host message that had fed the device's watchdog, in s (0:
    /// none since boot).
    pub last_command_s: f64,
    /// The value a part produced that the fault is about (the estimate of an
    /// `estimate_invalid`, the command of a `control_failed`); none for the others. Left out
    /// of JSON (JSON has no NaN or infinity, which such a value often is): the run's
    /// `failures` say it in words.
    #[serde(skip)]
    pub value: Option<f64>,
}

/// The STM32 gripper as a [`Plant`]: `read` returns the newest telemetry (waiting for a fresh
/// record each control period), `actuate` sends a velocity command (host mode);
/// [`Stm32Gripper::send_split`] sends target and stiffness (split mode).
pub struct Stm32Gripper<L: ByteLink> {
    link: L,
    settings: DriverSettings,
    decoder: FrameDecoder<DeviceMessage>,
    latest: Option<Telemetry>,
    last_read_seq: Option<u32>,
    /// The session the device opened at the handshake; every command carries it.
    session: u32,
    command_seq: u32,
    stats: LinkStats,
    faults: Vec<ReportedFault>,
    last_frame_at: Instant,
    silent: bool,
    first_read_s: Option<f64>,
    last_command_s: Option<f64>,
    device: DeviceInfo,
    step_cycles: Vec<u32>,
    last_control_step: Option<u32>,
    log: Vec<LoggedTelemetry>,
    /// Every telemetry record not yet taken by `next_telemetry`, in order.
    queue: VecDeque<Telemetry>,
    /// Recorded steps received and not yet taken by a download.
    steps: Vec<RecordedStep>,
    /// Set by [`Stm32Gripper::detach`]: the drop sends no `Stop`.
    detached: bool,
    /// An onboard run the device took in this session ([`Stm32Gripper::start_onboard`]), not
    /// seen ended: losing the link then detaches from it instead of stopping it.
    onboard_run: bool,
}

/// What the driver keeps of every telemetry record, for the latency analysis of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoggedTelemetry {
    /// Device time, in s.
    pub time_s: f64,
    /// Normal force, in N.
    pub force_n: f64,
    /// The finger velocity the device measured, in mm/s.
    pub velocity_mm_s: f64,
}

impl<L: ByteLink> Stm32Gripper<L> {
    /// Connects: handshake (refusing another protocol version), then configuration. A
    /// configuration during the device's onboard run is refused, and the refusal ends that
    /// run (a new configuration would change its limits under it): to read a run that goes
    /// on, [`attach`](Self::attach).
    pub fn connect(link: L, settings: DriverSettings) -> Result<Self, GripperError> {
        if let Some(problem) = settings.config.problem() {
            return Err(GripperError::Refused(problem));
        }
        let mut g = Self::attach(link, settings)?;
        // From here the session commands the gripper: every error path and the drop stop it.
        g.detached = false;
        let board_limit_n = g.device.hard_max_force_n;
        if settings.config.max_force_n > board_limit_n {
            return Err(GripperError::ForceLimitAboveBoard {
                asked_n: settings.config.max_force_n,
                board_n: board_limit_n,
            });
        }
        if settings.design.is_some() && !g.device.takes_design {
            return Err(GripperError::TakesNoDesign {
                combo: g.device.combo.clone(),
            });
        }
        let previews = settings
            .design
            .map_or(g.device.preview_steps > 0, |d| d.previews());
        if settings.config.mode == Mode::Split && previews {
            return Err(GripperError::PreviewInSplitMode {
                controller: g.device.controller.clone(),
                preview_steps: g.device.preview_steps,
            });
        }
        let host_us = (settings.period_s * 1e6).round() as u32;
        if settings.config.mode != Mode::Host && g.device.control_period_us != host_us {
            return Err(GripperError::PeriodMismatch {
                device_us: g.device.control_period_us,
                host_us,
            });
        }
        let timeout = Duration::from_secs_f64(settings.handshake_timeout_s);
        let configure = HostMessage::Configure {
            session: g.session,
            config: settings.config,
            design: settings.design,
        };
        let configured = g.request(&configure, timeout, "the configuration", |m| match m {
            DeviceMessage::Configured { design, .. } => Some(Ok(*design)),
            DeviceMessage::DesignRefused(problem) => {
                Some(Err(GripperError::DesignRefused(*problem)))
            }
            DeviceMessage::Fault {
                kind: FaultKind::BadConfig,
                ..
            } => Some(Err(GripperError::Refused(
                "the gripper reported a bad configuration",
            ))),
            _ => None,
        })??;
        if settings.design.is_some() && configured != settings.design {
            return Err(GripperError::Inconsistent(
                "the gripper took another design than the one sent",
            ));
        }
        // Host mode runs no device part: no design is said to run.
        g.device.design = configured.filter(|_| settings.config.mode != Mode::Host);
        // Telemetry queued before the configuration took effect describes the old state.
        g.latest = None;
        g.last_read_seq = None;
        g.queue.clear();
        Ok(g)
    }

    /// Opens a session without configuring the gripper: the handshake only (refusing another
    /// protocol version). A host that reconnects to a device whose onboard run goes on, or
    /// ended while no host listened, attaches and downloads its record
    /// ([`Stm32Gripper::record_summary`], [`Stm32Gripper::download_record`]); the session
    /// may `Stop` the run, and must configure before it commands anything else.
    pub fn attach(link: L, settings: DriverSettings) -> Result<Self, GripperError> {
        for (name, value_s) in [
            ("link_timeout_s", settings.link_timeout_s),
            ("handshake_timeout_s", settings.handshake_timeout_s),
        ] {
            if !(1e-3..=3600.0).contains(&value_s) {
                return Err(GripperError::InvalidSettings(format!(
                    "{name} must be in [0.001, 3600] s, got {value_s}"
                )));
            }
        }
        let mut g = Self {
            link,
            settings,
            decoder: FrameDecoder::new(),
            latest: None,
            last_read_seq: None,
            session: 0,
            command_seq: 0,
            stats: LinkStats::default(),
            faults: Vec::new(),
            last_frame_at: Instant::now(),
            silent: false,
            first_read_s: None,
            last_command_s: None,
            device: DeviceInfo {
                combo: String::new(),
                controller: String::new(),
                preview_steps: 0,
                control_period_us: 0,
                cycle_hz: 0,
                state_bytes: 0,
                hard_max_force_n: 0.0,
                takes_design: false,
                design: None,
            },
            step_cycles: Vec::new(),
            last_control_step: None,
            log: Vec::new(),
            queue: VecDeque::new(),
            steps: Vec::new(),
            // An attached session owns no motion: dropping it (after a failed handshake, or
            // a download) must not stop a run it only reads. `connect` takes charge.
            detached: true,
            onboard_run: false,
        };
        // Requests are repeated every RESEND: a gripper still booting (its UART not yet
        // enabled) drops what arrives before it listens, and a corrupted frame is dropped.
        // The repeats of the Hello carry one nonce, for which the device keeps one session,
        // so the answer to any of them names the session in force.
        let timeout = Duration::from_secs_f64(settings.handshake_timeout_s);
        let nonce: u32 = rand::random();
        let hello = g.request(
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
                nonce,
            },
            timeout,
            "the handshake",
            |m| match m {
                DeviceMessage::Hello {
                    version,
                    accepted,
                    session,
                    combo,
                    controller,
                    preview_steps,
                    control_period_us,
                    cycle_hz,
                    state_bytes,
                    hard_max_force_n,
                    takes_design,
                    nonce: answered,
                } if *answered == nonce => Some((
                    *version,
                    *accepted,
                    *session,
                    DeviceInfo {
                        combo: combo.as_str().to_string(),
                        controller: controller.as_str().to_string(),
                        preview_steps: *preview_steps,
                        control_period_us: *control_period_us,
                        cycle_hz: *cycle_hz,
                        state_bytes: *state_bytes,
                        hard_max_force_n: *hard_max_force_n,
                        takes_design: *takes_design,
                        design: None,
                    },
                )),
                _ => None,
            },
        )?;
        if hello.0 != PROTOCOL_VERSION || !hello.1 {
            return Err(GripperError::VersionMismatch {
                device: hello.0,
                host: PROTOCOL_VERSION,
            });
        }
        g.session = hello.2;
        g.device = hello.3;
        Ok(g)
    }

    /// Link counters so far.
    pub fn link_stats(&self) -> LinkStats {
        let d = self.decoder.stats();
        LinkStats {
            frames_ok: d.frames_ok,
            frames_dropped: d.dropped(),
            crc_errors: d.crc_errors,
            ..self.stats
        }
    }

    /// The cycle counts of the device's control steps reported so far (one per step, in
    /// split and onboard mode; at most the first million).
    pub fn step_cycles(&self) -> &[u32] {
        &self.step_cycles
    }

    /// Every telemetry record received so far (at most the first million), in order.
    pub fn telemetry_log(&self) -> &[LoggedTelemetry] {
        &self.log
    }

    /// What the gripper said about itself at the handshake.
    pub fn device(&self) -> &DeviceInfo {
        &self.device
    }

    /// Faults the gripper reported so far.
    pub fn faults(&self) -> &[ReportedFault] {
        &self.faults
    }

    /// The newest telemetry record.
    pub fn latest(&self) -> Option<&Telemetry> {
        self.latest.as_ref()
    }

    /// The link (e.g. to read injected-fault counts).
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutably (e.g. to inject a fault into an emulated link).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The configured mode.
    pub fn mode(&self) -> Mode {
        self.settings.config.mode
    }

    /// Stops sending commands (but keeps reading): `--fault-host-silence-at`, to show the
    /// firmware's watchdog stopping the motor by itself.
    pub fn go_silent(&mut self) {
        self.silent = true;
    }

    fn send(&mut self, message: &HostMessage) -> Result<(), GripperError> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(message, &mut buf).map_err(|_| GripperError::InvalidCommand("too long"))?;
        self.link.send(&buf[..n])?;
        Ok(())
    }

    /// Device time of the telemetry current when the last command went out, in s.
    pub fn last_command_s(&self) -> Option<f64> {
        self.last_command_s
    }

    fn send_command(&mut self, message: &HostMessage) -> Result<(), PlantError> {
        let now_s = self.latest.map(|t| t.time_us as f64 * 1e-6);
        if let (Some(at), Some(first), Some(now)) =
            (self.settings.silence_at_s, self.first_read_s, now_s)
        {
            if now - first >= at {
                self.silent = true;
            }
        }
        if self.silent {
            return Ok(());
        }
        self.last_command_s = now_s;
        self.send(message).map_err(|e| self.fail(e))
    }

    /// Sends `Stop` (best effort) and turns `e` into the plant error the loop reports; but
    /// a lost link during an onboard run detaches from it (no `Stop`, now or on drop): the
    /// run is the device's, which needs no host, and a host that reconnects downloads it.
    fn fail(&mut self, e: GripperError) -> PlantError {
        if self.onboard_run && matches!(e, GripperError::LinkLost(_)) {
            self.detached = true;
        } else {
            let _ = self.send(&HostMessage::Stop {
                session: self.session,
            });
        }
        match e {
            GripperError::LinkLost(t) => PlantError::LinkLost {
                silent_ms: t.as_millis().min(u32::MAX as u128) as u32,
            },
            other => PlantError::Device(format!("{other} (stop sent)")),
        }
    }

    /// Reads what the link has (waiting at most `wait`), handling every complete frame;
    /// returns whether a new telemetry record arrived.
    fn pump(&mut self, wait: Duration) -> Result<bool, GripperError> {
        let mut buf = [0u8; 256];
        let n = self.link.recv(&mut buf, wait)?;
        if n == 0 {
            self.stats.timeouts += 1;
        }
        let mut fresh = false;
        for &b in &buf[..n] {
            // Dropped frames are counted by the decoder; nothing else to do with them.
            if let Some(Ok(message)) = self.decoder.push(b) {
                self.last_frame_at = Instant::now();
                fresh |= self.handle(message);
            }
        }
        Ok(fresh)
    }

    fn handle(&mut self, message: DeviceMessage) -> bool {
        match message {
            DeviceMessage::Telemetry(t) => {
                if let Some(prev) = self.latest {
                    let ahead = t.seq.wrapping_sub(prev.seq);
                    if ahead == 0 || ahead > u32::MAX / 2 {
                        return false; // a repeat or an older record: stale, ignored
                    }
                    self.stats.telemetry_gaps += (ahead - 1) as u64;
                }
                self.latest = Some(t);
                if self.queue.len() >= MAX_QUEUED_TELEMETRY {
                    self.queue.pop_front();
                }
                self.queue.push_back(t);
                self.stats.wrong_session_commands = t.wrong_session;
                if self.log.len() < MAX_STEP_COSTS {
                    self.log.push(LoggedTelemetry {
                        time_s: t.time_us as f64 * 1e-6,
                        force_n: t.force_n as f64,
                        velocity_mm_s: t.velocity_mm_s as f64,
                    });
                }
                // One cost per control step of the force loop (the approach's are not).
                let controlling = t.phase == Phase::Tracking || t.status & status::SPLIT != 0;
                let new_step = self.last_control_step != Some(t.control_step);
                if controlling && new_step {
                    if t.step_cycles > 0 && self.step_cycles.len() < MAX_STEP_COSTS {
                        self.step_cycles.push(t.step_cycles);
                    }
                    self.last_control_step = Some(t.control_step);
                }
                true
            }
            DeviceMessage::Step(step) => {
                if self.steps.len() < MAX_STEP_COSTS {
                    self.steps.push(step);
                }
                false
            }
            DeviceMessage::Fault {
                kind,
                time_us,
                force_n,
                last_command_us,
                value,
            } => {
                self.faults.push(ReportedFault {
                    kind,
                    time_s: time_us as f64 * 1e-6,
                    force_n: force_n as f64,
                    last_command_s: last_command_us as f64 * 1e-6,
                    // A part's non-finite output is carried as it is; the other faults
                    // carry NaN for "no value".
                    value: matches!(kind, FaultKind::EstimateInvalid | FaultKind::ControlFailed)
                        .then_some(value as f64),
                });
                false
            }
            _ => false,
        }
    }

    /// Sends `message` every [`RESEND`] until `pick` accepts an answer or `timeout` passes.
    fn request<T>(
        &mut self,
        message: &HostMessage,
        timeout: Duration,
        what: &'static str,
        mut pick: impl FnMut(&DeviceMessage) -> Option<T>,
    ) -> Result<T, GripperError> {
        let start = Instant::now();
        loop {
            self.send(message)?;
            let wait = RESEND.min(timeout.saturating_sub(start.elapsed()));
            match self.await_message(wait, what, &mut pick) {
                Err(GripperError::NoAnswer(..)) if start.elapsed() < timeout => continue,
                Err(GripperError::NoAnswer(what, _)) => {
                    return Err(GripperError::NoAnswer(what, timeout))
                }
                other => return other,
            }
        }
    }

    fn await_message<T>(
        &mut self,
        timeout: Duration,
        what: &'static str,
        mut pick: impl FnMut(&DeviceMessage) -> Option<T>,
    ) -> Result<T, GripperError> {
        let start = Instant::now();
        let mut buf = [0u8; 256];
        while start.elapsed() < timeout {
            let n = self.link.recv(&mut buf, Duration::from_millis(5))?;
            for &b in &buf[..n] {
                if let Some(Ok(message)) = self.decoder.push(b) {
                    self.last_frame_at = Instant::now();
                    if let Some(t) = pick(&message) {
                        return Ok(t);
                    }
                    self.handle(message);
                }
            }
        }
        Err(GripperError::NoAnswer(what, timeout))
    }

    /// Waits for a telemetry record newer than the last one read, or fails after the link
    /// timeout (sending `Stop`).
    fn fresh_telemetry(&mut self) -> Result<Telemetry, GripperError> {
        let timeout = Duration::from_secs_f64(self.settings.link_timeout_s);
        let start = Instant::now();
        loop {
            if let Some(t) = self.latest {
                if self.last_read_seq != Some(t.seq) {
                    self.last_read_seq = Some(t.seq);
                    self.first_read_s.get_or_insert(t.time_us as f64 * 1e-6);
                    return Ok(t);
                }
            }
            let since_frame = self.last_frame_at.elapsed().min(start.elapsed());
            if since_frame >= timeout {
                return Err(GripperError::LinkLost(timeout));
            }
            self.pump(Duration::from_millis(20).min(timeout - since_frame))?;
        }
    }

    /// Split mode: the target force and the stiffness estimate for the device's controller.
    pub fn send_split(
        &mut self,
        target_force_n: f64,
        stiffness_n_per_mm: f64,
    ) -> Result<(), PlantError> {
        if !(target_force_n.is_finite() && stiffness_n_per_mm.is_finite())
            || stiffness_n_per_mm <= 0.0
        {
            let _ = self.send(&HostMessage::Stop {
                session: self.session,
            });
            return Err(PlantError::InvalidCommand {
                velocity_mm_s: f64::NAN,
            });
        }
        self.command_seq = self.command_seq.wrapping_add(1);
        let target = target_force_n.clamp(0.0, self.settings.config.max_force_n as f64);
        let message = HostMessage::Split {
            session: self.session,
            seq: self.command_seq,
            target_force_n: target as f32,
            stiffness_n_per_mm: stiffness_n_per_mm as f32,
        };
        self.send_command(&message)
    }

    /// Onboard mode: starts the device's run of `plan`, and makes sure it started. The
    /// host asks for the record's summary after the `Start`: the device answers in order, so
    /// a summary of a new run means the `Start` arrived, and one of the old run means it was
    /// lost on the way and is sent again (with a new sequence number; a `Start` the device
    /// took is never repeated, since a second one during a run would be refused and stop
    /// it). Returns the new run's summary.
    pub fn start_onboard(&mut self, plan: OnboardPlan) -> Result<RecordSummary, PlantError> {
        if self.settings.config.mode != Mode::Onboard {
            return Err(PlantError::Device(
                "start is an onboard-mode command; configure Mode::Onboard".into(),
            ));
        }
        if let Some(problem) = plan.problem(&self.settings.config) {
            return Err(PlantError::Device(format!(
                "onboard plan refused: {problem}"
            )));
        }
        let device_error = |e: GripperError| PlantError::Device(e.to_string());
        let before = self.record_summary().map_err(device_error)?;
        let faults_before = self.faults.len();
        let timeout = Duration::from_secs_f64(self.settings.handshake_timeout_s);
        let start = Instant::now();
        loop {
            self.command_seq = self.command_seq.wrapping_add(1);
            let message = HostMessage::Start {
                session: self.session,
                seq: self.command_seq,
                plan,
            };
            self.send_command(&message)?;
            let summary = self.record_summary().map_err(device_error)?;
            if summary.run != before.run {
                self.onboard_run = true;
                return Ok(summary);
            }
            if let Some(fault) = self.faults[faults_before..]
                .iter()
                .find(|f| f.kind.is_refusal())
            {
                return Err(PlantError::Device(format!(
                    "the gripper refused the onboard start ({})",
                    fault.kind
                )));
            }
            if start.elapsed() >= timeout {
                return Err(PlantError::Device(format!(
                    "the gripper did not take the onboard start within {timeout:?}"
                )));
            }
        }
    }

    /// The summary of the device's newest onboard run (asked until it is answered, at most
    /// the handshake's timeout).
    pub fn record_summary(&mut self) -> Result<RecordSummary, GripperError> {
        let timeout = Duration::from_secs_f64(self.settings.handshake_timeout_s);
        let nonce: u32 = rand::random();
        let message = HostMessage::RecordSummary { nonce };
        let summary = self.request(&message, timeout, "the record summary", |m| match m {
            DeviceMessage::Summary {
                nonce: answered,
                summary,
            } if *answered == nonce => Some(*summary),
            _ => None,
        })?;
        if let Some(problem) = implausible(&summary) {
            return Err(GripperError::Inconsistent(problem));
        }
        Ok(summary)
    }

    /// Downloads the steps `wanted` (tracking steps since contact) of run `run` from the
    /// device's record: asks for them in ranges, collects the answers until the link has
    /// been quiet for a while, and asks again for what is still missing, a few rounds.
    /// Returns what arrived, by step; a step the device no longer holds (another run
    /// replaced the record, or it was decimated away) is simply absent.
    pub fn download_record(
        &mut self,
        run: u32,
        wanted: &[u32],
    ) -> Result<BTreeMap<u32, RecordedStep>, GripperError> {
        let mut got = BTreeMap::new();
        let mut idle_rounds = 0;
        // Rounds go on while they bring steps, and a few more when they bring none.
        while idle_rounds < DOWNLOAD_ROUNDS {
            let missing: Vec<u32> = wanted
                .iter()
                .copied()
                .filter(|s| !got.contains_key(s))
                .collect();
            if missing.is_empty() {
                break;
            }
            let before = got.len();
            for (from_step, count) in ranges(&missing) {
                self.steps.clear();
                let message = HostMessage::RecordSteps { from_step, count };
                self.send(&message)?;
                // The device answers in step order; the range is done at its last step, or
                // when nothing more comes.
                let last = from_step + (count - 1);
                let mut quiet_since = Instant::now();
                loop {
                    self.pump(Duration::from_millis(20))?;
                    let before = got.len();
                    let mut done = false;
                    for step in self.steps.drain(..) {
                        if step.run == run {
                            done |= step.step >= last;
                            got.insert(step.step, step);
                        }
                    }
                    if got.len() > before {
                        quiet_since = Instant::now();
                    }
                    if done || quiet_since.elapsed() >= DOWNLOAD_QUIET {
                        break;
                    }
                }
            }
            if got.len() == before {
                idle_rounds += 1;
            }
        }
        got.retain(|step, _| wanted.binary_search(step).is_ok());
        Ok(got)
    }

    /// Waits until the device's newest onboard run is no longer running, asking for its
    /// summary every 100 ms, at most `timeout`; the last summary either way.
    pub fn await_run_end(&mut self, timeout: Duration) -> Result<RecordSummary, GripperError> {
        let start = Instant::now();
        loop {
            let summary = self.record_summary()?;
            if summary.end != RunEnd::Running || start.elapsed() >= timeout {
                return Ok(summary);
            }
            // Keep reading (telemetry flows meanwhile) without asking again at once.
            let pause = Instant::now();
            while pause.elapsed() < Duration::from_millis(100) {
                self.pump(Duration::from_millis(20))?;
            }
        }
    }

    /// Reads what the link has, waiting at most `wait`, and handles every complete frame
    /// (telemetry, faults, record answers): a caller that drives something else between
    /// reads (a plant in the loop) keeps the log current with it.
    pub fn poll(&mut self, wait: Duration) -> Result<(), GripperError> {
        self.pump(wait).map(|_| ())
    }

    /// Leaves the device as it is: no `Stop` is sent, now or on drop. An onboard run goes on
    /// to its end on the device's own supervision; reconnect and [`Stm32Gripper::attach`] to
    /// download its record.
    pub fn detach(mut self) {
        self.detached = true;
    }

    /// Whether this session left the device as it is: [`detach`](Self::detach), or a link
    /// lost during an onboard run (which goes on on the device).
    pub fn is_detached(&self) -> bool {
        self.detached
    }

    /// The onboard run this session started has been seen ended (its record or telemetry
    /// said so): from now on a lost link is an error that stops the motor, as in every
    /// other state.
    pub fn onboard_run_ended(&mut self) {
        self.onboard_run = false;
    }

    /// The next telemetry record in the order the device sent them: every record received,
    /// none skipped when several arrive at once (waiting at most the link timeout for one; a
    /// lost link sends `Stop` and is an error).
    pub fn next_telemetry(&mut self) -> Result<Telemetry, PlantError> {
        let timeout = Duration::from_secs_f64(self.settings.link_timeout_s);
        let start = Instant::now();
        loop {
            if let Some(t) = self.queue.pop_front() {
                self.last_read_seq = Some(t.seq);
                self.first_read_s.get_or_insert(t.time_us as f64 * 1e-6);
                return Ok(t);
            }
            let since_frame = self.last_frame_at.elapsed().min(start.elapsed());
            if since_frame >= timeout {
                return Err(self.fail(GripperError::LinkLost(timeout)));
            }
            let wait = Duration::from_millis(20).min(timeout - since_frame);
            if let Err(e) = self.pump(wait) {
                return Err(self.fail(e));
            }
        }
    }

    /// Opens the fingers at `velocity_mm_s`.
    pub fn open(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        self.command_seq = self.command_seq.wrapping_add(1);
        self.send_command(&HostMessage::Open {
            session: self.session,
            seq: self.command_seq,
            velocity_mm_s: velocity_mm_s as f32,
        })
    }
}

impl<L: ByteLink> Plant for Stm32Gripper<L> {
    fn period_s(&self) -> f64 {
        self.settings.period_s
    }

    fn read(&mut self) -> Result<Sample, PlantError> {
        match self.fresh_telemetry() {
            Ok(t) => {
                let sample = Sample::new(
                    t.time_us as f64 * 1e-6,
                    t.force_n as f64,
                    t.position_mm as f64,
                )
                .with_tangential_force(t.tangential_force_n as f64);
                if t.status & status::CONFIGURED == 0 {
                    return Err(
                        self.fail(GripperError::Refused("the gripper lost its configuration"))
                    );
                }
                Ok(sample)
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        if !velocity_mm_s.is_finite() {
            let _ = self.send(&HostMessage::Stop {
                session: self.session,
            });
            return Err(PlantError::InvalidCommand { velocity_mm_s });
        }
        self.command_seq = self.command_seq.wrapping_add(1);
        let message = HostMessage::Velocity {
            session: self.session,
            seq: self.command_seq,
            velocity_mm_s: velocity_mm_s as f32,
        };
        self.send_command(&message)
    }

    fn stop(&mut self) -> Result<(), PlantError> {
        if self.detached {
            // Detached from an onboard run on a lost link: the run is the device's.
            return Ok(());
        }
        self.send(&HostMessage::Stop {
            session: self.session,
        })
        .map_err(|e| self.fail(e))
    }
}

impl<L: ByteLink> Drop for Stm32Gripper<L> {
    fn drop(&mut self) {
        if self.detached {
            return;
        }
        let _ = self.send(&HostMessage::Stop {
            session: self.session,
        });
    }
}

/// The most steps a record may claim: far above any image's RAM (2048 steps of 24 bytes are
/// 48 KiB), and a bound on what the host allocates for a download.
const MAX_RECORD_STEPS: u32 = 1 << 20;

/// Why a record summary cannot be a device's, or `None`: the entries within the capacity and
/// the bound, the stride a power of two, the steps the entries cover within the plan's.
fn implausible(s: &RecordSummary) -> Option<&'static str> {
    if s.capacity > MAX_RECORD_STEPS || s.entries > s.capacity {
        return Some("more entries than its capacity, or a capacity beyond any device's RAM");
    }
    if !s.stride.is_power_of_two() {
        return Some("a stride that is not a power of two");
    }
    if s.steps > s.planned_steps || s.steps.div_ceil(s.stride) != s.entries {
        return Some("entries that do not cover its steps at its stride");
    }
    let plan_us = u64::from(s.planned_steps) * u64::from(s.control_period_us);
    let max_us = (OnboardPlan::MAX_DURATION_S as f64 * 1e6) as u64 + u64::from(s.control_period_us);
    if s.control_period_us == 0 || plan_us > max_us {
        return Some("a plan longer than an onboard plan may be, or no control period");
    }
    None
}

/// Steps apart that one download request still spans: asking again for up to this many
/// steps the host has costs less than another round trip.
const RANGE_GAP: u32 = 64;

/// `steps` (sorted) as ranges `(first, count)` to ask for: consecutive steps, and runs of
/// them less than [`RANGE_GAP`] apart, in one range.
fn ranges(steps: &[u32]) -> Vec<(u32, u32)> {
    let mut out: Vec<(u32, u32)> = Vec::new();
    for &s in steps {
        match out.last_mut() {
            Some((first, count)) if s < *first + *count + RANGE_GAP => *count = s - *first + 1,
            _ => out.push((s, 1)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::ranges;

    #[test]
    fn download_ranges_cover_every_step_asked_for_and_join_near_ones() {
        assert_eq!(ranges(&[]), vec![]);
        assert_eq!(ranges(&[3, 4, 5]), vec![(3, 3)]);
        assert_eq!(ranges(&[3, 10, 66]), vec![(3, 64)]);
        assert_eq!(ranges(&[3, 200, 201]), vec![(3, 1), (200, 2)]);
    }
}
