//! # adaptigrip-sim
//!
//! The runners of adaptigrip over estimators and controllers that *you* supply: one
//! simulated run ([`simulate`]), the paper's Table I benchmark over many objects, combinations
//! and seeds ([`bench()`]), and the grasp-and-lift test ([`grasp`], [`grasp_all`]). Each
//! returns a typed, serializable report; [`bench_table`] and [`grasp_table`] print them.
//!
//! The main design decision: **a runner takes a [`Combination`], a name with a factory**
//! that builds a fresh estimator and controller for each run from the run's
//! [`Conditions`] (its period and velocity limit). The built-in `ESTIMATOR+CONTROLLER`
//! names ([`CombinationSpec`], e.g. `lsm+pi`, `lstm+mpc`) are one way to make a combination, your own
//! parts are another, and both travel the same path: a user's estimator gets the same
//! benchmark, the same metrics and the same report as the built-in ones.
//!
//! ```
//! use adaptigrip_sim::{bench_table, Bench, Combination, CombinationSpec};
//! use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
//! use adaptigrip_estimators::Fixed;
//! use adaptigrip_plants::{library, Scenario};
//!
//! // A user's combination: a constant 2 N/mm estimate with the built-in PI.
//! let mine = Combination::new("two+pi", |conditions| {
//!     Ok((Fixed::new(2.0)?, StiffnessScaledPi::new(PiSettings::for_period(conditions.period_s))?))
//! });
//! let builtin: Combination = "lsm+pi".parse::<CombinationSpec>().unwrap().into();
//!
//! let mut scenario = Scenario { objects: library::paper_objects()[..2].to_vec(), ..Default::default() };
//! scenario.conditions.duration_s = 8.0;
//! let report = Bench::new(&scenario, [mine, builtin]).run().unwrap().report;
//! assert_eq!(report.rows.len(), 4);
//! assert!(bench_table(&report).contains("two+pi"));
//! ```
//!
//! Runs are deterministic: seed `i` of a cell uses the noise seed `conditions.seed + i` for
//! every combination, so combinations are compared on the same noise, and results do not
//! depend on thread scheduling. With the `parallel` feature (on by default) runs go to all
//! cores.
#![warn(missing_docs)]

mod bench_builder;
mod combination;
pub mod combination_spec;
mod error;
mod grasp;
mod simulate;
pub mod stats;
mod table;

pub use bench_builder::{Bench, BenchOutcome};
pub use combination::{BoxedParts, BuildError, Combination};
pub use combination_spec::{
    CombinationError, CombinationSpec, ControllerKind, EstimatorKind, MpcDesign,
};
pub use error::SimError;
pub use grasp::{
    grasp, grasp_all, grasp_parameters, grasp_parts, GraspResult, GraspRow, GraspSettings,
};
pub use simulate::{
    bench, bench_report, loop_settings, metrics_settings, simulate, simulate_parts,
    simulated_plant, simulation_settings, BenchAverage, BenchReport, BenchRow, BenchRun,
    SimulationResult, SimulationSummary,
};
pub use table::{bench_table, grasp_table};

pub use adaptigrip_plants::{Conditions, ObjectSpec, ReferenceSpec, Scenario};

/// Runs `f` over `jobs`, on all cores with the `parallel` feature, in order either way.
fn run_jobs<J: Sync, T: Send>(jobs: &[J], f: impl Fn(&J) -> T + Sync + Send) -> Vec<T> {
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        jobs.par_iter().map(f).collect()
    }
    #[cfg(not(feature = "parallel"))]
    {
        jobs.iter().map(f).collect()
    }
}

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
