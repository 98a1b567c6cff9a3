//! # adaptigrip-report
//!
//! The files the `adaptigrip` command line writes, for results you produce yourself with
//! `adaptigrip-sim`: traces as CSV, SVG plots of one run (force tracking, the stiffness
//! estimate against the truth, the sliding RMSE), one object's comparison across
//! combinations (the paper's Figs. 7-10), and the whole benchmark directory of
//! `adaptigrip bench --out DIR` ([`write_bench`]: per-run CSVs, per-object comparisons,
//! `summary.svg`, `bench.json`). The chart helpers underneath ([`plot`]: line charts, stacked
//! panels, heat maps, grouped bars) take plain `(x, y)` series and serve any other figure.
//!
//! It is a crate of its own so that the plotting and CSV dependencies (plotters, csv,
//! serde_json) stay out of the lean library build: the estimators, controllers, plants and
//! runners compile without them, and only a user who wants the files pays for them (in the
//! `adaptigrip` facade, the `plots` feature).
//!
//! Every function returns a [`ReportError`] that names the file it could not write. Charts
//! are rendered in memory and written in one go, and never panic on awkward data (NaN,
//! empty series, zero-width ranges).
//!
//! ```no_run
//! use adaptigrip_sim::{bench, bench_table, Combination, SimulationResult};
//! use adaptigrip_plants::library::builtin_scenario;
//! use std::sync::Mutex;
//!
//! let scenario = builtin_scenario();
//! let combinations = Combination::parse_list("lsm+pi,kalman+pi").unwrap();
//! // `bench` hands the first seed's run of every object x combination to `keep`.
//! let kept = Mutex::new(Vec::<SimulationResult>::new());
//! let report = bench(&scenario, &combinations, 1, &|| {}, &|run| {
//!     kept.lock().unwrap().push(run.clone())
//! })
//! .unwrap();
//! print!("{}", bench_table(&report));
//! let runs = kept.into_inner().unwrap();
//! adaptigrip_report::write_bench("bench-out".as_ref(), &scenario, &report, &runs).unwrap();
//! ```
#![warn(missing_docs)]

mod bench;
mod error;
pub mod plot;
mod recording;
mod report;

pub use bench::{bench_csv_name, write_bench};
pub use error::ReportError;
pub use recording::{model_sha256, simulation_recording, write_simulation_mcap, RUN_MCAP};
pub use report::{
    object_comparison_panels, sliding_rmse_points, stiffness_series, write_object_comparison,
    write_object_comparison_coloured, write_run, write_trace_csv, write_trace_csv_with_gaps,
};

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
