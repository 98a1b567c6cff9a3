//! The STM32 gripper of the paper's rig (section 5.A), for real: an STM32 reads the force
//! sensor and the encoder at 1 kHz and runs the motor's velocity loop; the host reads F and x
//! at 100 Hz, runs estimator and controller, and sends commands.
//!
//! The main design decision: **one crate for both ends of the wire.** The protocol
//! ([`protocol`], [`frame`]), the firmware's logic ([`firmware`]) and its emulated board
//! ([`emulation`]) are `no_std` and compile into the firmware binary (`firmware/`, target
//! thumbv7em-none-eabihf) unchanged; with `std` (the default) the crate adds the host driver
//! ([`host::Stm32Gripper`], a [`adaptigrip_core::Plant`]) and the links it runs over
//! ([`link`]). Host and firmware therefore cannot disagree on a message layout, and the
//! firmware's supervision (watchdog, force limit) is tested on the host before it is flashed.
//!
//! Two modes: in host mode the host sends a velocity command every period; in split mode it
//! sends the target force and its stiffness estimate, and the firmware runs the same
//! stiffness-scaled PI (`adaptigrip-controllers`, no_std) at 1 kHz.
//!
//! Porting to another board or force sensor: implement [`firmware::Board`] (three
//! conversions: ADC counts to newtons, encoder counts to millimetres, duty to the PWM compare
//! register) and call [`firmware::Firmware::tick`] from a 1 kHz timer; see
//! `firmware/README.md`.
#![cfg_attr(not(feature = "std"), no_std)]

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
