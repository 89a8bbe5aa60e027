//! Learning algorithms, one module each, behind common traits so the runners
//! ([`crate::runner`]) drive any of them:
//!
//! - [`Algorithm`]: a serde config, construction from it, save/load, the statistics of
//!   an update ([`UpdateStats`], named scalars the runners log), and the auxiliary actor
//!   losses it accepts ([`aux`]).
//! - [`OffPolicy`]: a [`Policy`] updated from replayed [`Batch`]es (SAC, HACO; CQL,
//!   SAC-Lag to come). Offline learners use the same trait on a dataset's batches.
//! - [`OnPolicy`]: a [`Policy`] with value heads updated from a whole
//!   [`RolloutBuffer`] (PPO, PPO-Lag, CPO).
//!
//! [`settings`] builds an algorithm's config from the run's shared settings, then lays a
//! TOML file's and `key=value` overrides over it through serde: no per-setting flag.
//! [`METHODS`] lists the names `rail train --algo` accepts and the learner of each: a
//! baseline such as `sac-rs` or `ppo-lag` is a learner with the run settings its preset
//! gives ([`crate::rail_loop::LoopConfig::baseline`]).

pub mod aux;
pub mod bc;
pub mod cpo;
pub mod haco;
pub mod ppo;
pub mod sac;
pub mod settings;

pub use aux::{ActorAuxLoss, BcConfig, BcLoss, BehaviourCloning};
pub use bc::{Bc, BcLearnerConfig, BcStats};
pub use cpo::{Cpo, CpoConfig, CpoStats};
pub use haco::Haco;
pub use ppo::{Ppo, PpoConfig, PpoStats};
pub use sac::{CostSignal, HitlConfig, Proxy, Sac, SacConfig, SacError, SacLagrange, SacStats};

use crate::buffer::{Batch, RolloutBuffer};
use crate::policy::{ObsNorm, Policy};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// An algorithm's error, said as it is (config, checkpoint or a refused term).
pub type AlgoError = Box<dyn std::error::Error + Send + Sync>;

/// The run-level settings every learner's config starts from: the problem's shape and
/// the shared knobs of `rail train` (`--hidden`, `--lr`, `--threads`, `--seed`, ...).
#[derive(Clone, Debug, PartialEq)]
pub struct LearnerContext {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Learning rate of every network.
    pub lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Polyak coefficient of target networks.
    pub tau: f32,
    /// Compute threads.
    pub threads: usize,
    /// Seed of initialisation and update noise.
    pub seed: u64,
    /// Fixed observation standardisation, when the run asks for one.
    pub obs_norm: Option<ObsNorm>,
}

/// The statistics of one update.
pub trait UpdateStats {
    /// Named scalars, for logs and progress lines.
    fn scalars(&self) -> Vec<(&'static str, f32)>;

    /// Per-row |TD error| in batch order, for prioritized replay (empty: none).
    fn td_abs(&self) -> &[f32] {
        &[]
    }
}

/// What every learner has; see the module docs.
pub trait Algorithm: Sized {
    /// The name `rail train --algo` knows it by.
    const NAME: &'static str;
    /// Its hyperparameters.
    type Config: Clone + core::fmt::Debug + PartialEq + Serialize + DeserializeOwned;
    /// What an update reports.
    type Stats: UpdateStats;

    /// The config a run with these shared settings starts from (before overrides).
    fn base_config(ctx: &LearnerContext) -> Self::Config;

    /// A fresh learner; the same config (seed included) gives the same learner.
    fn build(cfg: Self::Config) -> Result<Self, AlgoError>;

    /// The validated config.
    fn config(&self) -> &Self::Config;

    /// Write the complete learner (networks, optimisers, RNG) to `path` (safetensors).
    fn save(&self, path: &Path) -> Result<(), AlgoError>;

    /// Read a learner written by [`Algorithm::save`]; it continues exactly where the saved
    /// one stopped. Auxiliary actor losses are the run's, not the learner's: attach them
    /// again.
    fn load(path: &Path) -> Result<Self, AlgoError>;

    /// Attach an auxiliary actor loss; a learner without an actor loss refuses.
    fn add_actor_loss(&mut self, term: Box<dyn ActorAuxLoss>) -> Result<(), AlgoError> {
        let _ = term;
        Err(format!("{} takes no auxiliary actor loss", Self::NAME).into())
    }
}

/// An off-policy learner: one gradient step per sampled [`Batch`].
pub trait OffPolicy: Algorithm + Policy {
    /// One update on `batch`.
    fn update(&mut self, batch: &Batch) -> Self::Stats;

    /// Balanced sampling: the largest fraction of a batch drawn from the rows where the
    /// human drove (the rest from the agent's rows, as HACO's two buffers); `None`
    /// samples the way the run's replay is configured.
    fn human_fraction(&self) -> Option<f32> {
        None
    }
}

/// An on-policy learner: value estimates while acting, then one update (its own epochs
/// and minibatches) on the finished rollout.
pub trait OnPolicy: Algorithm + Policy {
    /// `(V(s), V_c(s))` of one observation (a learner without a cost critic returns 0
    /// for the second).
    fn values(&mut self, obs: &[f32]) -> (f32, f32);

    /// The [`crate::buffer::GaeConfig`] its advantages use.
    fn gae(&self) -> crate::buffer::GaeConfig;

    /// Sample the action the rollout stores into `action` and return its
    /// `log pi(action | obs)`. A policy whose distribution reaches outside `[-1, 1]` (an
    /// unsquashed Gaussian, as Stable-Baselines3's PPO) writes the raw sample, which the
    /// runner clips only for the environment, so the ratio of the update is taken at the
    /// action that was drawn. The default: [`Policy::act`] and [`Policy::log_prob`].
    fn explore<R: rand::Rng + ?Sized>(&mut self, obs: &[f32], rng: &mut R, action: &mut [f32]) -> f32 {
        self.act(obs, false, rng, action);
        self.log_prob(obs, action)
    }

    /// Update on a rollout whose advantages [`RolloutBuffer::finish`] has computed.
    fn update(&mut self, rollout: &RolloutBuffer) -> Self::Stats;
}

/// A name `rail train --algo` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MethodName {
    /// The name.
    pub name: &'static str,
    /// The learner that trains it ([`Algorithm::NAME`]).
    pub learner: &'static str,
    /// How its learner trains.
    pub kind: LearnerKind,
    /// What it is, in a line.
    pub summary: &'static str,
}

/// How a method's learner trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LearnerKind {
    /// In the loop, from a replay buffer ([`OffPolicy`], [`crate::rail_loop::RailTrainer`]).
    OffPolicy,
    /// Rollout by rollout ([`OnPolicy`], [`crate::rail_loop::OnPolicyTrainer`]); not
    /// resumable mid-run.
    OnPolicy,
    /// From a recorded dataset only ([`OffPolicy`] on [`crate::runner::offline`]; no
    /// environment steps).
    Offline,
}

/// Every name `rail train --algo` accepts, in the order `--help` lists them.
pub const METHODS: &[MethodName] = &[
    MethodName {
        name: "sac",
        learner: Sac::NAME,
        kind: LearnerKind::OffPolicy,
        summary: "SAC; with --preset rail (its default) RAIL's learner",
    },
    MethodName { name: "haco", learner: Haco::NAME, kind: LearnerKind::OffPolicy, summary: "HACO (Li et al. 2022)" },
    MethodName {
        name: "ppo",
        learner: Ppo::NAME,
        kind: LearnerKind::OnPolicy,
        summary: "PPO on the task reward, no human",
    },
    MethodName {
        name: "sac-rs",
        learner: Sac::NAME,
        kind: LearnerKind::OffPolicy,
        summary: "SAC with reward shaping, no human",
    },
    MethodName {
        name: "ppo-rs",
        learner: Ppo::NAME,
        kind: LearnerKind::OnPolicy,
        summary: "PPO with reward shaping, no human",
    },
    MethodName {
        name: "sac-lag",
        learner: Sac::NAME,
        kind: LearnerKind::OffPolicy,
        summary: "SAC-Lag: SAC with a learned multiplier on the cost",
    },
    MethodName {
        name: "ppo-lag",
        learner: Ppo::NAME,
        kind: LearnerKind::OnPolicy,
        summary: "PPO-Lag: PPO with a PID Lagrangian on the cost",
    },
    MethodName {
        name: "bc",
        learner: Bc::NAME,
        kind: LearnerKind::Offline,
        summary: "behaviour cloning of a recorded expert dataset (--dataset)",
    },
    MethodName {
        name: "cpo",
        learner: Cpo::NAME,
        kind: LearnerKind::OnPolicy,
        summary: "CPO: a trust-region step within the cost limit",
    },
];

/// The names of [`METHODS`].
pub fn known() -> Vec<&'static str> {
    METHODS.iter().map(|m| m.name).collect()
}

/// `name` if `rail train --algo` knows it, else an error listing the known ones.
pub fn check_name(name: &str) -> Result<&'static str, String> {
    method(name).map(|m| m.name)
}

/// The entry of [`METHODS`] named `name`, else an error listing the known ones.
pub fn method(name: &str) -> Result<&'static MethodName, String> {
    METHODS
        .iter()
        .find(|m| m.name == name)
        .ok_or_else(|| format!("unknown algorithm `{name}`; known: {}", known().join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_the_known_ones() {
        assert_eq!(check_name("sac"), Ok("sac"));
        assert_eq!(method("ppo-lag").unwrap().learner, "ppo");
        let e = check_name("trpo").unwrap_err();
        assert!(e.contains("`trpo`") && e.contains("known: sac, haco, ppo, sac-rs"), "{e}");
    }
}
