//! The on-policy rollout buffer: one rollout of `(s, a, log pi(a|s), r, c, V(s), V_c(s))`
//! with generalised advantage estimation (Schulman et al. 2016) for the reward and,
//! separately, for the cost (what Lagrangian and trust-region safe RL need).
//!
//! For step `t` with `done_t = terminated_t or truncated_t`:
//!
//! ```text
//! next_t  = 0                    if terminated_t
//!         = bootstrap_t          if truncated_t  (V(s'_t) of the cut-off state)
//!         = V(s_{t+1})           otherwise (the last step uses `last_value`)
//! delta_t = r_t + gamma next_t - V(s_t)
//! A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1}
//! R_t     = A_t + V(s_t)
//! ```
//!
//! and the same with `c`, `V_c`, `cost_gamma`, `cost_lambda` for the cost. A time-limit
//! cut bootstraps from the value of the state it cut off (it is not a terminal state), but
//! the advantage chain still stops there: the next row belongs to another episode.
//!
//! A rollout of `n_envs` environments stepped together ([`RolloutBuffer::with_envs`])
//! stores one row per environment per step, environment after environment (row
//! `t n_envs + e`, Stable-Baselines3's `[n_steps, n_envs]` layout); the recursion runs
//! along each environment's own rows.

use super::Batch;
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Discounts of the two advantage estimates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaeConfig {
    /// Reward discount.
    pub gamma: f32,
    /// Reward GAE `lambda`.
    pub lambda: f32,
    /// Cost discount.
    pub cost_gamma: f32,
    /// Cost GAE `lambda`.
    pub cost_lambda: f32,
}

impl Default for GaeConfig {
    /// Stable-Baselines3's PPO defaults (0.99, 0.95) for both.
    fn default() -> Self {
        Self { gamma: 0.99, lambda: 0.95, cost_gamma: 0.99, cost_lambda: 0.95 }
    }
}

/// One step handed to [`RolloutBuffer::push`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutStep<'a> {
    /// Observation `s_t`.
    pub obs: &'a [f32],
    /// The action taken.
    pub action: &'a [f32],
    /// `log pi(a_t|s_t)` under the policy that acted.
    pub log_prob: f32,
    /// Reward.
    pub reward: f32,
    /// Cost.
    pub cost: f32,
    /// `V(s_t)`.
    pub value: f32,
    /// `V_c(s_t)`.
    pub cost_value: f32,
    /// The episode ended in a terminal state after this step.
    pub terminated: bool,
    /// The episode was cut by a time limit after this step.
    pub truncated: bool,
    /// `V(s'_t)` and `V_c(s'_t)` of the cut-off state, read only when `truncated`.
    pub bootstrap: (f32, f32),
}

/// One rollout; see the module docs. Storage is allocated once, for `capacity` steps.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutBuffer {
    capacity: usize,
    n_envs: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    rewards: Vec<f32>,
    costs: Vec<f32>,
    values: Vec<f32>,
    cost_values: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    bootstrap: Vec<(f32, f32)>,
    /// Reward advantages, valid after [`RolloutBuffer::finish`].
    pub advantages: Vec<f32>,
    /// Reward returns `A + V`, valid after [`RolloutBuffer::finish`].
    pub returns: Vec<f32>,
    /// Cost advantages, valid after [`RolloutBuffer::finish`].
    pub cost_advantages: Vec<f32>,
    /// Cost returns `A_c + V_c`, valid after [`RolloutBuffer::finish`].
    pub cost_returns: Vec<f32>,
    /// `(return, cost)` of each episode that ended during this rollout, as the runner
    /// reports them ([`RolloutBuffer::end_episode`]): what a Lagrangian learner compares
    /// with its cost limit.
    pub finished: Vec<(f32, f32)>,
}

/// A rollout step of the wrong shape, or a push into a full buffer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RolloutError {
    /// A slice has the wrong length.
    #[error("rollout step field {field} has length {got}, expected {want}")]
    Shape {
        /// The field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        want: usize,
    },
    /// The buffer already holds `capacity` steps.
    #[error("rollout buffer is full ({0} steps): finish and clear it first")]
    Full(usize),
}

impl RolloutBuffer {
    /// An empty buffer for `capacity` steps of one environment.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self::with_envs(capacity, 1, obs_dim, act_dim)
    }

    /// An empty buffer for `steps` steps of each of `n_envs` environments (module docs:
    /// rows are pushed environment after environment within a step).
    ///
    /// # Panics
    /// If `n_envs` is zero.
    pub fn with_envs(steps: usize, n_envs: usize, obs_dim: usize, act_dim: usize) -> Self {
        assert!(n_envs > 0, "a rollout needs at least one environment");
        let capacity = steps * n_envs;
        let z = |k: usize| vec![0.0f32; capacity * k];
        Self {
            capacity,
            n_envs,
            obs_dim,
            act_dim,
            len: 0,
            obs: z(obs_dim),
            actions: z(act_dim),
            log_probs: z(1),
            rewards: z(1),
            costs: z(1),
            values: z(1),
            cost_values: z(1),
            terminated: vec![false; capacity],
            truncated: vec![false; capacity],
            bootstrap: vec![(0.0, 0.0); capacity],
            advantages: z(1),
            returns: z(1),
            cost_advantages: z(1),
            cost_returns: z(1),
            finished: Vec::new(),
        }
    }

    /// Rows stored (steps times environments).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Environments stepped together.
    pub fn n_envs(&self) -> usize {
        self.n_envs
    }

    /// Nothing stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The buffer holds `capacity` steps.
    pub fn is_full(&self) -> bool {
        self.len == self.capacity
    }

    /// Forget the rollout (storage is kept).
    pub fn clear(&mut self) {
        self.len = 0;
        self.finished.clear();
    }

    /// Record an episode that ended during this rollout with its return and cost.
    pub fn end_episode(&mut self, ret: f32, cost: f32) {
        self.finished.push((ret, cost));
    }

    /// Append one step.
    pub fn push(&mut self, s: &RolloutStep<'_>) -> Result<(), RolloutError> {
        if self.len == self.capacity {
            return Err(RolloutError::Full(self.capacity));
        }
        let (od, ad, i) = (self.obs_dim, self.act_dim, self.len);
        if s.obs.len() != od {
            return Err(RolloutError::Shape { field: "obs", got: s.obs.len(), want: od });
        }
        if s.action.len() != ad {
            return Err(RolloutError::Shape { field: "action", got: s.action.len(), want: ad });
        }
        self.obs[i * od..(i + 1) * od].copy_from_slice(s.obs);
        self.actions[i * ad..(i + 1) * ad].copy_from_slice(s.action);
        self.log_probs[i] = s.log_prob;
        self.rewards[i] = s.reward;
        self.costs[i] = s.cost;
        self.values[i] = s.value;
        self.cost_values[i] = s.cost_value;
        self.terminated[i] = s.terminated;
        self.truncated[i] = s.truncated;
        self.bootstrap[i] = s.bootstrap;
        self.len += 1;
        Ok(())
    }

    /// Compute advantages and returns of the stored steps (module docs); `last[e]` is
    /// `(V(s_T), V_c(s_T))` of environment `e`'s state after its last step, used unless
    /// that step ended its episode.
    ///
    /// # Panics
    /// If `last` does not hold one pair per environment or the rows stored are not whole
    /// steps of every environment (a caller's bug, not data).
    pub fn finish(&mut self, cfg: &GaeConfig, last: &[(f32, f32)]) {
        let k = self.n_envs;
        assert_eq!(last.len(), k, "one bootstrap value pair per environment");
        assert_eq!(self.len % k, 0, "{} rows are not whole steps of {k} environments", self.len);
        let n = self.len;
        for (e, &last) in last.iter().enumerate() {
            let (mut a, mut ac) = (0.0f32, 0.0f32);
            for t in (e..n).step_by(k).rev() {
                let done = self.terminated[t] || self.truncated[t];
                let (next, next_c) = if self.terminated[t] {
                    (0.0, 0.0)
                } else if self.truncated[t] {
                    self.bootstrap[t]
                } else if t + k < n {
                    (self.values[t + k], self.cost_values[t + k])
                } else {
                    last
                };
                let keep = if done { 0.0 } else { 1.0 };
                let delta = self.rewards[t] + cfg.gamma * next - self.values[t];
                a = delta + cfg.gamma * cfg.lambda * keep * a;
                let delta_c = self.costs[t] + cfg.cost_gamma * next_c - self.cost_values[t];
                ac = delta_c + cfg.cost_gamma * cfg.cost_lambda * keep * ac;
                self.advantages[t] = a;
                self.returns[t] = a + self.values[t];
                self.cost_advantages[t] = ac;
                self.cost_returns[t] = ac + self.cost_values[t];
            }
        }
    }

    /// `V(s_t)` of the stored steps, as estimated while acting.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.len]
    }

    /// Rewards of the stored steps.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards[..self.len]
    }

    /// Costs of the stored steps.
    pub fn costs(&self) -> &[f32] {
        &self.costs[..self.len]
    }

    /// A random permutation of the stored steps cut into minibatches of `size` (the last
    /// may be shorter), as PPO's epochs consume them.
    pub fn minibatch_indices<R: Rng + ?Sized>(&self, size: usize, rng: &mut R) -> Vec<Vec<usize>> {
        let mut idx: Vec<usize> = (0..self.len).collect();
        idx.shuffle(rng);
        idx.chunks(size.max(1)).map(<[usize]>::to_vec).collect()
    }

    /// Copy the steps `rows` into `batch`: observations, actions (as both the executed
    /// and the agent's), rewards, costs, terminal flags, and the on-policy columns (log
    /// probabilities, values, advantages, returns, for reward and cost).
    pub fn fill(&self, rows: &[usize], batch: &mut Batch) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        batch.resize(rows.len(), od, ad);
        batch.on_policy.resize(rows.len());
        for (k, &i) in rows.iter().enumerate() {
            batch.obs[k * od..(k + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.actions[k * ad..(k + 1) * ad].copy_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            batch.agent_actions[k * ad..(k + 1) * ad].copy_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            batch.rewards[k] = self.rewards[i];
            batch.costs[k] = self.costs[i];
            batch.terminated[k] = self.terminated[i] as u8 as f32;
            batch.indices[k] = i;
            batch.weights[k] = 1.0;
            let o = &mut batch.on_policy;
            o.log_probs[k] = self.log_probs[i];
            o.values[k] = self.values[i];
            o.cost_values[k] = self.cost_values[i];
            o.advantages[k] = self.advantages[i];
            o.returns[k] = self.returns[i];
            o.cost_advantages[k] = self.cost_advantages[i];
            o.cost_returns[k] = self.cost_returns[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    /// Four steps: a terminal at 1, a time-limit cut at 2 (bootstrapping from 4 and 3),
    /// and a rollout end after 3 (bootstrapping from `last` = (6, 2)).
    fn four_steps() -> RolloutBuffer {
        let mut b = RolloutBuffer::new(4, 1, 1);
        let rows = [
            (1.0, 0.0, 0.5, 0.2, false, false, (0.0, 0.0)),
            (2.0, 1.0, 1.0, 0.4, true, false, (0.0, 0.0)),
            (3.0, 0.0, 1.5, 0.0, false, true, (4.0, 3.0)),
            (4.0, 2.0, 2.0, 1.0, false, false, (0.0, 0.0)),
        ];
        for (t, &(r, c, v, vc, terminated, truncated, bootstrap)) in rows.iter().enumerate() {
            b.push(&RolloutStep {
                obs: &[t as f32],
                action: &[-(t as f32)],
                log_prob: -0.5 * t as f32,
                reward: r,
                cost: c,
                value: v,
                cost_value: vc,
                terminated,
                truncated,
                bootstrap,
            })
            .unwrap();
        }
        b
    }

    #[test]
    fn gae_and_cost_gae_match_hand_computed_values() {
        let mut b = four_steps();
        let cfg = GaeConfig { gamma: 0.5, lambda: 0.5, cost_gamma: 0.5, cost_lambda: 0.5 };
        b.finish(&cfg, &[(6.0, 2.0)]);
        // Reward, gamma lambda = 0.25:
        //   t3: 4 + 0.5 * 6 - 2 = 5                 (rollout end: bootstraps from last)
        //   t2: 3 + 0.5 * 4 - 1.5 = 3.5             (cut: bootstraps, chain stops)
        //   t1: 2 + 0 - 1 = 1                       (terminal)
        //   t0: (1 + 0.5 * 1 - 0.5) + 0.25 * 1 = 1.25
        let close = |got: &[f32], want: &[f32]| {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-6, "{got:?} vs {want:?}");
            }
        };
        close(&b.advantages, &[1.25, 1.0, 3.5, 5.0]);
        close(&b.returns, &[1.75, 2.0, 5.0, 7.0]);
        // Cost:
        //   t3: 2 + 0.5 * 2 - 1 = 2
        //   t2: 0 + 0.5 * 3 - 0 = 1.5
        //   t1: 1 - 0.4 = 0.6
        //   t0: (0 + 0.5 * 0.4 - 0.2) + 0.25 * 0.6 = 0.15
        close(&b.cost_advantages, &[0.15, 0.6, 1.5, 2.0]);
        close(&b.cost_returns, &[0.35, 1.0, 1.5, 3.0]);
    }

    #[test]
    fn lambda_one_gives_discounted_returns_and_cost_discounts_apart() {
        // lambda = 1: A_t + V_t is the discounted return to the episode end (bootstrapped
        // at the cut). Cost with its own gamma 1: the undiscounted cost to go.
        let mut b = four_steps();
        let cfg = GaeConfig { gamma: 0.5, lambda: 1.0, cost_gamma: 1.0, cost_lambda: 1.0 };
        b.finish(&cfg, &[(6.0, 2.0)]);
        // Episode 1: steps 0-1, returns 1 + 0.5 * 2 = 2 and 2.
        // Episode 2: step 2 cut with V = 4: 3 + 0.5 * 4 = 5. Step 3: 4 + 0.5 * 6 = 7.
        assert_eq!(&b.returns[..], &[2.0, 2.0, 5.0, 7.0]);
        // Cost to go: 0 + 1 = 1, 1; 0 + 3 = 3; 2 + 2 = 4.
        assert_eq!(&b.cost_returns[..], &[1.0, 1.0, 3.0, 4.0]);
    }

    #[test]
    fn minibatches_cover_every_step_once_and_fill_copies_columns() {
        let mut b = four_steps();
        b.finish(&GaeConfig::default(), &[(0.0, 0.0)]);
        let mut rng = rng_for(1, 0);
        let mbs = b.minibatch_indices(3, &mut rng);
        assert_eq!(mbs.iter().map(Vec::len).collect::<Vec<_>>(), vec![3, 1]);
        let mut all: Vec<usize> = mbs.concat();
        all.sort();
        assert_eq!(all, vec![0, 1, 2, 3]);
        let mut batch = Batch::default();
        b.fill(&mbs[0], &mut batch);
        for (k, &i) in mbs[0].iter().enumerate() {
            assert_eq!(batch.obs[k], i as f32);
            assert_eq!(batch.actions[k], -(i as f32));
            assert_eq!(batch.on_policy.log_probs[k], -0.5 * i as f32);
            assert_eq!(batch.on_policy.advantages[k], b.advantages[i]);
            assert_eq!(batch.on_policy.cost_returns[k], b.cost_returns[i]);
            assert_eq!(batch.terminated[k], if i == 1 { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn shape_and_capacity_are_checked() {
        let mut b = RolloutBuffer::new(1, 2, 1);
        let s = RolloutStep {
            obs: &[0.0],
            action: &[0.0],
            log_prob: 0.0,
            reward: 0.0,
            cost: 0.0,
            value: 0.0,
            cost_value: 0.0,
            terminated: false,
            truncated: false,
            bootstrap: (0.0, 0.0),
        };
        assert_eq!(b.push(&s), Err(RolloutError::Shape { field: "obs", got: 1, want: 2 }));
        b.push(&RolloutStep { obs: &[0.0, 1.0], ..s }).unwrap();
        assert!(b.is_full());
        assert_eq!(b.push(&RolloutStep { obs: &[0.0, 1.0], ..s }), Err(RolloutError::Full(1)));
        b.clear();
        assert!(b.is_empty());
    }

    #[test]
    fn interleaved_environments_each_follow_their_own_chain() {
        // Two environments, three steps: env 0 is four_steps()' rows 0..3 pattern-free
        // rewards 1, 2, 3 with a terminal at step 1; env 1 rewards 10, 20, 30 and no end.
        // gamma = 0.5, lambda = 1, values 0: the advantage is the discounted return.
        let mut b = RolloutBuffer::with_envs(3, 2, 1, 1);
        let rows = [(1.0, false), (10.0, false), (2.0, true), (20.0, false), (3.0, false), (30.0, false)];
        for (r, terminated) in rows {
            let s = RolloutStep {
                obs: &[0.0],
                action: &[0.0],
                log_prob: 0.0,
                reward: r,
                cost: 0.0,
                value: 0.0,
                cost_value: 0.0,
                terminated,
                truncated: false,
                bootstrap: (0.0, 0.0),
            };
            b.push(&s).unwrap();
        }
        assert!(b.is_full() && b.n_envs() == 2);
        let cfg = GaeConfig { gamma: 0.5, lambda: 1.0, cost_gamma: 0.5, cost_lambda: 1.0 };
        b.finish(&cfg, &[(8.0, 0.0), (40.0, 0.0)]);
        // env 0: step 2 = 3 + 0.5 * 8 = 7; step 1 terminal = 2; step 0 = 1 + 0.5 * 2 = 2.
        // env 1: step 2 = 30 + 20 = 50; step 1 = 20 + 25 = 45; step 0 = 10 + 22.5 = 32.5.
        assert_eq!(&b.returns[..6], &[2.0, 32.5, 2.0, 45.0, 7.0, 50.0]);
    }
}
