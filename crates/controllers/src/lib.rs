//! # adaptigrip-controllers
//!
//! Force controllers behind [`adaptigrip_core::Controller`]:
//!
//! * [`StiffnessScaledPi`]: the paper's PI whose gains are divided by the stiffness estimate
//!   k̂ (section 4). It builds without `std`: the firmware runs it at 1 kHz in split mode.
//! * [`Mpc`] (feature `mpc`, on by default; needs `std`): model-predictive control over a
//!   previewed target, a sparse QP solved by clarabel every period, with velocity,
//!   velocity-change and force limits.
//! * [`ActiveSetMpc`]: the same MPC's QP solved by a dual active-set method in `f32`,
//!   without `std` or a heap: the MPC the firmware runs onboard.
//! * [`Mifren`]: the model-free fuzzy-rules emulated network the paper compares against,
//!   25 consequents adapted online; it ignores k̂.
//!
//! The main design decision: a controller is handed k̂ every period rather than owning an
//! estimator, so any estimator composes with any controller and the loop's stability
//! depends only on η = k̂/k (see `adaptigrip_stability`).
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

mod active_set_mpc;
mod excitation;
mod lag_compensated;
mod mifren;
#[cfg(feature = "mpc")]
mod mpc;
mod mpc_settings;
mod pi;

pub use active_set_mpc::{ActiveSetMpc, ACTIVE_SET_MAX_HORIZON_STEPS};
pub use excitation::{ExcitationSettings, Excited};
pub use lag_compensated::{CompensatedLag, LagCompensated};
pub use mifren::{Mifren, MifrenSettings};
#[cfg(feature = "mpc")]
pub use mpc::Mpc;
pub use mpc_settings::MpcSettings;
pub use pi::{PiSettings, StiffnessScaledPi, H2_I, H2_P};

/// A controller's setting error: core's [`SettingError`],
/// the one setting error of every part.
pub type ControllerError = adaptigrip_core::SettingError;

pub(crate) use adaptigrip_core::SettingError;

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
