//! rail-train: SAC, risk-prioritized replay, the RAIL training loop and evaluation.
#![forbid(unsafe_code)]
