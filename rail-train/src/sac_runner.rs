//! Plain SAC (no RAIL layer) trained and evaluated on any [`Env`], with
//! Stable-Baselines3's `learn` loop: `learning_starts` uniformly random steps, then one
//! policy step and `gradient_steps` updates every `train_freq` steps. A time-limit cut is
//! stored as non-terminal (SB3's `handle_timeout_termination`).
//!
//! Seeds: episode `e` of training resets the env with `episode_seed(seed, e)`, evaluation
//! episode `e` with `episode_seed(seed ^ EVAL_SALT, e)`, so training and evaluation never
//! share start states; exploration noise and replay sampling use their own RNG streams.

use crate::replay::{Replay, Transition};
use crate::rng::{rng_for, TrainRng};
use crate::sac::{Batch, Sac, UpdateStats};
use rail_sim::Env;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of the training loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunnerConfig {
    /// Environment steps to take.
    pub total_steps: u64,
    /// Uniformly random steps before learning (SB3: 100).
    pub learning_starts: u64,
    /// Minibatch size (SB3: 256).
    pub batch_size: usize,
    /// Update every this many env steps (SB3: 1; 0 never updates).
    pub train_freq: u64,
    /// Updates each time (SB3: 1).
    pub gradient_steps: u64,
    /// Seed of env resets, exploration and replay sampling.
    pub seed: u64,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        Self { total_steps: 20_000, learning_starts: 100, batch_size: 256, train_freq: 1, gradient_steps: 1, seed: 0 }
    }
}

/// Where the loop is, for progress displays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Progress {
    /// Env steps done.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Return of the last finished episode.
    pub last_return: Option<f32>,
    /// Stats of the last update.
    pub last_update: Option<UpdateStats>,
}

/// What a training run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Env steps taken.
    pub steps: u64,
    /// Gradient updates done.
    pub updates: u64,
    /// Returns of the finished training episodes.
    pub episode_returns: Vec<f32>,
    /// Wall time of the loop in seconds.
    pub wall_s: f64,
}

/// Salt separating evaluation episode seeds from training ones.
pub const EVAL_SALT: u64 = 0x5eed_e7a1;

/// Seed of episode `e` of a run seeded `seed` (SplitMix64 of the pair).
pub fn episode_seed(seed: u64, e: u64) -> u64 {
    let mut z = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(e).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const STREAM_EXPLORE: u64 = 11;
const STREAM_REPLAY: u64 = 12;

/// Train `sac` on `env` storing into `replay`, calling `progress` after every env step.
pub fn train<E: Env>(
    env: &mut E,
    sac: &mut Sac,
    replay: &mut Replay,
    cfg: &RunnerConfig,
    mut progress: impl FnMut(&Progress),
) -> TrainReport {
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut explore: TrainRng = rng_for(cfg.seed, STREAM_EXPLORE);
    let mut sample_rng: TrainRng = rng_for(cfg.seed, STREAM_REPLAY);
    let mut obs = vec![0.0f32; od];
    let mut next_obs = vec![0.0f32; od];
    let mut action = vec![0.0f32; ad];
    let mut batch = Batch::with_capacity(cfg.batch_size, od, ad);
    let mut prog = Progress::default();
    let mut report = TrainReport::default();
    let mut ep_return = 0.0f32;
    let t0 = Instant::now();
    env.reset(episode_seed(cfg.seed, 0), &mut obs);
    for step in 0..cfg.total_steps {
        if step < cfg.learning_starts {
            for a in action.iter_mut() {
                *a = explore.random_range(-1.0..=1.0);
            }
        } else {
            sac.act(&obs, false, &mut explore, &mut action);
        }
        let out = env.step(&action, &mut next_obs);
        ep_return += out.reward;
        replay
            .push(&Transition {
                obs: &obs,
                action: &action,
                reward: out.reward,
                cost: out.cost,
                next_obs: &next_obs,
                terminated: out.terminated,
                rail: None,
            })
            .expect("env dimensions match the replay buffer");
        if out.done() {
            prog.episodes += 1;
            prog.last_return = Some(ep_return);
            report.episode_returns.push(ep_return);
            ep_return = 0.0;
            env.reset(episode_seed(cfg.seed, prog.episodes), &mut obs);
        } else {
            core::mem::swap(&mut obs, &mut next_obs);
        }
        let done_steps = step + 1;
        if done_steps > cfg.learning_starts && done_steps.checked_rem(cfg.train_freq) == Some(0) && !replay.is_empty() {
            for _ in 0..cfg.gradient_steps {
                replay.sample(cfg.batch_size, &mut batch, &mut sample_rng).expect("buffer is not empty");
                let stats = sac.update(&batch);
                replay.update_priorities(&batch.indices, &stats.td_abs);
                prog.last_update = Some(stats);
                report.updates += 1;
            }
        }
        prog.step = done_steps;
        progress(&prog);
    }
    report.steps = cfg.total_steps;
    report.wall_s = t0.elapsed().as_secs_f64();
    report
}

/// Returns of `episodes` evaluation episodes with the deterministic policy `tanh(mean)`.
pub fn evaluate<E: Env>(env: &mut E, sac: &mut Sac, episodes: u64, seed: u64) -> Vec<f32> {
    let mut rng = rng_for(seed, 0); // unused by deterministic actions, required by `act`
    evaluate_with(env, episodes, seed, |obs, a| sac.act(obs, true, &mut rng, a))
}

/// Returns of `episodes` evaluation episodes of an arbitrary policy `policy(obs, action)`.
pub fn evaluate_with<E: Env>(
    env: &mut E,
    episodes: u64,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]),
) -> Vec<f32> {
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut obs = vec![0.0f32; od];
    let mut next = vec![0.0f32; od];
    let mut action = vec![0.0f32; ad];
    (0..episodes)
        .map(|e| {
            env.reset(episode_seed(seed ^ EVAL_SALT, e), &mut obs);
            let mut ret = 0.0f32;
            loop {
                policy(&obs, &mut action);
                let out = env.step(&action, &mut next);
                ret += out.reward;
                core::mem::swap(&mut obs, &mut next);
                if out.done() {
                    break ret;
                }
            }
        })
        .collect()
}

/// Mean of a slice (0 for an empty one).
pub fn mean(xs: &[f32]) -> f32 {
    if xs.is_empty() {
        0.0
    } else {
        xs.iter().sum::<f32>() / xs.len() as f32
    }
}
