//! Where learners get their data from, all handing out the one [`Batch`] type:
//!
//! - [`replay`]: the off-policy ring with RAIL's annotations, uniform or risk-prioritized
//!   sampling (over a [`sumtree`]); rows keep the agent's and the executed action, the
//!   environment cost, the takeover flags and the takeover cost.
//! - [`rollout`]: the on-policy buffer of one rollout, with GAE advantages and returns
//!   for the reward and for the cost.
//! - [`dataset`]: an offline dataset of transitions, saved to and loaded from a file,
//!   sampled in batches.

pub mod batch;
pub mod count_tree;
pub mod dataset;
pub mod replay;
pub mod rollout;
pub mod sumtree;

pub use batch::{Batch, OnPolicyColumns};
pub use dataset::{Dataset, DatasetError};
pub use replay::{
    NStep, PriorityConfig, RailAnnotation, Replay, ReplayConfig, ReplayError, StoredAnnotation, Transition,
    TransitionFlags, MAX_N_STEP, NUM_CUES,
};
pub use rollout::{GaeConfig, RolloutBuffer, RolloutError, RolloutStep};
