//! Workspace-level integration tests, one module per area.

mod closed_loop;
mod metrics;
mod robustness;
mod stability;
