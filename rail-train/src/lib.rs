//! rail-train: the learning leg of RAIL.
//!
//! - [`sac`]: Soft Actor-Critic on CPU over a fused MLP ([`nn`]), matching
//!   Stable-Baselines3's update so its hyperparameters and results carry over, plus two
//!   opt-in additions for learning from a human: a behaviour-cloning term on takeover
//!   transitions in the actor loss and fixed observation standardisation.
//! - [`replay`]: a fixed-capacity replay buffer whose transitions carry RAIL's
//!   annotations (policy action, shield action, IRS, cues, dominant cue, arm, authority,
//!   takeover and other flags), with risk-prioritized sampling over a [`sumtree`].
//! - [`envs`]: a Pendulum-v1 environment (gymnasium's dynamics) to check the SAC on a
//!   standard task; [`sac_runner`] trains and evaluates plain SAC on any
//!   [`rail_sim::Env`].
//! - [`checkpoint`]: safetensors checkpoints of the agent and the replay buffer, enough
//!   for a killed run to resume where it stopped.
//! - [`export`]: the trained actor as rail-core's allocation-free
//!   [`rail_core::mlp::Actor`], for the ECU.
//! - [`cli`]: the `rail` command line.
//!
//! Everything random takes a seed ([`rng`]); the same seed gives the same run.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod checkpoint;
pub mod envs;
pub mod eval;
pub mod metrics;
pub mod nn;
pub mod rail_loop;
pub mod replay;
pub mod rewards;
pub mod rng;
pub mod run_dir;
pub mod sac;
pub mod sac_runner;
pub mod sumtree;

pub use replay::{PriorityConfig, RailAnnotation, Replay, ReplayConfig, Transition, TransitionFlags};
pub use sac::{Batch, Sac, SacConfig, UpdateStats};
pub mod cli;
pub mod export;
