//! Running standardisation of observations and rewards, as Stable-Baselines3's
//! `VecNormalize` does it, for the on-policy runner.
//!
//! - Observations: a running mean and variance per column ([`RunningMeanStd`], Chan et
//!   al.'s parallel update over each step's batch of environments, initial count
//!   `1e-4`), the policy and the rollout seeing `clip((s - mean) / sqrt(var + eps),
//!   -clip_obs, clip_obs)`. The statistics take in every observation an action is drawn
//!   for (the first ones after each reset included, SB3's auto-reset batch), not the
//!   terminal observation of a time-limit cut, which is only standardised.
//! - Rewards: divided by the running standard deviation of each environment's
//!   discounted return `R <- gamma R + r` (reset to 0 at an episode end), then clipped to
//!   `clip_reward`; never centred. Costs are left as they are (their limit is in their
//!   own units).
//!
//! Updates happen in environment order on one thread, so a run repeats itself. For
//! evaluation the observation statistics are frozen ([`VecNormalize::frozen`]).

use crate::policy::ObsNorm;
use serde::{Deserialize, Serialize};

/// Settings of [`VecNormalize`]; the defaults are SB3's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VecNormalizeConfig {
    /// Standardise observations.
    pub norm_obs: bool,
    /// Scale rewards by the running deviation of the discounted return.
    pub norm_reward: bool,
    /// Clip of standardised observations (SB3: 10).
    pub clip_obs: f32,
    /// Clip of scaled rewards (SB3: 10).
    pub clip_reward: f32,
    /// Discount of the running return (SB3: 0.99; set it to the learner's).
    pub gamma: f32,
    /// Added to variances before the square root (SB3: 1e-8).
    pub epsilon: f64,
}

impl Default for VecNormalizeConfig {
    fn default() -> Self {
        Self { norm_obs: true, norm_reward: true, clip_obs: 10.0, clip_reward: 10.0, gamma: 0.99, epsilon: 1e-8 }
    }
}

impl VecNormalizeConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.clip_obs.is_finite() && self.clip_obs > 0.0) {
            return Err(format!("vec_normalize: `clip_obs` = {}: must be finite and > 0", self.clip_obs));
        }
        if !(self.clip_reward.is_finite() && self.clip_reward > 0.0) {
            return Err(format!("vec_normalize: `clip_reward` = {}: must be finite and > 0", self.clip_reward));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!("vec_normalize: `gamma` = {}: must be in [0, 1]", self.gamma));
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(format!("vec_normalize: `epsilon` = {}: must be finite and > 0", self.epsilon));
        }
        Ok(())
    }
}

/// Running mean and (population) variance per column, SB3's `RunningMeanStd`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Per-column mean.
    pub mean: Vec<f64>,
    /// Per-column variance.
    pub var: Vec<f64>,
    /// Rows seen (starting at `1e-4`).
    pub count: f64,
}

impl RunningMeanStd {
    /// Mean 0, variance 1, count `1e-4` (SB3's start).
    pub fn new(dim: usize) -> Self {
        Self { mean: vec![0.0; dim], var: vec![1.0; dim], count: 1e-4 }
    }

    /// Take in the rows of `rows` (row-major, `mean.len()` wide) as one batch.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.mean.len();
        let n = rows.len() / d;
        if n == 0 {
            return;
        }
        let nb = n as f64;
        for k in 0..d {
            let bm = rows.iter().skip(k).step_by(d).map(|&x| x as f64).sum::<f64>() / nb;
            let bv = rows.iter().skip(k).step_by(d).map(|&x| (x as f64 - bm).powi(2)).sum::<f64>() / nb;
            let delta = bm - self.mean[k];
            let tot = self.count + nb;
            let m2 = self.var[k] * self.count + bv * nb + delta * delta * self.count * nb / tot;
            self.mean[k] += delta * nb / tot;
            self.var[k] = m2 / tot;
        }
        self.count += nb;
    }
}

/// The running statistics and each environment's discounted return.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VecNormalize {
    /// Settings.
    pub cfg: VecNormalizeConfig,
    /// Observation statistics.
    pub obs_rms: RunningMeanStd,
    /// Statistics of the discounted return (one column).
    pub ret_rms: RunningMeanStd,
    /// Each environment's running discounted return.
    pub returns: Vec<f64>,
}

impl VecNormalize {
    /// Fresh statistics for `n_envs` environments with `obs_dim` observations.
    pub fn new(cfg: VecNormalizeConfig, n_envs: usize, obs_dim: usize) -> Self {
        Self { cfg, obs_rms: RunningMeanStd::new(obs_dim), ret_rms: RunningMeanStd::new(1), returns: vec![0.0; n_envs] }
    }

    /// Take in a batch of observations (all environments' rows) and standardise them in
    /// place.
    pub fn observe(&mut self, obs: &mut [f32]) {
        if self.cfg.norm_obs {
            self.obs_rms.update(obs);
            self.standardise(obs);
        }
    }

    /// Standardise observations in place with the current statistics (no update).
    pub fn standardise(&self, obs: &mut [f32]) {
        if !self.cfg.norm_obs {
            return;
        }
        let d = self.obs_rms.mean.len();
        let c = self.cfg.clip_obs as f64;
        for row in obs.chunks_exact_mut(d) {
            for ((x, &m), &v) in row.iter_mut().zip(&self.obs_rms.mean).zip(&self.obs_rms.var) {
                *x = ((*x as f64 - m) / (v + self.cfg.epsilon).sqrt()).clamp(-c, c) as f32;
            }
        }
    }

    /// Scale one step's rewards (environment order) in place, `done[e]` ending
    /// environment `e`'s return after it.
    pub fn scale_rewards(&mut self, rewards: &mut [f32], done: &[bool]) {
        if !self.cfg.norm_reward {
            return;
        }
        let g = self.cfg.gamma as f64;
        for (ret, &r) in self.returns.iter_mut().zip(rewards.iter()) {
            *ret = *ret * g + r as f64;
        }
        let rets: Vec<f32> = self.returns.iter().map(|&r| r as f32).collect();
        self.ret_rms.update(&rets);
        let sd = (self.ret_rms.var[0] + self.cfg.epsilon).sqrt();
        let c = self.cfg.clip_reward as f64;
        for r in rewards.iter_mut() {
            *r = (*r as f64 / sd).clamp(-c, c) as f32;
        }
        for (ret, &d) in self.returns.iter_mut().zip(done) {
            if d {
                *ret = 0.0;
            }
        }
    }

    /// The observation map evaluation applies, frozen (`None` without observation
    /// standardisation); the clip is [`VecNormalizeConfig::clip_obs`].
    pub fn frozen(&self) -> Option<ObsNorm> {
        self.cfg.norm_obs.then(|| ObsNorm {
            shift: self.obs_rms.mean.iter().map(|&m| m as f32).collect(),
            scale: self.obs_rms.var.iter().map(|&v| (v + self.cfg.epsilon).sqrt() as f32).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_statistics_of_all_rows_at_once() {
        // Rows 1..=6 of one column in batches of 2, 3, 1: mean 3.5, variance 35/12 (the
        // 1e-4 prior row at 0 with variance 1 weighs in at 1e-4 / 6).
        let mut r = RunningMeanStd::new(1);
        for b in [&[1.0f32, 2.0][..], &[3.0, 4.0, 5.0], &[6.0]] {
            r.update(b);
        }
        let n = 6.0 + 1e-4;
        let mean = (21.0) / n;
        let second = (1e-4 * 1.0 + 91.0) / n; // E[x^2] with the prior's variance 1 at mean 0
        assert!((r.mean[0] - mean).abs() < 1e-9, "{}", r.mean[0]);
        assert!((r.var[0] - (second - mean * mean)).abs() < 1e-9, "{}", r.var[0]);
        assert!((r.count - n).abs() < 1e-12);
    }

    #[test]
    fn observations_are_standardised_and_clipped_rewards_scaled_by_the_return_deviation() {
        let cfg = VecNormalizeConfig { clip_obs: 1.2, gamma: 0.5, ..VecNormalizeConfig::default() };
        let mut v = VecNormalize::new(cfg.clone(), 3, 1);
        // 0, 0, 9: mean ~3, sd ~sqrt(18); z = -0.707, -0.707, 1.414, the last clipped.
        let mut obs = [0.0f32, 0.0, 9.0];
        v.observe(&mut obs);
        let z = -3.0 / 18f32.sqrt();
        assert!((obs[0] - z).abs() < 1e-3 && obs[0] == obs[1], "{obs:?}");
        assert_eq!(obs[2], 1.2, "clipped");
        let mut v = VecNormalize::new(cfg, 2, 1);
        // Returns after one step: [1, 3] -> sd ~1 around mean ~2; the rewards divide by
        // it; env 1's return restarts.
        let mut r = [1.0f32, 3.0];
        v.scale_rewards(&mut r, &[false, true]);
        let sd = v.ret_rms.var[0].sqrt() as f32;
        assert!((sd - 1.0).abs() < 1e-3, "{sd}");
        assert!((r[0] - 1.0 / sd).abs() < 1e-4 && (r[1] - 3.0 / sd).abs() < 1e-4);
        assert_eq!(v.returns, vec![1.0, 0.0]);
        // The next step discounts env 0's return.
        let mut r = [2.0f32, 2.0];
        v.scale_rewards(&mut r, &[false, false]);
        assert_eq!(v.returns, vec![2.5, 2.0]);
        let f = v.frozen().unwrap();
        assert_eq!(f.shift.len(), 1);
        assert!(VecNormalizeConfig { clip_obs: 0.0, ..VecNormalizeConfig::default() }.validate().is_err());
    }
}
