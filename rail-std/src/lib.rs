//! rail-std: calibration, configuration files and audit logs around rail-core.
#![forbid(unsafe_code)]
