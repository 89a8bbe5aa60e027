//! rail-sim: a fast kinematic traffic simulator standing in for MetaDrive.
#![forbid(unsafe_code)]

pub mod env;

pub use env::{Env, StepOutcome};
