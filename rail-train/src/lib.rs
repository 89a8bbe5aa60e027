//! rail-train: the learning leg of RAIL, laid out so that many learners share one set of
//! parts.
//!
//! - [`policy`]: the [`Policy`] trait (act stochastically or deterministically, the
//!   log-probability of an action, export to rail-core's [`rail_core::mlp::Actor`]), SAC's
//!   tanh-squashed Gaussian, and fixed observation standardisation ([`ObsNorm`]).
//! - [`buffer`]: the one [`Batch`] type and its sources: the off-policy [`Replay`] (rows
//!   keep the agent's and the executed action, reward, environment cost, takeover flags
//!   and takeover cost, RAIL's annotations; uniform or risk-prioritized sampling over a
//!   sum tree), the on-policy [`buffer::RolloutBuffer`] with GAE and cost-GAE, and the
//!   offline [`buffer::Dataset`] (a versioned JSON-lines file).
//! - [`algo`]: one module per algorithm behind [`Algorithm`] (serde config, build,
//!   save/load, [`UpdateStats`]), [`OffPolicy`] and [`OnPolicy`]; [`algo::sac`] is Soft
//!   Actor-Critic over the fused hand-written MLP ([`nn`]), matching Stable-Baselines3's
//!   update, with optional human-in-the-loop terms (proxy value term on takeover rows,
//!   cost critic on the agent's action, no reward, balanced sampling); [`algo::haco`] is
//!   HACO built from them; [`algo::ppo`] and [`algo::cpo`] the on-policy learners (PPO,
//!   PPO-Lag, CPO); [`algo::METHODS`] the names `rail train --algo` takes, the RL and
//!   safe-RL baselines among them; [`algo::aux`] holds auxiliary actor losses any actor-critic
//!   can take (behaviour cloning on human rows, squared error or likelihood); [`algo::settings`] lays TOML and `key=value`
//!   overrides over an algorithm's config through serde.
//! - [`runner`]: loops generic over the algorithm: off-policy on any [`rail_sim::Env`],
//!   on-policy (with SB3's `VecNormalize`), offline, and the human-in-the-loop RAIL
//!   trainer ([`rail_loop`], which also drives on-policy learners on the driving world).
//! - [`envs`]: a Pendulum-v1 environment (gymnasium's dynamics) and a constrained task
//!   with a known answer, to check learners on standard tasks.
//! - [`checkpoint`]: safetensors checkpoints of the agent and the replay buffer, enough
//!   for a killed run to resume where it stopped.
//! - [`export`]: a trained actor as rail-core's allocation-free actor, for the ECU.
//! - [`rewards`], [`metrics`], [`eval`], [`run_dir`]: the dual reward, the paper's
//!   metrics and the per-window training diagnostics, evaluation on held-out scenes
//!   (supervised, the agent with RAIL's layer alone, the policy alone), run directories.
//! - [`cli`]: the `rail` command line (`rail train --algo NAME`).
//!
//! Everything random takes a seed ([`rng`]); the same seed gives the same run.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod algo;
pub mod buffer;
pub mod checkpoint;
pub mod cli;
pub mod envs;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod metrics;
pub mod nn;
pub mod policy;
pub mod rail_loop;
pub mod rewards;
pub mod rng;
pub mod run_dir;
pub mod runner;

pub use algo::{Algorithm, OffPolicy, OnPolicy, Sac, SacConfig, SacStats, UpdateStats};
pub use buffer::{Batch, PriorityConfig, RailAnnotation, Replay, ReplayConfig, Transition, TransitionFlags};
pub use policy::{ObsNorm, Policy};
