//! Byte links between host and gripper: the trait the host driver talks through, its
//! implementations for a TCP socket (QEMU's serial port) and a serial port, an in-memory link
//! to the firmware core stepped in simulated time, and fault injection.

use crate::emulation::EmulatedBoard;
use crate::firmware::Firmware;
use adaptigrip_core::{Controller, StiffnessEstimator};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::{self, Read, Write};
use std::time::Duration;

/// A bidirectional byte stream with a receive timeout.
pub trait ByteLink {
    /// Sends all of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Receives what is available, waiting at most `timeout` for the first byte; `Ok(0)`
    /// when nothing came.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
}

impl<L: ByteLink + ?Sized> ByteLink for Box<L> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        (**self).send(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        (**self).recv(buf, timeout)
    }
}

/// A borrowed link: the caller keeps it after the driver is done (to reconnect to a device
/// whose onboard run goes on, for one).
impl<L: ByteLink + ?Sized> ByteLink for &mut L {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        (**self).send(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        (**self).recv(buf, timeout)
    }
}

/// A TCP connection, e.g. to QEMU's `-serial tcp:...` port.
impl ByteLink for std::net::TcpStream {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.write_all(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let timeout = Some(timeout.max(Duration::from_micros(100)));
        if self.read_timeout()? != timeout {
            self.set_read_timeout(timeout)?;
        }
        match self.read(buf) {
            Ok(0) => Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the gripper closed the connection",
            )),
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }
}

/// How long [`SerialLink::send`] waits for the port to take its bytes: far longer than a
/// USB-UART's buffer is ever full for at 100 commands per second, and shorter than the host's
/// link timeout, so a port that stopped draining is reported, not waited on.
#[cfg(feature = "serial")]
pub const SERIAL_SEND_TIMEOUT: Duration = Duration::from_millis(100);

/// A serial port (the real gripper's USB-UART).
#[cfg(feature = "serial")]
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
    path: String,
}

#[cfg(feature = "serial")]
impl SerialLink {
    /// Opens `path` at `baud` (8N1, raw).
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        let port = serialport::new(path, baud)
            .timeout(SERIAL_SEND_TIMEOUT)
            .open()
            .map_err(|e| io::Error::other(format!("cannot open serial port {path}: {e}")))?;
        Ok(Self {
            port,
            path: path.to_string(),
        })
    }

    /// `e` from `doing` on the port, with the port named; a hang-up (the port's other end
    /// closed: the gripper unplugged, or the emulator gone) reads as the end of the stream.
    fn port_error(&self, doing: &str, e: io::Error) -> io::Error {
        if e.kind() == io::ErrorKind::BrokenPipe {
            io::Error::new(
                io::ErrorKind::UnexpectedEof,
                format!(
                    "serial port {} hung up (the gripper was unplugged or its emulator exited)",
                    self.path
                ),
            )
        } else {
            io::Error::new(
                e.kind(),
                format!("cannot {doing} serial port {}: {e}", self.path),
            )
        }
    }
}

#[cfg(feature = "serial")]
impl ByteLink for SerialLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        // The port has a single timeout, for reads and writes alike: without this the write
        // would wait only as long as the last `recv` was allowed (as little as 100 µs) and fail
        // half-written whenever the port's buffer is full for a moment.
        self.port
            .set_timeout(SERIAL_SEND_TIMEOUT)
            .map_err(io::Error::other)?;
        let written = self.port.write_all(bytes);
        written.map_err(|e| self.port_error("write to", e))
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.port
            .set_timeout(timeout.max(Duration::from_micros(100)))
            .map_err(io::Error::other)?;
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) => Err(self.port_error("read from", e)),
        }
    }
}

/// The firmware core on an emulated board, in simulated time: each `recv` with nothing queued
/// advances the firmware by one 1 ms tick, so a host reading at 100 Hz sees 10 ticks per
/// telemetry record, in lockstep and reproducibly. `go_silent` makes the device stop talking
/// (for link-loss tests).
pub struct EmulatedLink<E: StiffnessEstimator, C: Controller> {
    firmware: Firmware<EmulatedBoard, E, C>,
    now_us: u64,
    silent: bool,
}

impl<E: StiffnessEstimator, C: Controller> EmulatedLink<E, C> {
    /// A link to `firmware`, at device time 0.
    pub fn new(firmware: Firmware<EmulatedBoard, E, C>) -> Self {
        Self {
            firmware,
            now_us: 0,
            silent: false,
        }
    }

    /// The firmware (to inspect the emulated object).
    pub fn firmware(&self) -> &Firmware<EmulatedBoard, E, C> {
        &self.firmware
    }

    /// Device time, in µs.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// From now on the device sends nothing (its UART is cut).
    pub fn go_silent(&mut self) {
        self.silent = true;
    }

    /// Runs the device for `duration` of device time with no host on the link: what it
    /// sends meanwhile is lost, as a UART's bytes are with nothing plugged in.
    pub fn run_unattended(&mut self, duration: Duration) {
        for _ in 0..duration.as_millis() {
            self.now_us += 1000;
            self.firmware.tick(self.now_us);
            while self.firmware.pop_tx().is_some() {}
        }
    }
}

impl<E: StiffnessEstimator, C: Controller> ByteLink for EmulatedLink<E, C> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        for &b in bytes {
            self.firmware.receive(b);
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let ticks = (timeout.as_micros() / 1000).max(1);
        for _ in 0..ticks {
            let mut n = 0;
            while n < buf.len() {
                match self.firmware.pop_tx() {
                    Some(b) => {
                        if !self.silent {
                            buf[n] = b;
                            n += 1;
                        }
                    }
                    None => break,
                }
            }
            if n > 0 {
                return Ok(n);
            }
            self.now_us += 1000;
            self.firmware.tick(self.now_us);
        }
        Ok(0)
    }
}

/// Counts of injected faults.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InjectedFaults {
    /// Bytes corrupted on the way to the device.
    pub corrupted_to_device: u64,
    /// Bytes corrupted on the way to the host.
    pub corrupted_to_host: u64,
}

/// Fault injection for link-loss tests: a link that stops hearing the device once
/// `after_bytes` have come from it (a cable cut on the device's transmit side), while the
/// host's bytes still go out, so a `Stop` the host sent would still reach the device. A
/// `recv` after that waits its whole timeout for nothing (an emulated device, which ticks
/// only when read, stands still meanwhile).
///
/// ```
/// use adaptigrip_hw_stm32::link::{ByteLink, GoesDeaf};
/// use std::time::Duration;
/// struct Chatty;
/// impl ByteLink for Chatty {
///     fn send(&mut self, _: &[u8]) -> std::io::Result<()> { Ok(()) }
///     fn recv(&mut self, buf: &mut [u8], _: Duration) -> std::io::Result<usize> { buf[0] = 7; Ok(1) }
/// }
/// let mut link = GoesDeaf::new(Chatty, 1);
/// let mut buf = [0u8; 4];
/// assert_eq!(link.recv(&mut buf, Duration::ZERO).unwrap(), 1);
/// assert_eq!(link.recv(&mut buf, Duration::ZERO).unwrap(), 0);
/// ```
pub struct GoesDeaf<L> {
    inner: L,
    after_bytes: usize,
    received: usize,
}

impl<L: ByteLink> GoesDeaf<L> {
    /// `inner`, deaf once `after_bytes` were received.
    pub fn new(inner: L, after_bytes: usize) -> Self {
        Self {
            inner,
            after_bytes,
            received: 0,
        }
    }
}

impl<L: ByteLink> ByteLink for GoesDeaf<L> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.send(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if self.received >= self.after_bytes {
            std::thread::sleep(timeout);
            return Ok(0);
        }
        let n = self.inner.recv(buf, timeout)?;
        self.received += n;
        Ok(n)
    }
}

/// Corrupts each byte, in both directions, with probability `rate` (one random bit flipped),
/// from a seeded generator: `--fault-corrupt RATE`.
pub struct CorruptingLink<L> {
    inner: L,
    rate: f64,
    rng: ChaCha8Rng,
    counts: InjectedFaults,
    scratch: Vec<u8>,
}

impl<L: ByteLink> CorruptingLink<L> {
    /// Wraps `inner`; `rate` must be in [0, 1].
    pub fn new(inner: L, rate: f64, seed: u64) -> io::Result<Self> {
        if !(rate.is_finite() && (0.0..=1.0).contains(&rate)) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("corruption rate must be in [0, 1], got {rate}"),
            ));
        }
        Ok(Self {
            inner,
            rate,
            rng: ChaCha8Rng::seed_from_u64(seed),
            counts: InjectedFaults::default(),
            scratch: Vec::new(),
        })
    }

    /// What was injected so far.
    pub fn injected(&self) -> InjectedFaults {
        self.counts
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }

    fn corrupt(rng: &mut ChaCha8Rng, rate: f64, bytes: &mut [u8]) -> u64 {
        let mut n = 0;
        for b in bytes {
            if rate > 0.0 && rng.random::<f64>() < rate {
                *b ^= 1 << rng.random_range(0..8u32);
                n += 1;
            }
        }
        n
    }
}

impl<L: ByteLink> ByteLink for CorruptingLink<L> {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.scratch.clear();
        self.scratch.extend_from_slice(bytes);
        self.counts.corrupted_to_device +=
            Self::corrupt(&mut self.rng, self.rate, &mut self.scratch);
        self.inner.send(&self.scratch)
    }

    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let n = self.inner.recv(buf, timeout)?;
        self.counts.corrupted_to_host += Self::corrupt(&mut self.rng, self.rate, &mut buf[..n]);
        Ok(n)
    }
}

#[cfg(all(test, feature = "serial", target_os = "linux"))]
mod serial_tests {
    use super::*;
    use serialport::SerialPort;

    /// A pseudo-terminal pair: the master (the "device" end) and the path of the slave, with
    /// the pair's own slave handle closed so that [`SerialLink::open`] is its only user.
    fn pty() -> (serialport::TTYPort, String) {
        let (master, slave) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
        let path = slave.name().expect("the slave's path");
        drop(slave);
        (master, path)
    }

    #[test]
    fn bytes_pass_both_ways_and_an_empty_wait_is_no_error() {
        let (mut master, path) = pty();
        let mut link = SerialLink::open(&path, 115_200).unwrap();
        let mut buf = [0u8; 16];
        assert_eq!(link.recv(&mut buf, Duration::from_millis(5)).unwrap(), 0);
        // Raw mode: CR, LF, ^C and zero bytes pass unchanged.
        let bytes = [0x00, 0x0d, 0x0a, 0x03, 0x11, 0x13, 0xff];
        link.send(&bytes).unwrap();
        let mut got = [0u8; 7];
        master.read_exact(&mut got).unwrap();
        assert_eq!(got, bytes);
        master.write_all(&bytes).unwrap();
        let mut got = Vec::new();
        while got.len() < bytes.len() {
            let n = link.recv(&mut buf, Duration::from_millis(500)).unwrap();
            assert!(n > 0, "nothing came back after {got:?}");
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, bytes);
    }

    #[test]
    fn a_send_waits_for_a_full_port_longer_than_the_last_receive_did() {
        let (mut master, path) = pty();
        let mut link = SerialLink::open(&path, 115_200).unwrap();
        // Fill the port's buffers (about 19 KiB on Linux) a byte at a time, until a send
        // times out: no one reads the master yet.
        let mut queued = 0;
        while link.send(&[0x55]).is_ok() {
            queued += 1;
            assert!(queued < 1 << 24, "the port never filled");
        }
        // The shortest receive wait there is, then a send to the full port: it must wait for
        // the reader, which starts 10 ms later, not give up after the receive's 100 µs.
        let mut buf = [0u8; 16];
        assert_eq!(link.recv(&mut buf, Duration::ZERO).unwrap(), 0);
        let reader = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(10));
            master.set_timeout(Duration::from_secs(5)).unwrap();
            let mut got = Vec::new();
            let mut chunk = [0u8; 4096];
            while got.len() < queued + 3 {
                let n = master.read(&mut chunk).unwrap();
                got.extend_from_slice(&chunk[..n]);
            }
            got
        });
        link.send(&[1, 2, 3]).unwrap();
        let got = reader.join().unwrap();
        assert_eq!(got.len(), queued + 3);
        assert_eq!(got[queued..], [1, 2, 3]);
    }

    #[test]
    fn a_hang_up_is_reported_as_the_end_of_the_stream() {
        let (master, path) = pty();
        let mut link = SerialLink::open(&path, 115_200).unwrap();
        drop(master);
        let mut buf = [0u8; 16];
        let e = link.recv(&mut buf, Duration::from_millis(50)).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::UnexpectedEof, "{e}");
        assert!(e.to_string().contains(&path), "{e}");
    }
}
