//! The on-policy runner: any [`OnPolicy`] learner on `n_envs` copies of any [`Env`]
//! stepped together (in parallel with rayon when there are several). Each step it samples
//! every environment's action with [`OnPolicy::explore`] (in environment order, from one
//! seeded RNG), steps the environments with the actions clipped to `[-1, 1]`, and stores
//! the raw actions with their log-probabilities and value estimates in a
//! [`RolloutBuffer`]; after `rollout_steps` steps of each environment it bootstraps from
//! the states after the last step, computes the reward and cost advantages
//! ([`RolloutBuffer::finish`]) and hands the rollout to the learner's update; a shorter
//! last rollout ends the run (Stable-Baselines3's `collect_rollouts` and `learn`).
//!
//! With [`OnPolicyConfig::normalize`] the observations and rewards go through
//! [`VecNormalize`] (SB3's wrapper of the same name) between the environments and
//! everything else: the learner acts on, and the rollout stores, standardised
//! observations and scaled rewards; the episode returns reported stay the environment's.
//!
//! A time-limit cut stores the values of the state it cut off (the rollout buffer
//! bootstraps from them); a terminal state bootstraps from nothing. Environment `e`'s
//! `k`-th episode has seed [`super::episodes::episode_seed`]`(seed, k n_envs + e)`: one
//! environment gives the off-policy runner's sequence, and the run is the same whatever
//! the thread count.

use super::episodes::episode_seed;
use super::vec_normalize::{VecNormalize, VecNormalizeConfig};
use crate::algo::{OnPolicy, UpdateStats};
use crate::buffer::{RolloutBuffer, RolloutStep};
use crate::rng::rng_for;
use rail_sim::{Env, StepOutcome};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of the on-policy loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnPolicyConfig {
    /// Environment steps to take, all environments together (SB3's `total_timesteps`).
    pub total_steps: u64,
    /// Steps of each environment per rollout (SB3's PPO `n_steps`: 2048).
    pub rollout_steps: usize,
    /// Environments stepped together (SB3's `n_envs`).
    pub n_envs: usize,
    /// Seed of env resets and of the action noise.
    pub seed: u64,
    /// Running standardisation of observations and rewards (SB3's `VecNormalize`);
    /// `None` passes them through.
    pub normalize: Option<VecNormalizeConfig>,
}

impl Default for OnPolicyConfig {
    fn default() -> Self {
        Self { total_steps: 100_000, rollout_steps: 2048, n_envs: 1, seed: 0, normalize: None }
    }
}

/// Where a run stands when a rollout's update is done (what [`train_vec`]'s callback
/// sees).
pub struct RolloutDone<'a, E> {
    /// Rollouts updated on so far.
    pub rollouts: u64,
    /// Environment steps so far, all environments together.
    pub steps: u64,
    /// The environments.
    pub envs: &'a [E],
    /// The running statistics, when the run standardises.
    pub normalizer: Option<&'a VecNormalize>,
}

/// What an on-policy run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OnPolicyReport {
    /// Env steps taken.
    pub steps: u64,
    /// Rollouts handed to the learner (updates).
    pub rollouts: u64,
    /// Returns of the finished training episodes, in the order they finished
    /// (environment order within a step).
    pub episode_returns: Vec<f32>,
    /// Costs of the finished training episodes.
    pub episode_costs: Vec<f32>,
    /// The last update's statistics.
    pub last_update: Vec<(String, f32)>,
    /// Wall time of the loop in seconds.
    pub wall_s: f64,
    /// The running statistics at the end, when the run standardises.
    pub normalizer: Option<VecNormalize>,
}

const STREAM_ACT: u64 = 21;

/// Train `algo` on `env`; `on_update` sees the learner, each finished rollout's
/// statistics and where the run stands.
pub fn train<E: Env + Send, A: OnPolicy>(
    env: &mut E,
    algo: &mut A,
    cfg: &OnPolicyConfig,
    on_update: impl FnMut(&A, &A::Stats, &RolloutDone<'_, E>),
) -> OnPolicyReport
where
    E::Info: Send,
{
    assert_eq!(cfg.n_envs, 1, "one environment given: set n_envs = 1 or use train_vec");
    train_vec(core::slice::from_mut(env), algo, cfg, on_update)
}

/// Train `algo` on the environments `envs` (`cfg.n_envs` of them) stepped together.
///
/// # Panics
/// If `envs` does not hold `cfg.n_envs` environments or they differ in shape.
pub fn train_vec<E: Env + Send, A: OnPolicy>(
    envs: &mut [E],
    algo: &mut A,
    cfg: &OnPolicyConfig,
    mut on_update: impl FnMut(&A, &A::Stats, &RolloutDone<'_, E>),
) -> OnPolicyReport
where
    E::Info: Send,
{
    let k = cfg.n_envs;
    assert!(k > 0 && envs.len() == k, "{} environments for n_envs = {k}", envs.len());
    let (od, ad) = (envs[0].obs_dim(), envs[0].act_dim());
    assert!(envs.iter().all(|e| e.obs_dim() == od && e.act_dim() == ad), "environments of different shapes");
    let mut rng = rng_for(cfg.seed, STREAM_ACT);
    let mut norm = cfg.normalize.clone().map(|c| VecNormalize::new(c, k, od));
    let mut buf = RolloutBuffer::with_envs(cfg.rollout_steps.max(1), k, od, ad);
    let (mut obs, mut next_obs) = (vec![0.0f32; k * od], vec![0.0f32; k * od]);
    let mut cut_obs = vec![0.0f32; od];
    let (mut raw, mut clipped) = (vec![0.0f32; k * ad], vec![0.0f32; k * ad]);
    let mut log_probs = vec![0.0f32; k];
    let mut values = vec![(0.0f32, 0.0f32); k];
    let (mut rewards, mut dones) = (vec![0.0f32; k], vec![false; k]);
    let mut report = OnPolicyReport::default();
    // Per environment: episodes begun, running return and cost.
    let mut episodes = vec![0u64; k];
    let (mut ep_return, mut ep_cost) = (vec![0.0f32; k], vec![0.0f32; k]);
    let t0 = Instant::now();
    for (e, env) in envs.iter_mut().enumerate() {
        env.reset(episode_seed(cfg.seed, e as u64), &mut obs[e * od..(e + 1) * od]);
    }
    if let Some(n) = &mut norm {
        n.observe(&mut obs);
    }
    let mut steps = 0u64;
    while steps < cfg.total_steps {
        for e in 0..k {
            let o = &obs[e * od..(e + 1) * od];
            log_probs[e] = algo.explore(o, &mut rng, &mut raw[e * ad..(e + 1) * ad]);
            values[e] = algo.values(o);
        }
        for (c, &r) in clipped.iter_mut().zip(&raw) {
            *c = r.clamp(-1.0, 1.0);
        }
        let outs: Vec<StepOutcome<E::Info>> = if k == 1 {
            vec![envs[0].step(&clipped, &mut next_obs)]
        } else {
            envs.par_iter_mut()
                .zip(clipped.par_chunks(ad))
                .zip(next_obs.par_chunks_mut(od))
                .map(|((env, a), o)| env.step(a, o))
                .collect()
        };
        for (e, out) in outs.iter().enumerate() {
            rewards[e] = out.reward;
            dones[e] = out.done();
            ep_return[e] += out.reward;
            ep_cost[e] += out.cost;
        }
        if let Some(n) = &mut norm {
            n.scale_rewards(&mut rewards, &dones);
        }
        for (e, out) in outs.iter().enumerate() {
            let truncated = out.truncated && !out.terminated;
            let bootstrap = if truncated {
                cut_obs.copy_from_slice(&next_obs[e * od..(e + 1) * od]);
                if let Some(n) = &norm {
                    n.standardise(&mut cut_obs);
                }
                algo.values(&cut_obs)
            } else {
                (0.0, 0.0)
            };
            buf.push(&RolloutStep {
                obs: &obs[e * od..(e + 1) * od],
                action: &raw[e * ad..(e + 1) * ad],
                log_prob: log_probs[e],
                reward: rewards[e],
                cost: out.cost,
                value: values[e].0,
                cost_value: values[e].1,
                terminated: out.terminated,
                truncated,
                bootstrap,
            })
            .expect("the buffer is emptied whenever it fills, and env dimensions are its own");
        }
        for e in 0..k {
            if dones[e] {
                report.episode_returns.push(ep_return[e]);
                report.episode_costs.push(ep_cost[e]);
                buf.end_episode(ep_return[e], ep_cost[e]);
                (ep_return[e], ep_cost[e]) = (0.0, 0.0);
                episodes[e] += 1;
                let seed = episode_seed(cfg.seed, episodes[e] * k as u64 + e as u64);
                envs[e].reset(seed, &mut next_obs[e * od..(e + 1) * od]);
            }
        }
        core::mem::swap(&mut obs, &mut next_obs);
        if let Some(n) = &mut norm {
            n.observe(&mut obs);
        }
        steps += k as u64;
        if buf.is_full() || steps >= cfg.total_steps {
            // `obs` holds the states after the last step (unused where that step ended
            // its episode: the buffer then bootstraps from the step itself).
            for e in 0..k {
                values[e] = algo.values(&obs[e * od..(e + 1) * od]);
            }
            buf.finish(&algo.gae(), &values);
            let stats = algo.update(&buf);
            report.rollouts += 1;
            let done = RolloutDone { rollouts: report.rollouts, steps, envs, normalizer: norm.as_ref() };
            on_update(algo, &stats, &done);
            report.last_update = stats.scalars().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
            buf.clear();
        }
    }
    report.normalizer = norm;
    report.steps = steps;
    report.wall_s = t0.elapsed().as_secs_f64();
    report
}

#[cfg(test)]
mod tests {
    //! A test learner on a trivial task: REINFORCE with a learned baseline, for a
    //! Gaussian whose mean is one parameter, on an env whose reward peaks at `a = 0.6`.
    use super::*;
    use crate::algo::{AlgoError, Algorithm, LearnerContext};
    use crate::buffer::GaeConfig;
    use crate::policy::Policy;
    use rail_sim::StepOutcome;
    use rand::Rng;
    use rand_distr::StandardNormal;
    use std::path::Path;

    /// Five steps per episode, then a time-limit cut; reward `-(a - 0.6)^2`, cost
    /// `|a| > 0.9`.
    struct Peak {
        t: u32,
    }

    impl Env for Peak {
        type Info = ();
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn reset(&mut self, _seed: u64, obs: &mut [f32]) {
            self.t = 0;
            obs[0] = 1.0;
        }
        fn step(&mut self, a: &[f32], obs: &mut [f32]) -> StepOutcome<()> {
            self.t += 1;
            obs[0] = 1.0;
            let a = a[0].clamp(-1.0, 1.0);
            StepOutcome {
                reward: -(a - 0.6) * (a - 0.6),
                cost: (a.abs() > 0.9) as u8 as f32,
                terminated: false,
                truncated: self.t == 5,
                info: (),
            }
        }
    }

    const STD: f32 = 0.3;

    #[derive(Debug)]
    struct Reinforce {
        mean: f32,
        baseline: f32,
        cfg: (),
        rollouts_seen: Vec<usize>,
    }

    #[derive(Debug)]
    struct Stats(f32);
    impl UpdateStats for Stats {
        fn scalars(&self) -> Vec<(&'static str, f32)> {
            vec![("mean", self.0)]
        }
    }

    impl Algorithm for Reinforce {
        const NAME: &'static str = "test-reinforce";
        type Config = ();
        type Stats = Stats;
        fn base_config(_: &LearnerContext) {}
        fn build(_: ()) -> Result<Self, AlgoError> {
            Ok(Self { mean: -0.5, baseline: 0.0, cfg: (), rollouts_seen: Vec::new() })
        }
        fn config(&self) -> &() {
            &self.cfg
        }
        fn save(&self, _: &Path) -> Result<(), AlgoError> {
            Err("not saved".into())
        }
        fn load(_: &Path) -> Result<Self, AlgoError> {
            Err("not saved".into())
        }
    }

    impl Policy for Reinforce {
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn act<R: Rng + ?Sized>(&mut self, _: &[f32], deterministic: bool, rng: &mut R, a: &mut [f32]) {
            let e: f32 = if deterministic { 0.0 } else { rng.sample(StandardNormal) };
            a[0] = self.mean + STD * e;
        }
        fn log_prob(&mut self, _: &[f32], a: &[f32]) -> f32 {
            let z = (a[0] - self.mean) / STD;
            -0.5 * z * z - STD.ln() - 0.918_938_5
        }
    }

    impl OnPolicy for Reinforce {
        fn values(&mut self, _: &[f32]) -> (f32, f32) {
            (self.baseline, 0.0)
        }
        fn gae(&self) -> GaeConfig {
            GaeConfig { gamma: 0.0, lambda: 0.0, ..GaeConfig::default() }
        }
        fn update(&mut self, r: &RolloutBuffer) -> Stats {
            self.rollouts_seen.push(r.len());
            let n = r.len() as f32;
            let mut batch = crate::buffer::Batch::default();
            r.fill(&(0..r.len()).collect::<Vec<_>>(), &mut batch);
            let (mut g, mut v) = (0.0f32, 0.0f32);
            for k in 0..r.len() {
                let (a, adv) = (batch.actions[k], batch.on_policy.advantages[k]);
                g += adv * (a - self.mean) / (STD * STD);
                v += batch.on_policy.returns[k] - self.baseline;
            }
            self.mean += 0.1 * g / n;
            self.baseline += 0.5 * v / n;
            Stats(self.mean)
        }
    }

    #[test]
    fn the_runner_drives_a_test_learner_to_the_optimum() {
        let mut algo = Reinforce::build(()).unwrap();
        let mut env = Peak { t: 0 };
        let cfg = OnPolicyConfig { total_steps: 3_010, rollout_steps: 100, n_envs: 1, seed: 3, normalize: None };
        let mut means = Vec::new();
        let rep = train(&mut env, &mut algo, &cfg, |_, s, done| means.push((done.rollouts, s.0)));
        // 30 full rollouts and the 10-step remainder.
        assert_eq!(rep.rollouts, 31);
        assert_eq!(algo.rollouts_seen.len(), 31);
        assert!(algo.rollouts_seen[..30].iter().all(|&n| n == 100));
        assert_eq!(algo.rollouts_seen[30], 10);
        assert_eq!(means.len(), 31);
        // Every episode is five steps, cut by the time limit.
        assert_eq!(rep.episode_returns.len(), 3_010 / 5);
        assert!((algo.mean - 0.6).abs() < 0.1, "mean {}", algo.mean);
        let first: f32 = rep.episode_returns[..20].iter().sum::<f32>() / 20.0;
        let last: f32 = rep.episode_returns[rep.episode_returns.len() - 20..].iter().sum::<f32>() / 20.0;
        assert!(last > first + 0.5, "returns {first} -> {last}");
        assert_eq!(rep.last_update, vec![("mean".to_string(), algo.mean)]);
        // Same seed, same run.
        let mut again = Reinforce::build(()).unwrap();
        let rep2 = train(&mut Peak { t: 0 }, &mut again, &cfg, |_, _, _| {});
        assert_eq!(rep2.episode_returns, rep.episode_returns);
        assert_eq!(again.mean, algo.mean);
    }
}
