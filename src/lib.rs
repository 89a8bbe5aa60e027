//! # RAIL
//!
//! Facade over the RAIL-rs workspace: a risk-aware human-in-the-loop safety layer with
//! adaptive intrusion response for autonomous vehicles.
//!
//! - [`core`]: the `#![no_std]`, allocation-free runtime an ECU links in
//!   (cues, Noisy-OR IRS, authority, shields, bandit, blend, override, audit record);
//! - [`std`](crate::stdlib): calibration, configuration files and audit logs;
//! - [`sim`]: the kinematic traffic simulator, simulated human and attack models;
//! - [`train`]: SAC, risk-prioritized replay, the RAIL training loop and evaluation.
//!
//! Firmware should depend on `rail-core` directly; this crate pulls in `std`.

pub use rail_core as core;
pub use rail_sim as sim;
pub use rail_std as stdlib;
pub use rail_train as train;
