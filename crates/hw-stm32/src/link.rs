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

/// A serial port (the real gripper's USB-UART).
#[cfg(feature = "serial")]
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
}

#[cfg(feature = "serial")]
impl SerialLink {
    /// Opens `path` at `baud` (8N1).
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(10))
            .open()
            .map_err(|e| io::Error::other(format!("cannot open serial port {path}: {e}")))?;
        Ok(Self { port })
    }
}

#[cfg(feature = "serial")]
impl ByteLink for SerialLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.port
            .set_timeout(timeout.max(Duration::from_micros(100)))
            .map_err(io::Error::other)?;
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) => Err(e),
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
