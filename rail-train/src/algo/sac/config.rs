//! [`SacConfig`]: SAC's hyperparameters, validated once, and [`SacError`].

use crate::policy::ObsNorm;
use serde::{Deserialize, Serialize};

/// Hyperparameters of [`super::Sac`]; validated once by [`super::Sac::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length (actions live in `[-1, 1]^act_dim`).
    pub act_dim: usize,
    /// Hidden layer widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Learning rate of the log-entropy coefficient.
    pub alpha_lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Polyak coefficient of the target critics.
    pub tau: f32,
    /// Initial entropy coefficient (SB3: 1.0 with `ent_coef="auto"`).
    pub init_alpha: f32,
    /// Tune the entropy coefficient toward `target_entropy` (otherwise it stays fixed).
    pub auto_alpha: bool,
    /// Target entropy; `None` means `-act_dim` (SB3's default).
    pub target_entropy: Option<f32>,
    /// Update the target critics every this many gradient steps.
    pub target_update_interval: u64,
    /// Compute threads: 1 runs on the calling thread, 2 runs the twin critics side by
    /// side and splits the actor's products.
    pub threads: usize,
    /// Seed of network initialisation and of the update noise.
    pub seed: u64,
    /// Standardise observations with fixed statistics before the networks (see the
    /// module docs); `None` feeds them raw.
    #[serde(default)]
    pub obs_norm: Option<ObsNorm>,
    /// Human-in-the-loop terms (see [`HitlConfig`]); the default has none and is SB3's
    /// SAC.
    #[serde(default)]
    pub hitl: HitlConfig,
    /// Layer-normalise the critics' hidden layers (module docs of [`super`]); off in
    /// SB3's SAC.
    #[serde(default)]
    pub critic_layer_norm: bool,
    /// SAC-Lag: a learned multiplier in place of [`HitlConfig::cost_weight`] (module
    /// docs of [`super`]); needs a cost critic. `None`: the fixed weight.
    #[serde(default)]
    pub lagrangian: Option<SacLagrange>,
}

/// SAC-Lag's multiplier on the cost critic (module docs of [`super`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacLagrange {
    /// The limit on `E[min_j Q_c,j(s, a~)]`, the discounted cost to go of the policy's
    /// action ([`SacLagrange::for_episode_limit`] converts an episodic limit).
    pub cost_limit: f32,
    /// The multiplier's initial value (`>= 0`).
    pub lambda_init: f32,
    /// Its gradient-ascent step per update.
    pub lambda_lr: f32,
}

impl Default for SacLagrange {
    fn default() -> Self {
        Self { cost_limit: 1.0, lambda_init: 0.0, lambda_lr: 3e-3 }
    }
}

impl SacLagrange {
    /// The limit on the cost value that an episodic cost limit `d` over episodes of
    /// `horizon` steps means at discount `gamma`, the cost spread evenly over the
    /// episode and the time limit bootstrapped (not terminal): a per-step cost of
    /// `d / horizon`, whose discounted sum is `d / (horizon (1 - gamma))`.
    pub fn for_episode_limit(d: f32, horizon: u32, gamma: f32) -> Self {
        Self { cost_limit: d / (horizon as f32 * (1.0 - gamma)), ..Self::default() }
    }
}

/// The value term on takeover rows ([`HitlConfig::proxy`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Proxy {
    /// No term.
    #[default]
    None,
    /// HACO's: `-beta mean[I (Q(s, a_human) - Q(s, a_agent))]`, unbounded.
    Haco,
    /// PVP's bounded form: `(beta / 2) mean[I ((Q(s, a_human) - B)^2 + (Q(s, a_agent) + B)^2)]`.
    Pvp,
}

/// What the cost critic learns ([`HitlConfig::cost_critic`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CostSignal {
    /// The human's takeover cost ([`crate::buffer::Batch::takeover_cost`], HACO's).
    Takeover,
    /// The environment's safety cost ([`crate::buffer::Batch::costs`]).
    Environment,
}

/// Human-in-the-loop terms of the update (module docs of [`super`]): what HACO, PVP
/// and RAIL's learner add to SAC. Every field's default leaves SAC unchanged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HitlConfig {
    /// Train the critics on the batch's reward; `false` sets it to 0 (HACO's
    /// `no_reward`: the value comes from the proxy term alone).
    pub reward: bool,
    /// Factor on the reward the critics see (with `reward`): it sets the reward's scale
    /// against the proxy term's bounded values (PVP's `+-B`), which a return of ~1 per
    /// step over a discounted horizon of 100 steps would otherwise swamp.
    pub reward_scale: f32,
    /// The value term on takeover rows.
    pub proxy: Proxy,
    /// Its weight `beta` (HACO: 10; PVP: 1).
    pub proxy_weight: f32,
    /// PVP's target magnitude `B` (PVP: 1).
    pub proxy_bound: f32,
    /// A twin cost critic on the *agent's* action `Q_c(s, a_agent)` trained on this
    /// signal, which the actor minimises (`+ cost_weight min_j Q_c,j(s, a~)`); `None`:
    /// no cost critic.
    pub cost_critic: Option<CostSignal>,
    /// Weight of the cost critic in the actor loss (HACO: 1).
    pub cost_weight: f32,
    /// Balanced sampling: this fraction of each batch (at most) from the rows where the
    /// human drove, the rest from the agent's rows (HACO: 0.5); `None` samples the way
    /// the replay is configured (uniform or risk-prioritized).
    pub human_fraction: Option<f32>,
}

impl Default for HitlConfig {
    fn default() -> Self {
        Self {
            reward: true,
            reward_scale: 1.0,
            proxy: Proxy::None,
            proxy_weight: 1.0,
            proxy_bound: 1.0,
            cost_critic: None,
            cost_weight: 1.0,
            human_fraction: None,
        }
    }
}

impl HitlConfig {
    /// HACO's terms (decisionforce/HACO `haco.py`): no environment reward, the proxy
    /// term with `beta = 10`, a twin cost critic on the agent's action with the takeover
    /// cost (weight 1 in the actor), half of each batch from takeover rows.
    pub fn haco() -> Self {
        Self {
            reward: false,
            reward_scale: 1.0,
            proxy: Proxy::Haco,
            proxy_weight: 10.0,
            proxy_bound: 1.0,
            cost_critic: Some(CostSignal::Takeover),
            cost_weight: 1.0,
            human_fraction: Some(0.5),
        }
    }

    /// Whether any term is on (plain SAC otherwise).
    pub fn is_plain(&self) -> bool {
        *self == Self::default()
    }
}

impl Default for SacConfig {
    /// Stable-Baselines3's SAC defaults (rl-zoo's Pendulum learning rate 1e-3), for a
    /// 3-dimensional observation and 1-dimensional action.
    fn default() -> Self {
        Self {
            obs_dim: 3,
            act_dim: 1,
            hidden: vec![256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            alpha_lr: 1e-3,
            gamma: 0.99,
            tau: 0.005,
            init_alpha: 1.0,
            auto_alpha: true,
            target_entropy: None,
            target_update_interval: 1,
            threads: 1,
            seed: 0,
            obs_norm: None,
            hitl: HitlConfig::default(),
            critic_layer_norm: false,
            lagrangian: None,
        }
    }
}

/// Why a [`SacConfig`] was refused, or a checkpoint could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SacError {
    /// A hyperparameter is out of its valid range.
    #[error("invalid SAC config: {field} = {value} ({why})")]
    Config {
        /// The offending field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What is required of it.
        why: &'static str,
    },
    /// The compute thread pool could not be started.
    #[error("cannot start the SAC thread pool: {0}")]
    ThreadPool(String),
    /// A checkpoint could not be read or written.
    #[error("checkpoint {path}: {why}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What went wrong.
        why: String,
    },
}

impl SacConfig {
    /// Check every field once; the update loop then trusts them.
    pub fn validate(&self) -> Result<(), SacError> {
        fn bad(field: &'static str, value: impl core::fmt::Display, why: &'static str) -> Result<(), SacError> {
            Err(SacError::Config { field, value: value.to_string(), why })
        }
        if self.obs_dim == 0 {
            return bad("obs_dim", self.obs_dim, "must be positive");
        }
        if self.act_dim == 0 {
            return bad("act_dim", self.act_dim, "must be positive");
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", format!("{:?}", self.hidden), "needs at least one layer, all widths positive");
        }
        for (f, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr), ("alpha_lr", self.alpha_lr)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, v, "must be finite and positive");
            }
        }
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad("gamma", self.gamma, "must be in [0, 1]");
        }
        if !(self.tau.is_finite() && self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", self.tau, "must be in (0, 1]");
        }
        if !(self.init_alpha.is_finite() && self.init_alpha > 0.0) {
            return bad("init_alpha", self.init_alpha, "must be finite and positive");
        }
        if let Some(t) = self.target_entropy {
            if !t.is_finite() {
                return bad("target_entropy", t, "must be finite");
            }
        }
        if self.target_update_interval == 0 {
            return bad("target_update_interval", 0, "must be at least 1");
        }
        if let Some(n) = &self.obs_norm {
            if let Err(why) = n.check(self.obs_dim) {
                return bad("obs_norm", why, "needs obs_dim columns, shift finite, scale finite and > 0");
            }
        }
        let h = &self.hitl;
        for (f, v) in [
            ("hitl.reward_scale", h.reward_scale),
            ("hitl.proxy_weight", h.proxy_weight),
            ("hitl.proxy_bound", h.proxy_bound),
            ("hitl.cost_weight", h.cost_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(f, v, "must be finite and >= 0");
            }
        }
        if let Some(f) = h.human_fraction {
            if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
                return bad("hitl.human_fraction", f, "must be in [0, 1]");
            }
        }
        if !(1..=64).contains(&self.threads) {
            return bad("threads", self.threads, "must be in 1..=64");
        }
        if let Some(l) = &self.lagrangian {
            if h.cost_critic.is_none() {
                return bad("lagrangian", "set", "needs a cost critic (hitl.cost_critic)");
            }
            for (f, v) in [("lagrangian.cost_limit", l.cost_limit), ("lagrangian.lambda_init", l.lambda_init)] {
                if !(v.is_finite() && v >= 0.0) {
                    return bad(f, v, "must be finite and >= 0");
                }
            }
            if !(l.lambda_lr.is_finite() && l.lambda_lr > 0.0) {
                return bad("lagrangian.lambda_lr", l.lambda_lr, "must be finite and positive");
            }
        }
        Ok(())
    }

    pub(super) fn target_entropy(&self) -> f32 {
        self.target_entropy.unwrap_or(-(self.act_dim as f32))
    }
}
