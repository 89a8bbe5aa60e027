//! The off-policy runner: any [`OffPolicy`] learner (no RAIL layer, no human) trained on
//! any [`Env`] with Stable-Baselines3's `learn` loop: `learning_starts` uniformly random
//! steps, then one policy step and `gradient_steps` updates every `train_freq` steps. A
//! time-limit cut is stored as non-terminal (SB3's `handle_timeout_termination`).
//!
//! Seeds: episode `e` of training resets the env with `episode_seed(seed, e)` (evaluation
//! uses [`super::episodes`]' own seeds); exploration noise and replay sampling use their
//! own RNG streams.

use super::episodes::episode_seed;
use crate::algo::{OffPolicy, UpdateStats};
use crate::buffer::{Batch, Replay, Transition};
use crate::rng::{rng_for, TrainRng};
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

/// Where the loop is, for progress displays (`S`: the learner's update statistics).
#[derive(Clone, Debug, PartialEq)]
pub struct Progress<S> {
    /// Env steps done.
    pub step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Return of the last finished episode.
    pub last_return: Option<f32>,
    /// Stats of the last update.
    pub last_update: Option<S>,
}

impl<S> Default for Progress<S> {
    fn default() -> Self {
        Self { step: 0, episodes: 0, last_return: None, last_update: None }
    }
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
    /// Costs of the finished training episodes.
    pub episode_costs: Vec<f32>,
    /// Wall time of the loop in seconds.
    pub wall_s: f64,
}

const STREAM_EXPLORE: u64 = 11;
const STREAM_REPLAY: u64 = 12;

/// Train `algo` on `env` storing into `replay`, calling `progress` after every env step.
pub fn train<E: Env, A: OffPolicy>(
    env: &mut E,
    algo: &mut A,
    replay: &mut Replay,
    cfg: &RunnerConfig,
    mut progress: impl FnMut(&Progress<A::Stats>),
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
    let (mut ep_return, mut ep_cost) = (0.0f32, 0.0f32);
    let t0 = Instant::now();
    env.reset(episode_seed(cfg.seed, 0), &mut obs);
    for step in 0..cfg.total_steps {
        if step < cfg.learning_starts {
            for a in action.iter_mut() {
                *a = explore.random_range(-1.0..=1.0);
            }
        } else {
            algo.act(&obs, false, &mut explore, &mut action);
        }
        let out = env.step(&action, &mut next_obs);
        ep_return += out.reward;
        ep_cost += out.cost;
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
            report.episode_costs.push(ep_cost);
            (ep_return, ep_cost) = (0.0, 0.0);
            env.reset(episode_seed(cfg.seed, prog.episodes), &mut obs);
        } else {
            core::mem::swap(&mut obs, &mut next_obs);
        }
        let done_steps = step + 1;
        if done_steps > cfg.learning_starts && done_steps.checked_rem(cfg.train_freq) == Some(0) && !replay.is_empty() {
            for _ in 0..cfg.gradient_steps {
                replay.sample(cfg.batch_size, &mut batch, &mut sample_rng).expect("buffer is not empty");
                let stats = algo.update(&batch);
                replay.update_priorities(&batch.indices, stats.td_abs());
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
