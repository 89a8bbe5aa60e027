//! rail-core (work in progress).
#![no_std]
#![forbid(unsafe_code)]

pub mod action;
pub mod inputs;

pub use action::{Action, Channel};
pub use inputs::{CueInputs, StepInput, Threat};
