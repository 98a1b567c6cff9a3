//! # adaptigrip
//!
//! Adaptive grasp-force tracking on objects whose mechanics are unknown, nonlinear and
//! time-varying: an online estimate k̂ of the object's *generalized stiffness* divides the
//! gains of a PI force controller, and the loop provably converges while k̂/k stays in
//! (0.634, 2.366).
//!
//! This facade re-exports the library crates, each behind the feature that needs it, so
//! that a library user pays only for what they use (the default feature `cli` is the
//! `adaptigrip` command line; turn the defaults off in a library):
//!
//! | module | crate | feature | what |
//! | --- | --- | --- | --- |
//! | [`core`] | `adaptigrip-core` | always | samples, the `Plant` / `StiffnessEstimator` / `Controller` traits, the closed loop and its step API, references, metrics (`no_std`) |
//! | [`stability`] | `adaptigrip-stability` | always | the stability analysis of the stiffness-scaled PI loop: the paper's interval, delayed and lagged measurements, H2 and lag-aware gains (`no_std` + `alloc`) |
//! | [`estimators`] | `adaptigrip-estimators` | always; `lstm` | LSM, Kalman filter, fixed, oracle; the LSTM residual estimator with `lstm` |
//! | [`controllers`] | `adaptigrip-controllers` | always; `mpc` | the stiffness-scaled PI, MiFREN; the MPC (clarabel) with `mpc` |
//! | [`plants`] | `adaptigrip-plants` | always | the generalized-stiffness model, physical object models, actuator, sensor, lift, scenario files, the built-in object library |
//! | `testing` | `adaptigrip-testing` | `testing` | proptest strategies and the convergence checker for your own parts |
//! | `sim` | `adaptigrip-sim` | `sim`; `parallel` | simulate, bench (Table I), grasp over built-in or your own parts |
//! | `report` | `adaptigrip-report` | `plots` | trace CSVs, SVG plots of runs and per-object comparisons, the `bench --out` directory, for your own results too |
//! | `recording` | `adaptigrip-recording` | `recording` | MCAP recordings of runs (one JSON-schema channel per signal group, the run clock as timestamps, the run's metadata), written and read back |
//! | `dataset` | `adaptigrip-dataset` | `dataset` | training and validation datasets for an estimator: open- and closed-loop grasps, numpy files |
//! | `hardware` | `adaptigrip-hw-stm32` | `hardware`; `serial` | the STM32 gripper: wire protocol, firmware core, host driver, QEMU boot, run report |
//! | `deploy` | `adaptigrip-deploy` | `deploy` | a `Combination` and a reference on the gripper, in host, split or onboard mode, over any link or under QEMU |
//!
//! ```toml
//! [dependencies]
//! adaptigrip = { version = "0.1", default-features = false, features = ["testing"] }
//! ```
//!
//! ```
//! use adaptigrip::core::{ClosedLoop, LoopSettings, Step};
//! use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
//! use adaptigrip::estimators::{Lsm, LsmSettings};
//! use adaptigrip::plants::{LinearObject, SimulatedPlant, SimulationSettings};
//!
//! let plant = SimulatedPlant::new(Box::new(LinearObject::new(0.5).unwrap()), SimulationSettings::default()).unwrap();
//! let estimator = Lsm::new(LsmSettings::default()).unwrap();
//! let controller = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
//! let target = Step { before_n: 1.0, after_n: 3.0, at_s: 1.0 };
//! let settings = LoopSettings { duration_s: 5.0, ..Default::default() };
//! let trace = ClosedLoop::new(plant, estimator, controller, target, settings).run().unwrap();
//! assert!((trace.records.last().unwrap().force_n - 3.0).abs() < 0.2);
//! ```
//!
//! The architecture and the design decisions are in `docs/architecture.md` of the
//! repository and in each crate's documentation.
#![warn(missing_docs)]

#[cfg(feature = "json")]
pub mod analysis;
pub use adaptigrip_controllers as controllers;
pub use adaptigrip_core as core;
#[cfg(feature = "dataset")]
pub use adaptigrip_dataset as dataset;
#[cfg(feature = "deploy")]
pub use adaptigrip_deploy as deploy;
pub use adaptigrip_estimators as estimators;
#[cfg(feature = "hardware")]
pub use adaptigrip_hw_stm32 as hardware;
#[cfg(feature = "identify")]
pub use adaptigrip_identify as identify;
pub use adaptigrip_plants as plants;
#[cfg(all(
    feature = "json",
    feature = "deploy",
    feature = "plots",
    feature = "recording"
))]
pub mod run_record;
#[cfg(feature = "recording")]
pub use adaptigrip_recording as recording;
#[cfg(feature = "plots")]
pub use adaptigrip_report as report;
#[cfg(feature = "sim")]
pub use adaptigrip_sim as sim;
pub use adaptigrip_stability as stability;
#[cfg(feature = "testing")]
pub use adaptigrip_testing as testing;

/// The README's Rust examples, compiled and run as doc tests.
#[cfg(all(doctest, feature = "cli"))]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
