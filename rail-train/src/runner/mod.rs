//! Runners: the loops that feed learners, generic over the algorithm traits of
//! [`crate::algo`].
//!
//! - [`off_policy`]: any [`crate::algo::OffPolicy`] learner on any [`rail_sim::Env`]
//!   with a replay buffer (SB3's `learn` loop; `rail pendulum` uses it);
//! - [`on_policy`]: any [`crate::algo::OnPolicy`] learner, rollout by rollout, with GAE
//!   and cost-GAE, optionally through [`vec_normalize`] (SB3's `VecNormalize`); the
//!   safe-RL baselines drive it on the driving world ([`crate::rail_loop::OnPolicyTrainer`]);
//! - [`offline`]: any off-policy learner on a fixed [`crate::buffer::Dataset`];
//! - human-in-the-loop: [`crate::rail_loop::RailTrainer`], the RAIL loop (safety layer,
//!   simulated human, dual reward, annotated replay) over any off-policy learner.
//!
//! [`episodes`] holds the episode seeds and the evaluation of any
//! [`crate::policy::Policy`] shared by them.

pub mod episodes;
pub mod off_policy;
pub mod offline;
pub mod on_policy;
pub mod vec_normalize;

pub use crate::rail_loop::RailTrainer as HitlRunner;
pub use episodes::{episode_seed, evaluate, evaluate_with, mean, EVAL_SALT};
