//! Booting the gripper's firmware binary under QEMU (`qemu-system-arm -M netduinoplus2`, an
//! STM32F405) with its USART1 on a local TCP socket: the emulated gripper `run --emulated`
//! and the end-to-end tests drive over a real serial byte stream. QEMU counts instructions
//! (`-icount`, see [`NS_PER_INSTRUCTION`]), so the control-step cost the firmware measures is
//! a count of the work it did. [`EmulatedGripper::boot_pty`] puts USART1 on a pseudo-terminal
//! instead, for the serial-port path (`run --port`).

use crate::runner::{run_host, run_onboard, run_split, RunError, RunReport, RunSettings};
use adaptigrip_core::{Controller, StiffnessEstimator};
use std::io::{BufRead, BufReader, Read};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The file name of the firmware image of a combination of a user's own parts:
/// `adaptigrip-firmware-` and the combination with every character but letters and digits
/// as `-` (`ema+ffp` -> `adaptigrip-firmware-ema-ffp`). Every built-in combination runs on
/// one image, [`DESIGNED_IMAGE`].
///
/// ```
/// assert_eq!(adaptigrip_hw_stm32::qemu::image_name("ema+ffp"), "adaptigrip-firmware-ema-ffp");
/// ```
pub fn image_name(combo: &str) -> String {
    let slug: String = combo
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    format!("adaptigrip-firmware-{slug}")
}

/// The file name of the built-in image, which builds every built-in combination the device
/// carries from the design the host sends ([`crate::designed`]), and serves host mode, whose
/// parts run on the host.
pub const DESIGNED_IMAGE: &str = "adaptigrip-firmware-designed";

/// Where a checkout's `make firmware` puts the emulation images, relative to the checkout.
pub const CHECKOUT_FIRMWARE_DIR: &str =
    "crates/hw-stm32/firmware/target/thumbv7em-none-eabihf/release";

/// Where a checkout's `make firmware` puts the hardware-in-the-loop images (the `hil` build:
/// sensors and motor on USART2, to a plant on the host), relative to the checkout.
pub const CHECKOUT_HIL_FIRMWARE_DIR: &str =
    "crates/hw-stm32/firmware/target/hil/thumbv7em-none-eabihf/release";

/// QEMU's virtual time per guest instruction under `-icount shift=3`, in ns. Every run
/// counts instructions this way, so that device time and the device's cycle counter
/// (SysTick at the modelled 168 MHz) measure work done, not how fast the host emulates:
/// a step's SysTick cycles divided by 1.344 (8 ns x 168 MHz) are its instruction count.
pub const NS_PER_INSTRUCTION: f64 = 8.0;

/// The link timeout for a gripper emulated by QEMU, in s (`run --emulated`'s default, and
/// the end-to-end tests'): QEMU emulates the device in the host's spare time, and on a
/// loaded machine a pause of the emulation longer than a real link's 200 ms is not a lost
/// link. The device's watchdog, which counts device time, still guards the motor.
pub const EMULATED_LINK_TIMEOUT_S: f64 = 2.0;

/// `settings` for a gripper emulated by QEMU: the link timeout raised to
/// [`EMULATED_LINK_TIMEOUT_S`] where it is shorter.
pub fn emulated_settings(settings: &RunSettings) -> RunSettings {
    RunSettings {
        link_timeout_s: settings.link_timeout_s.max(EMULATED_LINK_TIMEOUT_S),
        ..settings.clone()
    }
}

/// Why a run on the emulated gripper gave no report of its own.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EmulatedRunError {
    /// No image, or QEMU could not start it.
    #[error(transparent)]
    Boot(#[from] QemuError),
    /// The run failed; the error holds what it recorded ([`RunError::Loop`],
    /// [`RunError::Failed`]).
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Your estimator and controller in host mode on a gripper emulated by QEMU, in one call:
/// the image is `firmware`, else `$ADAPTIGRIP_FIRMWARE`, else the checkout's
/// [`DESIGNED_IMAGE`] (host mode uses none of the image's parts, only its protocol,
/// drive and safety); it boots, the run goes over its serial port with
/// [`emulated_settings`], and QEMU is shut down when the run ends, however it ends.
///
/// ```no_run
/// use adaptigrip_hw_stm32::qemu::run_host_emulated;
/// use adaptigrip_hw_stm32::runner::RunSettings;
/// # use adaptigrip_core::{Controller, Sample, StiffnessEstimator, Target};
/// # struct Mine;
/// # impl StiffnessEstimator for Mine { fn update(&mut self, _: &Sample) -> f64 { 1.0 } fn reset(&mut self) {} }
/// # struct P;
/// # impl Controller for P { fn update(&mut self, s: &Sample, t: &Target, k: f64) -> f64 { (t.force_n - s.force_n) / k } fn reset(&mut self) {} }
/// let report = run_host_emulated(None, "mine+p", Mine, P, &RunSettings::default())?;
/// println!("{:?}", report.metrics);
/// # Ok::<(), adaptigrip_hw_stm32::qemu::EmulatedRunError>(())
/// ```
pub fn run_host_emulated<E: StiffnessEstimator, C: Controller>(
    firmware: Option<&Path>,
    name: &str,
    estimator: E,
    controller: C,
    settings: &RunSettings,
) -> Result<RunReport, EmulatedRunError> {
    let image = find_firmware(firmware, name, DESIGNED_IMAGE)?;
    let (_qemu, stream) = EmulatedGripper::boot(&image)?;
    Ok(run_host(
        stream,
        name,
        estimator,
        controller,
        &emulated_settings(settings),
    )?)
}

/// Your estimator on the host in split mode, the image's controller on the emulated device:
/// the image is `firmware`, else the checkout's [`DESIGNED_IMAGE`] for a run with a design
/// (`settings.design`), or the image of `name` (whose controller it must run). Otherwise as
/// [`run_host_emulated`].
pub fn run_split_emulated<E: StiffnessEstimator>(
    firmware: Option<&Path>,
    name: &str,
    estimator: E,
    settings: &RunSettings,
) -> Result<RunReport, EmulatedRunError> {
    let image = find_firmware(firmware, name, &image_for(name, settings))?;
    let (_qemu, stream) = EmulatedGripper::boot(&image)?;
    Ok(run_split(
        stream,
        name,
        estimator,
        &emulated_settings(settings),
    )?)
}

/// A combination onboard on the emulated device: the design of `settings.design` on the
/// [`DESIGNED_IMAGE`], or the image's own combination (your own image: `firmware`, built
/// from `examples/firmware-custom`), which `combo`, where given, must be. Otherwise as
/// [`run_host_emulated`].
pub fn run_onboard_emulated(
    firmware: Option<&Path>,
    combo: Option<&str>,
    settings: &RunSettings,
) -> Result<RunReport, EmulatedRunError> {
    let name = combo.unwrap_or("lstm+pi");
    let image = match combo {
        None => DESIGNED_IMAGE.to_string(),
        Some(combo) => image_for(combo, settings),
    };
    let image = find_firmware(firmware, name, &image)?;
    let (_qemu, stream) = EmulatedGripper::boot(&image)?;
    Ok(run_onboard(stream, combo, &emulated_settings(settings))?)
}

/// The image file that runs `combo` with the settings' design: the built-in one for a
/// design, else the combination's own.
fn image_for(combo: &str, settings: &RunSettings) -> String {
    match settings.design {
        Some(_) => DESIGNED_IMAGE.to_string(),
        None => image_name(combo),
    }
}

/// Why the emulated gripper could not be started.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum QemuError {
    /// No firmware binary was found; the message says what to build and where it is looked for.
    #[error("no firmware image for {combo} found (looked at {looked}); `make firmware` in an adaptigrip checkout builds the built-in image, adaptigrip-firmware-designed, which runs every built-in combination the device carries (a combination of your own parts needs an image of your own: see examples/firmware-custom); pass `--firmware ELF` (Python: firmware=PATH) or set ADAPTIGRIP_FIRMWARE")]
    NoFirmware {
        /// The combination asked for.
        combo: String,
        /// The places searched, comma-separated.
        looked: String,
    },
    /// QEMU could not be started or connected to.
    #[error("{0}")]
    Qemu(String),
    /// The file is not a firmware image QEMU's STM32F405 can run.
    #[error("{path} is not a firmware image: {why} (an image is a 32-bit little-endian ARM ELF, as `make firmware` builds)")]
    NotFirmware {
        /// The file.
        path: String,
        /// What is wrong with it.
        why: String,
    },
}

/// Checks that `path` is a 32-bit little-endian ARM ELF: the header's first 20 bytes.
/// (Four fields of a fixed header: a crate that parses whole ELF files is not needed to
/// read them.)
pub fn check_firmware_image(path: &Path) -> Result<(), QemuError> {
    let not = |why: String| QemuError::NotFirmware {
        path: path.display().to_string(),
        why,
    };
    let mut header = [0u8; 20];
    let mut file = std::fs::File::open(path).map_err(|e| not(format!("cannot open it: {e}")))?;
    std::io::Read::read_exact(&mut file, &mut header)
        .map_err(|_| not("it is shorter than an ELF header".into()))?;
    if header[..4] != *b"\x7fELF" {
        return Err(not("it does not start with the ELF magic number".into()));
    }
    if header[4] != 1 || header[5] != 1 {
        return Err(not("it is not a 32-bit little-endian ELF".into()));
    }
    let machine = u16::from_le_bytes([header[18], header[19]]);
    if machine != 40 {
        return Err(not(format!("its machine is {machine}, not ARM (40)")));
    }
    Ok(())
}

/// The firmware ELF to boot for `combo`, whose image file is called `image` ([`DESIGNED_IMAGE`]
/// for a built-in combination, [`image_name`]`(combo)` for one of a user's own parts):
/// `explicit` if given, else `$ADAPTIGRIP_FIRMWARE`, else `image` beside the running
/// executable (where an installation puts the images), else in the `make firmware` build of
/// the checkout in the current directory. Nothing here depends on where the crate's source
/// was compiled. (The handshake checks what the image runs, so a wrong explicit image is
/// refused, not run.)
pub fn find_firmware(
    explicit: Option<&Path>,
    combo: &str,
    image: &str,
) -> Result<PathBuf, QemuError> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = explicit {
        candidates.push(p.to_path_buf());
    } else if let Some(p) = std::env::var_os("ADAPTIGRIP_FIRMWARE") {
        candidates.push(PathBuf::from(p));
    } else {
        // Beside the command line's binary (an install's layout); not beside another
        // program that links the library (a Python interpreter's `bin/` holds no image).
        if let Some(dir) = std::env::current_exe()
            .ok()
            .filter(|e| {
                e.file_stem()
                    .and_then(|s| s.to_str())
                    .is_some_and(|s| s.starts_with("adaptigrip"))
            })
            .and_then(|e| e.parent().map(Path::to_path_buf))
        {
            candidates.push(dir.join(image));
        }
        candidates.push(Path::new(CHECKOUT_FIRMWARE_DIR).join(image));
    }
    let found = candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| QemuError::NoFirmware {
            combo: combo.to_string(),
            looked: candidates
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
    check_firmware_image(&found)?;
    Ok(found)
}

/// [`find_firmware`] for a run in `mode`: host mode uses none of the image's parts (only its
/// protocol, drive and safety), so a combination without an image of its own runs on the
/// [`DESIGNED_IMAGE`]; split and onboard mode need the image that carries its parts.
pub fn find_firmware_for_mode(
    explicit: Option<&Path>,
    combo: &str,
    image: &str,
    mode: crate::protocol::Mode,
) -> Result<PathBuf, QemuError> {
    match find_firmware(explicit, combo, image) {
        Err(QemuError::NoFirmware { .. }) if mode == crate::protocol::Mode::Host => {
            find_firmware(explicit, combo, DESIGNED_IMAGE)
        }
        other => other,
    }
}

/// A QEMU process running the firmware; killed on drop.
pub struct EmulatedGripper {
    child: Child,
    /// The TCP port QEMU's USART1 listens on; 0 for a gripper booted with
    /// [`EmulatedGripper::boot_pty`], whose USART1 is a pseudo-terminal instead.
    pub port: u16,
}

impl EmulatedGripper {
    /// Boots `firmware` under `qemu-system-arm -M netduinoplus2` and connects to its serial
    /// port. QEMU waits for the connection before it starts the CPU, so no byte is lost;
    /// `nodelay` matters: QEMU writes the serial port a byte at a time, and Nagle's algorithm
    /// against the host's delayed ACKs would hold telemetry back by up to 40 ms.
    pub fn boot(firmware: &Path) -> Result<(Self, TcpStream), QemuError> {
        let (qemu, mut streams) = Self::boot_with_serials(firmware, 1, "shift=3")?;
        Ok((qemu, streams.remove(0)))
    }

    /// Boots a `hil` build of the firmware (`make firmware` puts them under
    /// [`CHECKOUT_HIL_FIRMWARE_DIR`]) with two serial ports, each on a local TCP socket: the
    /// first is USART1, the protocol link; the second USART2, the link to the plant (one
    /// `HilSample` in, one `HilActuation` out per tick). The plant paces the firmware, so
    /// QEMU need not keep virtual time to real time while the CPU sleeps (`sleep=off`):
    /// virtual time skips the idle wait for the next sample instead of sitting it out.
    pub fn boot_hil(firmware: &Path) -> Result<(Self, TcpStream, TcpStream), QemuError> {
        let (qemu, mut streams) = Self::boot_with_serials(firmware, 2, "shift=3,sleep=off")?;
        let plant = streams.remove(1);
        Ok((qemu, streams.remove(0), plant))
    }

    /// Boots `firmware` with `count` serial ports on local TCP sockets, connected in order
    /// (QEMU waits for each connection before it opens the next port and starts the CPU).
    fn boot_with_serials(
        firmware: &Path,
        count: usize,
        icount: &str,
    ) -> Result<(Self, Vec<TcpStream>), QemuError> {
        let fail = |what: String| QemuError::Qemu(what);
        if !firmware.is_file() {
            return Err(QemuError::NoFirmware {
                combo: "the image given".to_string(),
                looked: firmware.display().to_string(),
            });
        }
        let mut listeners = Vec::new();
        for _ in 0..count {
            // Bound together, so that the ports are distinct; released before QEMU binds them.
            let listener = std::net::TcpListener::bind("127.0.0.1:0")
                .map_err(|e| fail(format!("cannot find a free local TCP port: {e}")))?;
            listeners.push(listener);
        }
        let ports: Vec<u16> = listeners
            .iter()
            .map(|l| l.local_addr().map(|a| a.port()))
            .collect::<Result<_, _>>()
            .map_err(|e| fail(format!("cannot find a free local TCP port: {e}")))?;
        drop(listeners);
        let port = ports[0];
        let mut command = Command::new("qemu-system-arm");
        command
            .args(["-M", "netduinoplus2", "-nographic", "-monitor", "none"])
            .args(["-icount", icount]);
        for p in &ports {
            command
                .arg("-serial")
                .arg(format!("tcp:127.0.0.1:{p},server=on,wait=on,nodelay=on"));
        }
        let child = command
            .arg("-kernel")
            .arg(firmware)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                fail(format!(
                    "cannot start qemu-system-arm (install Debian's qemu-system-arm): {e}"
                ))
            })?;
        let mut guard = Self { child, port };
        let mut streams = Vec::new();
        for &port in &ports {
            streams.push(guard.connect(port)?);
        }
        Ok((guard, streams))
    }

    /// Connects to QEMU's serial port `port`, waiting up to 10 s for it to listen.
    fn connect(&mut self, port: u16) -> Result<TcpStream, QemuError> {
        let fail = |what: String| QemuError::Qemu(what);
        let guard = self;
        let start = Instant::now();
        loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(stream) => {
                    stream
                        .set_nodelay(true)
                        .map_err(|e| fail(format!("cannot set TCP_NODELAY: {e}")))?;
                    return Ok(stream);
                }
                Err(_) if start.elapsed() < Duration::from_secs(10) => {
                    let status = guard
                        .child
                        .try_wait()
                        .map_err(|e| fail(format!("cannot watch qemu-system-arm: {e}")))?;
                    if let Some(status) = status {
                        return Err(fail(format!("qemu-system-arm exited at start ({status})")));
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => {
                    return Err(fail(format!(
                        "cannot connect to QEMU's serial port {port}: {e}"
                    )))
                }
            }
        }
    }
}

impl Drop for EmulatedGripper {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// How long [`EmulatedGripper::boot_pty`] waits for QEMU to name its pseudo-terminal.
const PTY_ANNOUNCE_TIMEOUT: Duration = Duration::from_secs(10);

impl EmulatedGripper {
    /// Boots `firmware` under `qemu-system-arm -M netduinoplus2` with USART1 on a
    /// pseudo-terminal (`-serial pty`) and returns the terminal's path (`/dev/pts/N`): the
    /// gripper as a serial port, for the code path a real one takes (`run --port PATH`,
    /// `SerialLink`: termios, `poll`, `read` and `write` on a tty).
    ///
    /// QEMU names the terminal in a line `char device redirected to /dev/pts/N (label
    /// serial0)`, on stdout since QEMU 4 (on stderr before), so both are searched; both pipes
    /// stay drained afterwards, so that QEMU never blocks writing to them.
    ///
    /// Unlike [`EmulatedGripper::boot`], QEMU starts the CPU at once, and QEMU 7.2 behaves
    /// as follows (measured). What the firmware sends while no one has the terminal open is
    /// dropped; the first bytes read after the open start a whole frame (a frame leaves in a
    /// burst of microseconds, so a cut one is possible but rare). Output flows at once after
    /// the open, but QEMU starts reading what the host sends only when its once-a-second
    /// reconnect poll notices the open, so the host's first requests wait up to about 1 s:
    /// the handshake, repeating its requests every 100 ms within its 2 s timeout, absorbs it.
    /// Once the terminal is open it must be read: about 19 KiB queue in the kernel, then QEMU
    /// stalls the whole guest, its clock and its watchdog included, until the reader catches
    /// up (a real UART would drop the bytes instead). QEMU's USART does not model the baud
    /// rate: bytes pass as fast as both sides move them, and the terminal's baud setting is
    /// accepted and ignored.
    pub fn boot_pty(firmware: &Path) -> Result<(Self, PathBuf), QemuError> {
        let fail = |what: String| QemuError::Qemu(what);
        if !firmware.is_file() {
            return Err(QemuError::NoFirmware {
                combo: "the image given".to_string(),
                looked: firmware.display().to_string(),
            });
        }
        let mut child = Command::new("qemu-system-arm")
            .args(["-M", "netduinoplus2", "-nographic", "-monitor", "none"])
            .args(["-icount", "shift=3"])
            .args(["-serial", "pty", "-kernel"])
            .arg(firmware)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                fail(format!(
                    "cannot start qemu-system-arm (install Debian's qemu-system-arm): {e}"
                ))
            })?;
        let (lines_tx, lines) = std::sync::mpsc::channel::<String>();
        let stdout = child.stdout.take();
        let stderr = child.stderr.take();
        let mut guard = Self { child, port: 0 };
        forward_lines("stdout", stdout, &lines_tx)?;
        forward_lines("stderr", stderr, &lines_tx)?;
        drop(lines_tx);
        // The last lines QEMU printed, for the error message if it never names the terminal.
        let mut said: Vec<String> = Vec::new();
        let said_text = |said: &[String]| match said {
            [] => "it printed nothing".to_string(),
            lines => format!("it printed: {}", lines.join(" | ")),
        };
        let start = Instant::now();
        loop {
            let left = PTY_ANNOUNCE_TIMEOUT.saturating_sub(start.elapsed());
            match lines.recv_timeout(left) {
                Ok(line) => {
                    if let Some(path) = announced_pty(&line) {
                        return Ok((guard, path));
                    }
                    if said.len() == 8 {
                        said.remove(0);
                    }
                    said.push(line.trim_end().to_string());
                }
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    return Err(fail(format!(
                        "qemu-system-arm did not name its pseudo-terminal within {} s; {}",
                        PTY_ANNOUNCE_TIMEOUT.as_secs(),
                        said_text(&said)
                    )));
                }
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    // Both pipes closed: QEMU is gone or going; give it a moment to exit (the
                    // guard kills it if it does not).
                    let closed = Instant::now();
                    let status = loop {
                        let status = guard
                            .child
                            .try_wait()
                            .map_err(|e| fail(format!("cannot watch qemu-system-arm: {e}")))?;
                        match status {
                            Some(status) => break status.to_string(),
                            None if closed.elapsed() < Duration::from_secs(2) => {
                                std::thread::sleep(Duration::from_millis(20));
                            }
                            None => break "still running, its output closed".to_string(),
                        }
                    };
                    return Err(fail(format!(
                        "qemu-system-arm stopped ({status}) before naming its pseudo-terminal; {}",
                        said_text(&said)
                    )));
                }
            }
        }
    }
}

/// Starts a thread that sends each line of QEMU's `name` pipe to `lines` (lossily decoded)
/// and then keeps reading to the end even when no one listens any more, so that QEMU never
/// blocks on a full pipe.
fn forward_lines<R: Read + Send + 'static>(
    name: &str,
    pipe: Option<R>,
    lines: &std::sync::mpsc::Sender<String>,
) -> Result<(), QemuError> {
    let pipe =
        pipe.ok_or_else(|| QemuError::Qemu(format!("qemu-system-arm has no {name} pipe")))?;
    let lines = lines.clone();
    std::thread::Builder::new()
        .name(format!("qemu-{name}"))
        .spawn(move || {
            let mut reader = BufReader::new(pipe);
            let mut line = Vec::new();
            loop {
                line.clear();
                match reader.read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {
                        // A closed receiver only means the terminal was found (or the boot
                        // failed): keep draining.
                        let _ = lines.send(String::from_utf8_lossy(&line).into_owned());
                    }
                }
            }
        })
        // Detached: the thread ends when QEMU exits and its pipe closes.
        .map(drop)
        .map_err(|e| QemuError::Qemu(format!("cannot start a thread to read QEMU's {name}: {e}")))
}

/// The terminal path in QEMU's `char device redirected to PATH (label LABEL)` line.
fn announced_pty(line: &str) -> Option<PathBuf> {
    let (_, rest) = line.split_once("char device redirected to ")?;
    rest.split_whitespace().next().map(PathBuf::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pty_path_is_read_from_qemus_announcement() {
        assert_eq!(
            announced_pty("char device redirected to /dev/pts/7 (label serial0)\n"),
            Some(PathBuf::from("/dev/pts/7"))
        );
        assert_eq!(announced_pty("qemu-system-arm: warning: something\n"), None);
        assert_eq!(announced_pty("char device redirected to \n"), None);
    }
}
