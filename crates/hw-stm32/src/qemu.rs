//! Booting the gripper's firmware binary under QEMU (`qemu-system-arm -M netduinoplus2`, an
//! STM32F405) with its USART1 on a local TCP socket: the emulated gripper `run --emulated`
//! and the end-to-end tests drive over a real serial byte stream.

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware file name `make firmware` builds.
pub const FIRMWARE_NAME: &str = "adaptigrip-firmware";

/// Where a checkout's `make firmware` puts the emulation build, relative to the checkout.
pub const CHECKOUT_FIRMWARE: &str =
    "crates/hw-stm32/firmware/target/thumbv7em-none-eabihf/release/adaptigrip-firmware";

/// Why the emulated gripper could not be started.
#[derive(Debug, thiserror::Error)]
pub enum QemuError {
    /// No firmware binary was found; the message says what to build and where it is looked for.
    #[error("no firmware binary found (looked at {looked}); build it in an adaptigrip checkout with `make firmware` and pass `--firmware PATH` or set ADAPTIGRIP_FIRMWARE to {CHECKOUT_FIRMWARE} of that checkout")]
    NoFirmware {
        /// The places searched, comma-separated.
        looked: String,
    },
    /// QEMU could not be started or connected to.
    #[error("{0}")]
    Qemu(String),
}

/// The firmware ELF to boot: `explicit` if given, else `$ADAPTIGRIP_FIRMWARE`, else
/// `adaptigrip-firmware` beside the running executable (where an installation puts it), else
/// the `make firmware` build of the checkout in the current directory. Nothing here depends
/// on where the crate's source was compiled.
pub fn find_firmware(explicit: Option<&Path>) -> Result<PathBuf, QemuError> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = explicit {
        candidates.push(p.to_path_buf());
    } else if let Some(p) = std::env::var_os("ADAPTIGRIP_FIRMWARE") {
        candidates.push(PathBuf::from(p));
    } else {
        if let Some(dir) = std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf))
        {
            candidates.push(dir.join(FIRMWARE_NAME));
        }
        candidates.push(PathBuf::from(CHECKOUT_FIRMWARE));
    }
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| QemuError::NoFirmware {
            looked: candidates
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// A QEMU process running the firmware; killed on drop.
pub struct EmulatedGripper {
    child: Child,
    /// The TCP port QEMU's USART1 listens on.
    pub port: u16,
}

impl EmulatedGripper {
    /// Boots `firmware` under `qemu-system-arm -M netduinoplus2` and connects to its serial
    /// port. QEMU waits for the connection before it starts the CPU, so no byte is lost;
    /// `nodelay` matters: QEMU writes the serial port a byte at a time, and Nagle's algorithm
    /// against the host's delayed ACKs would hold telemetry back by up to 40 ms.
    pub fn boot(firmware: &Path) -> Result<(Self, TcpStream), QemuError> {
        let fail = |what: String| QemuError::Qemu(what);
        if !firmware.is_file() {
            return Err(QemuError::NoFirmware {
                looked: firmware.display().to_string(),
            });
        }
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(|e| fail(format!("cannot find a free local TCP port: {e}")))?
            .port();
        let child = Command::new("qemu-system-arm")
            .args(["-M", "netduinoplus2", "-nographic", "-monitor", "none"])
            .arg("-serial")
            .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"))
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
        let start = Instant::now();
        loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(stream) => {
                    stream
                        .set_nodelay(true)
                        .map_err(|e| fail(format!("cannot set TCP_NODELAY: {e}")))?;
                    return Ok((guard, stream));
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
