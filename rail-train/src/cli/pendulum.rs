//! `rail pendulum`: SAC (`--algo sac`, the default) or PPO (`--algo ppo`) on Pendulum-v1
//! with rl-baselines3-zoo's settings for Stable-Baselines3, one run per seed, mean
//! evaluation return over deterministic episodes.
//!
//! PPO's zoo entry: 4 environments, rollouts of 1024 steps each, 10 epochs of minibatches
//! of 64, gamma 0.9, GAE lambda 0.95, learning rate 1e-3, clip 0.2, no entropy bonus,
//! 100K steps, and gSDE exploration, which rail-train does not implement: the Gaussian's
//! state-independent std starts at 0.5 in the normalised action (SB3's std 1 in
//! Pendulum's torque units, `[-2, 2]`).
//!
//! Run directory (`--out`, default `runs/pendulum`, never overwritten: `-2`, `-3`...
//! are appended): `config.json`, `metrics.json` (per seed: evaluation returns and their
//! mean, training episode returns, wall time, updates per second) and
//! `seed-N/checkpoint.safetensors` (the complete agent, see [`crate::checkpoint`]).

use super::{fresh_run_dir, write_json, CliError};
use crate::algo::{Ppo, PpoConfig, Sac, SacConfig};
use crate::buffer::{PriorityConfig, Replay, ReplayConfig};
use crate::envs::Pendulum;
use crate::runner::off_policy::{self, RunnerConfig};
use crate::runner::on_policy::{self, OnPolicyConfig};
use crate::runner::{evaluate, mean};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::PathBuf;

/// The learner `rail pendulum` trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PendulumAlgo {
    /// Soft Actor-Critic (rl-zoo: 20K steps, lr 1e-3, batch 256, [256, 256]).
    Sac,
    /// PPO (rl-zoo: 100K steps, 4 envs x 1024 steps, batch 64, [64, 64], gamma 0.9).
    Ppo,
}

/// Options of `rail pendulum` (defaults: SB3 with rl-zoo's Pendulum settings for the
/// chosen algorithm; an unset option takes that algorithm's value).
#[derive(Debug, Clone, Args, Serialize)]
pub struct PendulumArgs {
    /// The learner.
    #[arg(long, value_enum, default_value = "sac")]
    pub algo: PendulumAlgo,
    /// Seeds to train, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub seeds: Vec<u64>,
    /// Environment steps per seed (SAC 20,000; PPO 100,000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Deterministic evaluation episodes per seed.
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: u64,
    /// Learning rate of every network (both: 1e-3).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Minibatch size (SAC 256; PPO 64).
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Hidden layer widths, comma separated (SAC 256,256; PPO 64,64).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// PPO: environments stepped together.
    #[arg(long, default_value_t = 4)]
    pub n_envs: usize,
    /// PPO: steps of each environment per rollout.
    #[arg(long, default_value_t = 1024)]
    pub n_steps: usize,
    /// Random steps before learning.
    #[arg(long, default_value_t = 100)]
    pub learning_starts: u64,
    /// Replay capacity.
    #[arg(long, default_value_t = 1_000_000)]
    pub buffer_size: usize,
    /// Compute threads per agent (1 or 2).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Use prioritized replay (plain TD-error priorities: Pendulum has no risk signals).
    #[arg(long)]
    pub prioritized: bool,
    /// Run directory.
    #[arg(long, default_value = "runs/pendulum")]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// Result of one seed.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    /// The seed.
    pub seed: u64,
    /// Mean deterministic evaluation return.
    pub eval_mean_return: f32,
    /// Standard deviation of the evaluation returns.
    pub eval_std_return: f32,
    /// Each evaluation episode's return.
    pub eval_returns: Vec<f32>,
    /// Returns of the training episodes, in order.
    pub train_episode_returns: Vec<f32>,
    /// Training wall time (s).
    pub train_wall_s: f64,
    /// Env steps per second including updates.
    pub steps_per_s: f64,
    /// Gradient updates done (SAC) or rollouts learned from (PPO).
    pub updates: u64,
    /// Final entropy coefficient (SAC) or mean policy std (PPO).
    pub final_alpha: f32,
}

impl PendulumArgs {
    /// Environment steps per seed.
    pub fn steps(&self) -> u64 {
        self.steps.unwrap_or(match self.algo {
            PendulumAlgo::Sac => 20_000,
            PendulumAlgo::Ppo => 100_000,
        })
    }

    /// Minibatch size.
    pub fn batch_size(&self) -> usize {
        self.batch_size.unwrap_or(match self.algo {
            PendulumAlgo::Sac => 256,
            PendulumAlgo::Ppo => 64,
        })
    }

    /// Hidden widths.
    pub fn hidden(&self) -> Vec<usize> {
        self.hidden.clone().unwrap_or(match self.algo {
            PendulumAlgo::Sac => vec![256, 256],
            PendulumAlgo::Ppo => vec![64, 64],
        })
    }
}

/// A trained Pendulum agent.
pub enum Trained {
    /// SAC.
    Sac(Box<Sac>),
    /// PPO.
    Ppo(Box<Ppo>),
}

impl Trained {
    /// Write the complete agent to `path`.
    pub fn save(&self, path: &std::path::Path) -> Result<(), CliError> {
        match self {
            Trained::Sac(a) => a.save(path)?,
            Trained::Ppo(a) => a.save(path)?,
        }
        Ok(())
    }
}

fn eval_result(
    args: &PendulumArgs,
    seed: u64,
    env: &mut Pendulum,
    policy: &mut impl crate::policy::Policy,
    train: (Vec<f32>, f64, u64, u64, f32),
) -> SeedResult {
    let (train_episode_returns, wall, steps, updates, final_alpha) = train;
    let returns = evaluate(env, policy, args.eval_episodes, seed);
    let m = mean(&returns);
    let sd = (returns.iter().map(|r| (r - m) * (r - m)).sum::<f32>() / returns.len().max(1) as f32).sqrt();
    SeedResult {
        seed,
        eval_mean_return: m,
        eval_std_return: sd,
        eval_returns: returns,
        train_episode_returns,
        train_wall_s: wall,
        steps_per_s: steps as f64 / wall.max(1e-9),
        updates,
        final_alpha,
    }
}

/// Train and evaluate one seed (no files written); `bar` shows progress.
pub fn run_seed(args: &PendulumArgs, seed: u64, bar: &ProgressBar) -> Result<(SeedResult, Trained), CliError> {
    match args.algo {
        PendulumAlgo::Sac => run_sac(args, seed, bar),
        PendulumAlgo::Ppo => run_ppo(args, seed, bar),
    }
}

fn run_sac(args: &PendulumArgs, seed: u64, bar: &ProgressBar) -> Result<(SeedResult, Trained), CliError> {
    let mut sac = Sac::new(sac_config(args, seed))?;
    let steps = args.steps();
    let mut replay = Replay::new(ReplayConfig {
        priority: args.prioritized.then(|| PriorityConfig { beta_steps: steps, ..PriorityConfig::default() }),
        ..ReplayConfig::uniform(args.buffer_size.min(steps.max(1) as usize), 3, 1)
    })?;
    let rc = RunnerConfig {
        total_steps: steps,
        learning_starts: args.learning_starts,
        batch_size: args.batch_size(),
        seed,
        ..RunnerConfig::default()
    };
    let mut env = Pendulum::new();
    let report = off_policy::train(&mut env, &mut sac, &mut replay, &rc, |p| {
        if p.step % 100 == 0 || p.step == rc.total_steps {
            bar.set_position(p.step);
            if let Some(r) = p.last_return {
                bar.set_message(format!("last return {r:8.1}"));
            }
        }
    });
    let alpha = sac.alpha();
    let train = (report.episode_returns, report.wall_s, report.steps, report.updates, alpha);
    let res = eval_result(args, seed, &mut env, &mut sac, train);
    Ok((res, Trained::Sac(Box::new(sac))))
}

fn run_ppo(args: &PendulumArgs, seed: u64, bar: &ProgressBar) -> Result<(SeedResult, Trained), CliError> {
    let mut ppo = Ppo::new(ppo_config(args, seed))?;
    // rl-baselines3-zoo's Pendulum-v1 entry does not normalise.
    let rc = OnPolicyConfig {
        total_steps: args.steps(),
        rollout_steps: args.n_steps,
        n_envs: args.n_envs,
        seed,
        normalize: None,
    };
    let mut envs: Vec<Pendulum> = (0..args.n_envs).map(|_| Pendulum::new()).collect();
    let per_rollout = (args.n_steps * args.n_envs) as u64;
    let report = on_policy::train_vec(&mut envs, &mut ppo, &rc, |_, s, done| {
        bar.set_position((done.rollouts * per_rollout).min(rc.total_steps));
        bar.set_message(format!("explained variance {:5.2}", s.explained_variance));
    });
    let std = ppo.log_std().iter().map(|l| l.exp()).sum::<f32>() / ppo.log_std().len() as f32;
    let train = (report.episode_returns, report.wall_s, report.steps, report.rollouts, std);
    let res = eval_result(args, seed, &mut envs[0], &mut ppo, train);
    Ok((res, Trained::Ppo(Box::new(ppo))))
}

/// The SAC config `rail pendulum` uses for `seed`.
pub fn sac_config(args: &PendulumArgs, seed: u64) -> SacConfig {
    SacConfig {
        obs_dim: 3,
        act_dim: 1,
        hidden: args.hidden(),
        actor_lr: args.lr,
        critic_lr: args.lr,
        alpha_lr: args.lr,
        threads: args.threads,
        seed,
        ..SacConfig::default()
    }
}

/// The PPO config `rail pendulum --algo ppo` uses for `seed` (module docs).
pub fn ppo_config(args: &PendulumArgs, seed: u64) -> PpoConfig {
    PpoConfig {
        obs_dim: 3,
        act_dim: 1,
        pi_hidden: args.hidden(),
        vf_hidden: args.hidden(),
        lr: args.lr,
        batch_size: args.batch_size(),
        gamma: 0.9,
        gae_lambda: 0.95,
        log_std_init: 0.5f32.ln(),
        seed,
        ..PpoConfig::default()
    }
}

#[derive(Serialize)]
struct Metrics<'a> {
    mean_eval_return: f32,
    seeds: &'a [SeedResult],
}

/// `rail pendulum`.
pub fn run(args: &PendulumArgs) -> Result<(), CliError> {
    if args.seeds.is_empty() {
        return Err("--seeds needs at least one seed".into());
    }
    if args.eval_episodes == 0 {
        return Err("--eval-episodes must be at least 1".into());
    }
    if args.batch_size() == 0 || args.buffer_size == 0 || args.n_envs == 0 || args.n_steps == 0 {
        return Err("--batch-size, --buffer-size, --n-envs and --n-steps must be positive".into());
    }
    let learner = match args.algo {
        PendulumAlgo::Sac => {
            sac_config(args, 0).validate()?;
            serde_json::json!({ "sac": sac_config(args, args.seeds[0]) })
        }
        PendulumAlgo::Ppo => {
            ppo_config(args, 0).validate()?;
            serde_json::json!({ "ppo": ppo_config(args, args.seeds[0]) })
        }
    };
    let dir = fresh_run_dir(&args.out)?;
    write_json(&dir.join("config.json"), &serde_json::json!({ "args": args, "learner": learner }))?;
    let mut results = Vec::new();
    for &seed in &args.seeds {
        let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(args.steps()) };
        bar.set_style(
            ProgressStyle::with_template("seed {prefix} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta} {msg}")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_prefix(seed.to_string());
        let (res, agent) = run_seed(args, seed, &bar)?;
        bar.finish_and_clear();
        println!(
            "seed {seed}: mean eval return {:.1} (std {:.1}, {} episodes), {:.1} s, {:.1} steps/s",
            res.eval_mean_return, res.eval_std_return, args.eval_episodes, res.train_wall_s, res.steps_per_s
        );
        agent.save(&dir.join(format!("seed-{seed}")).join("checkpoint.safetensors"))?;
        results.push(res);
    }
    let overall = results.iter().map(|r| r.eval_mean_return).sum::<f32>() / results.len() as f32;
    write_json(&dir.join("metrics.json"), &Metrics { mean_eval_return: overall, seeds: &results })?;
    println!("\n| seed | eval return (mean of {}) | train wall (s) | steps/s |", args.eval_episodes);
    println!("|---|---|---|---|");
    for r in &results {
        println!("| {} | {:.1} | {:.1} | {:.1} |", r.seed, r.eval_mean_return, r.train_wall_s, r.steps_per_s);
    }
    println!("| mean | {overall:.1} | | |");
    println!("\nrun directory: {}", dir.display());
    Ok(())
}
