//! # adaptigrip-core
//!
//! The vocabulary every other adaptigrip crate speaks: what a measurement is ([`Sample`]),
//! what a force target is ([`Target`], [`Reference`]), the three roles of a force-tracking
//! loop ([`Plant`], [`StiffnessEstimator`], [`Controller`]), the loop itself
//! ([`ClosedLoop`]), the paper's tracking metrics ([`metrics`]) and the sensor-lag model the
//! simulated sensor and the lag-aware parts share ([`lag`]) and the finger's velocity loop
//! the firmware and the simulated plant share ([`velocity_loop`]). The stability analysis of the
//! stiffness-scaled PI loop is a crate of its own, `adaptigrip-stability`.
//!
//! The main design decision: the loop is three calls per control period
//! (`estimator.update`, `controller.update`, `plant.actuate`) over plain `f64` values whose
//! unit is in the name (`force_n`, `position_mm`, `stiffness_n_per_mm`, `velocity_mm_s`).
//! There are no ports, contexts or string-keyed maps, so the same code runs in a simulation,
//! against a gripper over a serial link, and inside the `no_std` firmware.
//!
//! This crate knows no concrete estimator, controller or plant. It builds without `std`
//! (`default-features = false`); the `alloc` feature adds traces, metrics and grids.
//!
//! ```
//! use adaptigrip_core::{Sample, StiffnessEstimator};
//!
//! /// An estimator that always answers 2 N/mm.
//! struct Two;
//! impl StiffnessEstimator for Two {
//!     fn update(&mut self, _sample: &Sample) -> f64 { 2.0 }
//!     fn reset(&mut self) {}
//! }
//! assert_eq!(Two.update(&Sample::new(0.0, 1.0, 0.5)), 2.0);
//! ```
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

mod closed_loop;
mod error;
pub mod lag;
#[cfg(feature = "alloc")]
pub mod metrics;
pub mod reference;
mod sample;
mod traits;
pub mod velocity_loop;

#[cfg(feature = "alloc")]
pub use closed_loop::Trace;
pub use closed_loop::{
    Approach, ApproachSettings, ClosedLoop, Estimate, LoopSettings, RunSummary, StepRecord,
    MAX_PREVIEW_STEPS, MAX_RUN_STEPS,
};
pub use error::{LoopError, PlantError, SettingError};
pub use reference::{CoulombPlanner, Reference, Sine, Step, Trapezoid};
pub use sample::{Sample, Target};
pub use traits::{Controller, Plant, RemoteController, StiffnessEstimator};

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
