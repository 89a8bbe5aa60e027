//! # rail-std
//!
//! What a team needs around [rail-core](rail_core) to deploy it, with `std`:
//!
//! - [`ood`]: fit the OOD cue's clean-LiDAR model (streaming mean and covariance,
//!   `eps` ridge, Cholesky whitening, threshold for a target false-positive rate) and
//!   measure false-positive and detection rates; [`model_file`] saves and loads it in a
//!   documented, versioned, checksummed binary format;
//! - [`weights`]: fit the Noisy-OR IRS weights on the simplex to logged incidents;
//! - [`config`]: TOML configuration files for the whole controller, validated, with
//!   errors that name the file, the key and the reason;
//! - [`audit`]: audit logs as JSON lines or CSV, written line by line and read back bit
//!   for bit, with torn final lines reported rather than fatal;
//! - [`replay`]: recorded input streams and bit-exact replay through rail-core;
//! - [`summary`]: a readable summary of an audit log;
//! - [`synth`]: seeded synthetic scans and drives for tests and examples;
//! - [`fsutil`]: crash-safe file replacement, used by every writer in the workspace.
//!
//! Every writer that replaces a file does it atomically ([`fsutil::write_atomic`]:
//! temporary file, fsync, rename, directory fsync); log writers only ever append whole
//! lines. Every error says what, where
//! (file, line, key, byte) and why.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod audit;
pub mod config;
pub mod float;
pub mod fsutil;
pub mod model_file;
pub mod ood;
pub mod replay;
pub mod summary;
pub mod synth;
pub mod weights;

/// The README's examples, compiled and run as doctests.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

pub use audit::{AuditWriter, LogError, LogFormat, LogRead, ReadMode, TruncatedTail};
pub use config::{load, ConfigFile, ConfigFileError, LoadedConfig};
pub use model_file::{ModelFileError, ModelFormatError};
pub use ood::{CalibrationError, CalibrationOptions, CalibrationReport, OodCalibration};
pub use replay::{Recorder, Recording, ReplayReport};
pub use summary::LogSummary;
pub use weights::{fit_weights, IncidentSample, WeightFit, WeightFitOptions};
