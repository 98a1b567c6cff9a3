#![doc = include_str!("../README.md")]
//!
//! # Format
//!
//! An open-loop sequence is one grasp of a random generalized-stiffness object
//! ([`adaptigrip_plants::generate_sequence`]); a closed-loop one ([`DatasetSettings::closed_loop_fraction`])
//! a run of core's `ClosedLoop` on such an object or a physical one. Each holds the force F(t), the position x(t), the true
//! stiffness k(t), and the estimate k̂_E(t) of the very LSM the runtime estimator uses, so the
//! network learns to correct exactly the heuristic it will be given. Optional force noise is
//! added to the measured F before the LSM sees it.
//!
//! On disk a dataset is a directory of `.npy` files (float32, C order, shape
//! [sequences, steps]) that numpy reads directly — `{train,val}_force_n.npy`,
//! `{train,val}_position_mm.npy`, `{train,val}_lsm_n_per_mm.npy`,
//! `{train,val}_stiffness_n_per_mm.npy` — the LSTM's raw input features of every step
//! (`{train,val}_features.npy`, float32 [sequences, steps, 13], the feature set
//! [`DATASET_FEATURES`] computed by the estimators' own front end, so the training side never
//! reimplements them), and `manifest.json`, the generator settings, seed and feature
//! version. The stored F and x are the float32 values the LSM was run on (they are rounded
//! to float32 first), so feeding them back through the Rust LSM reproduces k̂_E bit for bit.
//!
//! Every sequence's seed is derived from the dataset seed, the split and the index, so a
//! dataset is the same bytes for the same seed whatever the thread count.
//!
//! # Modules
//!
//! - [`settings`]: what a dataset is made of ([`DatasetSettings`], [`LoopEstimator`],
//!   [`ContactStep`]);
//! - [`generation`]: one sequence from its seed ([`make_sequence`]), a whole split
//!   ([`make_split`]), the features the LSTM's front end computes ([`sequence_features`]);
//! - [`io`]: a dataset directory, written atomically ([`write_dataset`]) and read back with
//!   every value checked ([`read_split`]).
#![warn(missing_docs)]

pub mod generation;
pub mod io;
pub mod settings;

pub use generation::*;
pub use io::*;
pub use settings::*;

#[cfg(test)]
mod tests;
