//! RAIL's dual reward: the environment's task reward plus explicit safety terms.
//!
//! For one transition the learner is trained on
//!
//! ```text
//! r = r_env
//!     - w_takeover * 1[first step of a takeover]
//!     - w_event    * 1[crash or out of road]
//!     + w_irs      * (1 - IRS_t)
//!     - w_shield   * alpha_t * 1[shield active]
//! ```
//!
//! Choices, and why:
//! - **Takeover penalty on the first step only** (HACO charges its takeover cost there
//!   too). The human's corrective steps that follow are good driving; charging each of
//!   them would teach the critic that the human's actions are bad. Charging the first
//!   step lowers the value of the state in which the human had to step in, and
//!   bootstrapping passes that down to the agent's actions that led there.
//! - **Safety-event penalty on top of the environment's terminal penalty** (rail-sim
//!   already replaces the step reward by -5 on a crash): the task reward alone prices a
//!   crash like five metres of progress, too cheap to dominate the return of a long route.
//! - **Low-IRS shaping** rewards every step by how far the fused risk stays below 1, so
//!   near misses (high IRS, no event yet) earn less than calm driving. It is a positive
//!   per-step bonus: keep `w_irs` small next to the progress reward (~1 per step at
//!   10 m/s) so it does not turn into a reason to dawdle.
//! - **Shield-use penalty** proportional to the authority `alpha_t` the shield took, so
//!   the policy learns to drive such that the safety layer need not intervene rather
//!   than to lean on it. The ablation "w/o shield penalty" sets `w_shield = 0`.
//! - **Actuation penalty** on the executed action, quadratic so that full throttle,
//!   full braking and full lock cost most (MuJoCo's control cost; off in RAIL's reward).
//!   With the safety-event term it is the reward shaping of the SAC-RS and PPO-RS
//!   baselines ([`DualRewardConfig::shaped`]): "dense penalties on collisions, off-road
//!   and excessive actuation added to the task reward".
//!
//! All weights are non-negative and validated once by [`DualRewardConfig::validate`];
//! [`DualReward::reward`] then saturates its inputs (a NaN IRS counts as maximal risk,
//! alpha is clamped to `[0, 1]`) so a bad tick can never poison the replay buffer.

use serde::{Deserialize, Serialize};

/// Weights of the dual reward (see the module docs for the formula).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DualRewardConfig {
    /// `w_takeover`: charged on the first step of each human takeover.
    pub takeover: f32,
    /// `w_event`: charged on every step with a crash or an out-of-road event.
    pub safety_event: f32,
    /// `w_irs`: per-step bonus `w_irs * (1 - IRS_t)`.
    pub low_irs: f32,
    /// `w_shield`: per-step penalty `w_shield * alpha_t` while the shield is active.
    pub shield_use: f32,
    /// `w_act`: per-step penalty `w_act * |a|^2 / 2` on the executed action.
    pub actuation: f32,
}

impl Default for DualRewardConfig {
    /// Takeover 2, safety event 5 (doubling the simulator's -5), low-IRS 0.1,
    /// shield use 0.2: a takeover costs about two metres of progress, a crash ten,
    /// and the shaping terms stay a tenth of the progress reward.
    fn default() -> Self {
        Self { takeover: 2.0, safety_event: 5.0, low_irs: 0.1, shield_use: 0.2, actuation: 0.0 }
    }
}

/// A [`DualRewardConfig`] weight that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid dual-reward config: `{field}` = {value}: must be finite and >= 0")]
pub struct RewardConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value.
    pub value: f32,
}

impl DualRewardConfig {
    /// The ablation "w/o shield penalty": the same weights with `w_shield = 0`.
    pub fn without_shield_penalty(mut self) -> Self {
        self.shield_use = 0.0;
        self
    }

    /// Plain task reward: every safety term off.
    pub fn env_only() -> Self {
        Self { takeover: 0.0, safety_event: 0.0, low_irs: 0.0, shield_use: 0.0, actuation: 0.0 }
    }

    /// The reward shaping of the RL baselines (SAC-RS, PPO-RS): the task reward, 5 per
    /// tick with a collision or off-road event (on top of the simulator's terminal -5)
    /// and an actuation penalty of weight 0.1 (full throttle with full lock costs 0.1
    /// a tick, a tenth of the progress reward at 10 m/s); no human, no layer terms.
    pub fn shaped() -> Self {
        Self { safety_event: 5.0, actuation: 0.1, ..Self::env_only() }
    }

    /// Every weight finite and non-negative; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RewardConfigError> {
        for (field, value) in [
            ("takeover", self.takeover),
            ("safety_event", self.safety_event),
            ("low_irs", self.low_irs),
            ("shield_use", self.shield_use),
            ("actuation", self.actuation),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(RewardConfigError { field, value });
            }
        }
        Ok(())
    }
}

/// What the dual reward needs to know about one transition.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardInput {
    /// The environment's reward `r_env`.
    pub env_reward: f32,
    /// This step is the first of a human takeover.
    pub takeover_start: bool,
    /// A crash or out-of-road event happened on this step.
    pub safety_event: bool,
    /// The (raw, unsmoothed) IRS of this tick.
    pub irs: f32,
    /// The shield's authority `alpha_t` of this tick.
    pub alpha: f32,
    /// The executed action `[steer, accel]`.
    pub action: [f32; 2],
}

/// The terms of one dual reward, kept apart for logging.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// `r_env`.
    pub env: f32,
    /// `-w_takeover * 1[takeover start]`.
    pub takeover: f32,
    /// `-w_event * 1[event]`.
    pub safety_event: f32,
    /// `+w_irs * (1 - IRS)`.
    pub low_irs: f32,
    /// `-w_shield * alpha`.
    pub shield_use: f32,
    /// `-w_act * |a|^2 / 2`.
    #[serde(default)]
    pub actuation: f32,
}

impl RewardTerms {
    /// The dual reward: the sum of the terms.
    pub fn total(&self) -> f32 {
        self.env + self.takeover + self.safety_event + self.low_irs + self.shield_use + self.actuation
    }
}

/// The dual reward with validated weights.
#[derive(Clone, Debug, PartialEq)]
pub struct DualReward {
    cfg: DualRewardConfig,
}

impl DualReward {
    /// Validate `cfg` once.
    pub fn new(cfg: DualRewardConfig) -> Result<Self, RewardConfigError> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    /// The weights.
    pub fn config(&self) -> &DualRewardConfig {
        &self.cfg
    }

    /// The terms of the dual reward of one transition (inputs saturated, see the
    /// module docs).
    ///
    /// ```
    /// use rail_train::rewards::{DualReward, DualRewardConfig, RewardInput};
    /// let r = DualReward::new(DualRewardConfig::default()).unwrap();
    /// let t = r.terms(&RewardInput { env_reward: 1.0, irs: 0.0, ..Default::default() });
    /// assert!((t.total() - 1.1).abs() < 1e-6); // progress + full low-IRS bonus
    /// ```
    pub fn terms(&self, x: &RewardInput) -> RewardTerms {
        let c = &self.cfg;
        let irs = if x.irs.is_nan() { 1.0 } else { x.irs.clamp(0.0, 1.0) };
        let alpha = if x.alpha.is_nan() { 1.0 } else { x.alpha.clamp(0.0, 1.0) };
        let env = if x.env_reward.is_finite() { x.env_reward } else { 0.0 };
        RewardTerms {
            env,
            takeover: if x.takeover_start { -c.takeover } else { 0.0 },
            safety_event: if x.safety_event { -c.safety_event } else { 0.0 },
            low_irs: c.low_irs * (1.0 - irs),
            // alpha > 0 is exactly "shield active" in rail-core.
            shield_use: -c.shield_use * alpha,
            // A non-finite action component counts as full actuation.
            actuation: -c.actuation
                * 0.5
                * x.action.iter().map(|&a| if a.is_finite() { a.clamp(-1.0, 1.0).powi(2) } else { 1.0 }).sum::<f32>(),
        }
    }

    /// The dual reward of one transition.
    pub fn reward(&self, x: &RewardInput) -> f32 {
        self.terms(x).total()
    }
}
