//! Workspace-level integration tests, one module per area.

mod cli;
mod closed_loop;
mod grasp;
mod lag;
mod lstm;
mod metrics;
mod robustness;
mod stability;
