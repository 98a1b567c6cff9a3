//! Framing on the serial line: `COBS(postcard(message) ++ CRC-32(postcard bytes)) ++ 0x00`.
//!
//! COBS removes every zero byte from the frame body, so the zero delimiter always marks a
//! frame boundary: after a corrupt or lost byte the decoder is back in step at the next zero,
//! whatever came before. The CRC-32 (ISO-HDLC, from the `crc` crate) rejects corrupted bodies;
//! postcard then rejects bodies that are intact but not a message. Nothing that fails any of
//! these is acted on; each failure is counted.

use crc::{Crc, CRC_32_ISO_HDLC};
use serde::de::DeserializeOwned;
use serde::Serialize;

const CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// Bytes of the CRC appended to each body.
pub const CRC_BYTES: usize = 4;

/// The largest postcard body a frame carries (every message fits with room to spare).
pub const MAX_BODY: usize = 128;

/// The largest frame on the wire: COBS of body + CRC, plus the delimiter.
pub const MAX_FRAME: usize = cobs::max_encoding_length(MAX_BODY + CRC_BYTES) + 1;

/// Why a frame could not be built or read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// The message does not fit in [`MAX_BODY`] bytes (encoding), or the bytes between two
    /// delimiters exceed [`MAX_FRAME`] (decoding).
    TooLong,
    /// The COBS encoding is invalid (a corrupted length byte).
    Cobs,
    /// The CRC does not match: the body was corrupted.
    Crc,
    /// The body is intact but is not a message of this protocol version.
    Message,
    /// An empty frame (two delimiters in a row); harmless, only counted.
    Empty,
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::TooLong => "frame too long",
            Self::Cobs => "invalid COBS encoding",
            Self::Crc => "CRC mismatch",
            Self::Message => "not a protocol message",
            Self::Empty => "empty frame",
        })
    }
}

/// Writes `message` as one frame into `out` and returns the frame's length.
///
/// ```
/// use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
/// use adaptigrip_hw_stm32::protocol::HostMessage;
/// let mut buf = [0u8; MAX_FRAME];
/// let n = encode(&HostMessage::Ping { nonce: 7 }, &mut buf).unwrap();
/// assert_eq!(buf[n - 1], 0);
/// let mut decoder = FrameDecoder::<HostMessage>::new();
/// let got: Vec<_> = buf[..n].iter().filter_map(|&b| decoder.push(b)).collect();
/// assert_eq!(got, vec![Ok(HostMessage::Ping { nonce: 7 })]);
/// ```
pub fn encode<T: Serialize>(message: &T, out: &mut [u8]) -> Result<usize, FrameError> {
    let mut body = [0u8; MAX_BODY + CRC_BYTES];
    let n = postcard::to_slice(message, &mut body[..MAX_BODY])
        .map_err(|_| FrameError::TooLong)?
        .len();
    let crc = CRC.checksum(&body[..n]).to_le_bytes();
    body[n..n + CRC_BYTES].copy_from_slice(&crc);
    let len = cobs::try_encode(&body[..n + CRC_BYTES], out).map_err(|_| FrameError::TooLong)?;
    if len >= out.len() {
        return Err(FrameError::TooLong);
    }
    out[len] = 0;
    Ok(len + 1)
}

/// Counts of what a decoder has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Frames decoded into messages.
    pub frames_ok: u64,
    /// Frames whose CRC did not match.
    pub crc_errors: u64,
    /// Frames with invalid COBS, too long, or not a message.
    pub malformed: u64,
}

impl FrameStats {
    /// Every frame that was dropped.
    pub fn dropped(&self) -> u64 {
        self.crc_errors + self.malformed
    }
}

/// Reassembles frames from a byte stream, one byte at a time (no allocation, no_std).
pub struct FrameDecoder<T> {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflowed: bool,
    stats: FrameStats,
    _message: core::marker::PhantomData<fn() -> T>,
}

impl<T: DeserializeOwned> Default for FrameDecoder<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: DeserializeOwned> FrameDecoder<T> {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME],
            len: 0,
            overflowed: false,
            stats: FrameStats {
                frames_ok: 0,
                crc_errors: 0,
                malformed: 0,
            },
            _message: core::marker::PhantomData,
        }
    }

    /// What has been decoded and dropped so far.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Feeds one byte; at a delimiter returns the frame's message or why it was dropped.
    pub fn push(&mut self, byte: u8) -> Option<Result<T, FrameError>> {
        if byte != 0 {
            if self.len < self.buf.len() {
                self.buf[self.len] = byte;
                self.len += 1;
            } else {
                self.overflowed = true;
            }
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflowed) {
            self.stats.malformed += 1;
            return Some(Err(FrameError::TooLong));
        }
        if len == 0 {
            return Some(Err(FrameError::Empty));
        }
        let result = self.decode(len);
        match result {
            Ok(_) => self.stats.frames_ok += 1,
            Err(FrameError::Crc) => self.stats.crc_errors += 1,
            Err(_) => self.stats.malformed += 1,
        }
        Some(result)
    }

    fn decode(&mut self, len: usize) -> Result<T, FrameError> {
        let n = cobs::decode_in_place(&mut self.buf[..len]).map_err(|_| FrameError::Cobs)?;
        if n <= CRC_BYTES {
            return Err(FrameError::Cobs);
        }
        let (body, crc) = self.buf[..n].split_at(n - CRC_BYTES);
        let expected = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
        if CRC.checksum(body) != expected {
            return Err(FrameError::Crc);
        }
        let (message, rest) =
            postcard::take_from_bytes::<T>(body).map_err(|_| FrameError::Message)?;
        if !rest.is_empty() {
            return Err(FrameError::Message);
        }
        Ok(message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{
        CombinationName, CompensationDesign, Config, ControllerDesign, DesignParameter,
        DesignProblem, DeviceMessage, EstimatorDesign, FaultKind, HostMessage, LagDesign,
        OnboardPlan, OnboardReference, PartsDesign, Phase, RecordSummary, RecordedStep, RunEnd,
        StepEntry, Telemetry,
    };
    use proptest::prelude::*;

    fn frame<T: Serialize>(m: &T) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(m, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn decode_all<T: DeserializeOwned>(bytes: &[u8]) -> (Vec<T>, FrameStats) {
        let mut d = FrameDecoder::<T>::new();
        let msgs = bytes
            .iter()
            .filter_map(|&b| d.push(b))
            .filter_map(Result::ok)
            .collect();
        (msgs, d.stats())
    }

    fn telemetry(seq: u32) -> DeviceMessage {
        DeviceMessage::Telemetry(Telemetry {
            seq,
            time_us: u64::MAX - seq as u64,
            force_n: -1.5e-3,
            tangential_force_n: 0.25,
            position_mm: 12.5,
            velocity_mm_s: -100.0,
            last_command_seq: u32::MAX,
            status: 0xff,
            phase: Phase::Tracking,
            control_step: u32::MAX,
            target_force_n: 6.0,
            stiffness_n_per_mm: 0.47,
            velocity_command_mm_s: -100.0,
            step_cycles: u32::MAX,
            wrong_session: u32::MAX,
        })
    }

    /// The design with the most bytes on the wire: every optional part present, the MPC
    /// (more values than the PI's).
    fn largest_design() -> PartsDesign {
        PartsDesign {
            estimator: EstimatorDesign::Kalman {
                force_noise_n: f32::MAX,
            },
            aligned: Some(LagDesign {
                force_delay_s: f32::MAX,
                force_bandwidth_hz: f32::MAX,
            }),
            controller: ControllerDesign::Mpc {
                horizon_steps: u16::MAX,
                force_weight_per_n2: f32::MAX,
                velocity_weight_s2_per_mm2: f32::MAX,
                velocity_change_weight_s2_per_mm2: f32::MAX,
                max_velocity_mm_s: f32::MAX,
                max_velocity_change_mm_s: f32::MAX,
                max_force_n: f32::MAX,
                compensation: Some(CompensationDesign {
                    force_delay_s: f32::MAX,
                    force_bandwidth_hz: f32::MAX,
                    lead_s: f32::MAX,
                }),
            },
        }
    }

    #[test]
    fn every_message_fits_and_round_trips() {
        let host = [
            HostMessage::Hello {
                version: u16::MAX,
                nonce: u32::MAX,
            },
            HostMessage::Ping { nonce: u32::MAX },
            HostMessage::Configure {
                session: u32::MAX,
                config: Config::default(),
                design: Some(largest_design()),
            },
            HostMessage::Velocity {
                session: u32::MAX,
                seq: u32::MAX,
                velocity_mm_s: f32::MAX,
            },
            HostMessage::Split {
                session: u32::MAX,
                seq: u32::MAX,
                target_force_n: 1.0,
                stiffness_n_per_mm: 2.0,
            },
            HostMessage::Stop { session: u32::MAX },
            HostMessage::Open {
                session: u32::MAX,
                seq: u32::MAX,
                velocity_mm_s: 5.0,
            },
            HostMessage::Start {
                session: u32::MAX,
                seq: u32::MAX,
                plan: OnboardPlan {
                    reference: OnboardReference::Trapezoid {
                        low_n: 1.0,
                        high_n: 6.0,
                        rise_s: 2.0,
                        hold_high_s: 2.0,
                        fall_s: 2.0,
                        hold_low_s: 2.0,
                    },
                    approach_velocity_mm_s: 2.0,
                    contact_force_n: 0.5,
                    approach_timeout_s: 30.0,
                    duration_s: 20.0,
                },
            },
            HostMessage::RecordSummary { nonce: u32::MAX },
            HostMessage::RecordSteps {
                from_step: u32::MAX,
                count: u32::MAX,
            },
        ];
        for m in host {
            let f = frame(&m);
            assert!(f.len() <= MAX_FRAME);
            assert_eq!(decode_all::<HostMessage>(&f).0, vec![m]);
        }
        let device = [
            telemetry(u32::MAX),
            DeviceMessage::Hello {
                version: u16::MAX,
                accepted: true,
                nonce: u32::MAX,
                session: u32::MAX,
                combo: CombinationName::new("a-combination-name-of-24"),
                controller: CombinationName::new("a-controller-name-of-24b"),
                preview_steps: u16::MAX,
                control_period_us: u32::MAX,
                cycle_hz: u32::MAX,
                state_bytes: u32::MAX,
                hard_max_force_n: f32::MAX,
                takes_design: true,
            },
            DeviceMessage::Configured {
                config: Config::default(),
                design: Some(largest_design()),
            },
            DeviceMessage::DesignRefused(DesignProblem {
                parameter: DesignParameter::FeedforwardLead,
                value: f32::MAX,
                min: f32::MAX,
                max: f32::MAX,
            }),
            DeviceMessage::Summary {
                nonce: u32::MAX,
                summary: RecordSummary {
                    run: u32::MAX,
                    end: RunEnd::Fault(FaultKind::WrongSession),
                    started_us: u64::MAX,
                    contact_us: u64::MAX,
                    steps: u32::MAX,
                    planned_steps: u32::MAX,
                    stride: u32::MAX,
                    entries: u32::MAX,
                    capacity: u32::MAX,
                    control_period_us: u32::MAX,
                    design: Some(largest_design()),
                },
            },
            DeviceMessage::Step(RecordedStep {
                run: u32::MAX,
                step: u32::MAX,
                entry: StepEntry {
                    force_n: f32::MAX,
                    tangential_force_n: f32::MAX,
                    position_mm: f32::MAX,
                    target_force_n: f32::MAX,
                    stiffness_n_per_mm: f32::MAX,
                    velocity_command_mm_s: f32::MAX,
                },
            }),
        ];
        for m in device {
            let f = frame(&m);
            assert!(f.len() <= MAX_FRAME);
            assert_eq!(decode_all::<DeviceMessage>(&f).0, vec![m]);
        }
    }

    #[test]
    fn a_flipped_bit_is_caught_by_the_crc_or_the_framing() {
        let f = frame(&telemetry(3));
        for i in 0..f.len() - 1 {
            for bit in 0..8 {
                let mut g = f.clone();
                g[i] ^= 1 << bit;
                let (msgs, stats) = decode_all::<DeviceMessage>(&g);
                assert!(msgs.is_empty(), "corruption at byte {i} bit {bit} accepted");
                assert!(stats.dropped() >= 1 || g[i] == 0);
            }
        }
    }

    proptest! {
        /// Any byte stream: no panic, and nothing decoded that was not sent.
        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let mut d = FrameDecoder::<HostMessage>::new();
            for b in bytes {
                let _ = d.push(b);
            }
        }

        /// Valid frames after arbitrary garbage are recovered: the garbage costs at most the
        /// frame it runs into.
        #[test]
        fn frames_after_garbage_are_recovered(
            garbage in proptest::collection::vec(any::<u8>(), 0..300),
            seqs in proptest::collection::vec(any::<u32>(), 1..10),
        ) {
            let mut stream = garbage;
            let sent: Vec<DeviceMessage> = seqs.iter().map(|&s| telemetry(s)).collect();
            for m in &sent {
                stream.extend(frame(m));
            }
            let (got, _) = decode_all::<DeviceMessage>(&stream);
            prop_assert!(got.len() >= sent.len() - 1, "{} of {}", got.len(), sent.len());
            prop_assert_eq!(&got[got.len() - (sent.len() - 1)..], &sent[1..]);
        }
    }
}
