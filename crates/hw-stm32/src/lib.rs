//! The STM32 gripper of the paper's rig (section 5.A), for real: an STM32 reads the force
//! sensor and the encoder at 1 kHz and runs the motor's velocity loop; the estimator and the
//! controller run on the host, split across host and device, or on the device alone.
//!
//! The main design decision: **one crate for both ends of the wire.** The protocol
//! ([`protocol`], [`frame`]), the firmware's logic ([`firmware`]) and its emulated board
//! ([`emulation`]) are `no_std` and compile into the firmware binary (`firmware/`, target
//! thumbv7em-none-eabihf) unchanged; with `std` (the default) the crate adds the host driver
//! ([`host::Stm32Gripper`], a [`adaptigrip_core::Plant`]) and the links it runs over
//! ([`link`]). Host and firmware therefore cannot disagree on a message layout, and the
//! firmware's supervision (watchdog, force limit) is tested on the host before it is flashed.
//!
//! Three modes, one loop: `Firmware<B, E, C>` runs any `no_std` estimator and controller
//! through `adaptigrip_core::ClosedLoop`'s step API, as the host does.
//! - **host**: the host runs both parts and sends a velocity command every period
//!   ([`runner::run_host`]);
//! - **split**: the host runs the estimator and sends F_d and k̂; the device runs its
//!   controller on the newest sample every control period ([`runner::run_split`]);
//! - **onboard**: the device runs both, from a plan (reference, approach and duration) the
//!   host sends, to its end with no host; it keeps a record of every step, and the host logs
//!   the telemetry and downloads what it missed ([`runner::run_onboard`]), or starts the run,
//!   leaves and downloads the record later ([`runner::start_onboard_detached`],
//!   [`runner::download_onboard`]).
//!
//! Telemetry carries the device's k̂, F_d and v_d, and the cycles of its control step, in
//! every mode.
//!
//! Porting to another board or force sensor: implement [`firmware::Board`] (three
//! conversions: ADC counts to newtons, encoder counts to millimetres, duty to the PWM compare
//! register) and call [`firmware::Firmware::tick`] from a 1 kHz timer; see
//! `firmware/README.md`.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod designed;
pub mod emulation;
pub mod firmware;
pub mod frame;
#[cfg(feature = "std")]
pub mod host;
#[cfg(feature = "std")]
pub mod link;
pub mod protocol;
#[cfg(feature = "std")]
pub mod qemu;
#[cfg(feature = "std")]
pub mod runner;
#[cfg(feature = "std")]
pub mod session;

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
