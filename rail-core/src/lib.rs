//! # rail-core
//!
//! The allocation-free, panic-free `#![no_std]` runtime of RAIL, the risk-aware
//! human-in-the-loop safety layer with adaptive intrusion response. An ECU links it into
//! its control loop; a training stack runs the very same code in simulation.
//!
//! One control tick ([`Rail::step`]):
//!
//! ```text
//! CueInputs --cues--> c_t = [r_curv, r_ttc, r_ood]
//!   -> IRS_t = 1 - prod_i (1 - w_i r_i)   (Noisy-OR; dominant cue i* = argmax w_i r_i)
//!   -> EMA -> authority map alpha(IRS) -> rate limiter -> alpha_t
//!   -> if alpha_t > 0: bandit draws arm k (shield, gain) ~ softmax(theta_k . c_t / T)
//!   -> a~_t = S_k(a_t), only on the shield's own channel
//!   -> u_t = (1 - alpha_t) a_t + alpha_t a~_t -> human override -> clamp to [-1, 1]^2
//! ```
//!
//! then [`Rail::feedback`] closes the tick for the bandit's delayed reward. A caller that
//! must know what would execute before its human decides splits the tick in two,
//! [`Rail::propose`] and [`Rail::commit`], which together are `step`. A closed loop calls
//! [`Rail::begin_episode`] at the start of every episode.
//!
//! Guarantees (each one a property test in `tests/`):
//! - the IRS is in `[0, 1]`, at least the largest weighted cue, monotone in every cue;
//! - `alpha` is in `[0, 1]`, monotone in the IRS for the same prior state, and moves by
//!   at most the rate limit per tick;
//! - with `alpha = 0` and no human the policy's action runs bit for bit;
//! - the executed action is finite, inside `[-1, 1]^2`, and without a human inside the
//!   box spanned by the policy action and the shield's proposal;
//! - a non-finite or out-of-range input is flagged and treated as maximal risk for its
//!   cue, a non-finite policy action is replaced by the shield's action;
//! - the bandit's parameters stay finite and bounded;
//! - `step` and `feedback` never allocate and never panic (checked at link time in CI).
//!
//! Sizes are fixed by const generics: `N` LiDAR beams (72), `K` bandit arms (9), `D`
//! pending decisions (64). Everything is `f32` in a fixed order of operations: `exp` is
//! rail-core's own branch-free polynomial ([`math::exp`], within 3 ulp of libm's), the
//! other transcendental functions come from `libm`, sums have a documented order, and
//! nothing relies on FMA contraction, so a host build and a Cortex-M4F build agree bit
//! for bit.
//!
//! Features: `serde` (serialize the configuration, [`AuditRecord`] and the controller's
//! [`RailState`], which [`Rail::restore_state`] takes back checked), `defmt` (format them
//! on a probe).
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
// `!(x <= limit)` is how the core says "out of range or NaN" in one comparison; the
// suggested rewrites would silently accept NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]

#[cfg(test)]
extern crate std;

pub mod action;
pub mod audit;
pub mod authority;
pub mod bandit;
pub mod config;
pub mod cue;
pub mod inputs;
pub mod irs;
pub mod math;
pub mod mlp;
pub mod rail;
pub mod rng;
#[cfg(feature = "serde")]
pub mod serde_fixed;
pub mod shield;
pub mod state;

pub use action::{Action, Channel};
pub use audit::{AuditRecord, Flags};
pub use authority::AuthorityMap;
pub use bandit::{Arm, BanditConfig};
pub use config::{ConfigError, ConfigErrorKind, ConfigField, RailConfig};
pub use cue::{Cue, CueReading, CurvatureCue, OodModel, OodParams, TtcCue};
pub use inputs::{CueInputs, StepInput, Threat};
pub use irs::{noisy_or, Irs};
pub use rail::{FeedbackReport, Proposal, Rail, StaleProposal, StepOutput};
pub use shield::{BrakeBias, Shield, ShieldContext, ShieldSet, SpeedCap, StandardShields, SteeringGuard};
pub use state::{Pending, RailState, StateError, StateField};
