//! # adaptigrip
//!
//! Adaptive grasp-force tracking on objects whose mechanics are unknown, nonlinear and
//! time-varying: an online estimate k̂ of the object's *generalized stiffness* divides the
//! gains of a PI force controller, and the loop provably converges while k̂/k stays in
//! (0.634, 2.366).
//!
//! This facade re-exports the workspace's crates and adds what the `adaptigrip` command
//! line is made of: scenario files, combination names, simulation runs, benchmark reports
//! and plots.
//!
//! * [`core`]: samples, the `Plant` / `StiffnessEstimator` / `Controller` traits, the loop,
//!   metrics, stability analysis.
//! * [`estimators`]: LSM, fixed, oracle.
//! * [`controllers`]: the stiffness-scaled PI.
//! * [`plants`]: simulated objects, actuator and sensor models.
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
#![warn(missing_docs)]

pub use adaptigrip_controllers as controllers;
pub use adaptigrip_core as core;
pub use adaptigrip_estimators as estimators;
pub use adaptigrip_plants as plants;

pub mod combo;
pub mod dataset;
pub mod evaluation;
pub mod grasp;
pub mod hardware;
pub mod library;
pub mod model_check;
pub mod plot;
pub mod replay;
pub mod report;
pub mod scenario;
pub mod sim;
#[cfg(feature = "testing")]
pub mod testing;
