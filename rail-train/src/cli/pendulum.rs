//! `rail pendulum`: SAC on Pendulum-v1 with Stable-Baselines3's settings, one run per
//! seed, mean evaluation return over deterministic episodes.
//!
//! Run directory (`--out`, default `runs/pendulum`, never overwritten: `-2`, `-3`...
//! are appended): `config.json`, `metrics.json` (per seed: evaluation returns and their
//! mean, training episode returns, wall time, updates per second) and
//! `seed-N/checkpoint.safetensors` (the complete agent, see [`crate::checkpoint`]).

use super::{fresh_run_dir, write_json, CliError};
use crate::algo::{Sac, SacConfig};
use crate::buffer::{PriorityConfig, Replay, ReplayConfig};
use crate::envs::Pendulum;
use crate::runner::off_policy::{self, RunnerConfig};
use crate::runner::{evaluate, mean};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::path::PathBuf;

/// Options of `rail pendulum` (defaults: SB3's SAC with rl-zoo's Pendulum settings).
#[derive(Debug, Clone, Args, Serialize)]
pub struct PendulumArgs {
    /// Seeds to train, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
    pub seeds: Vec<u64>,
    /// Environment steps per seed.
    #[arg(long, default_value_t = 20_000)]
    pub steps: u64,
    /// Deterministic evaluation episodes per seed.
    #[arg(long, default_value_t = 10)]
    pub eval_episodes: u64,
    /// Learning rate of actor, critics and entropy coefficient.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Minibatch size.
    #[arg(long, default_value_t = 256)]
    pub batch_size: usize,
    /// Hidden layer widths, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub hidden: Vec<usize>,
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
    /// Gradient updates done.
    pub updates: u64,
    /// Final entropy coefficient.
    pub final_alpha: f32,
}

/// Train and evaluate one seed (no files written); `bar` shows progress.
pub fn run_seed(args: &PendulumArgs, seed: u64, bar: &ProgressBar) -> Result<(SeedResult, Sac), CliError> {
    let sac_cfg = sac_config(args, seed);
    let mut sac = Sac::new(sac_cfg)?;
    let mut replay = Replay::new(ReplayConfig {
        priority: args.prioritized.then(|| PriorityConfig { beta_steps: args.steps, ..PriorityConfig::default() }),
        ..ReplayConfig::uniform(args.buffer_size.min(args.steps.max(1) as usize), 3, 1)
    })?;
    let rc = RunnerConfig {
        total_steps: args.steps,
        learning_starts: args.learning_starts,
        batch_size: args.batch_size,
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
    let returns = evaluate(&mut env, &mut sac, args.eval_episodes, seed);
    let m = mean(&returns);
    let sd = (returns.iter().map(|r| (r - m) * (r - m)).sum::<f32>() / returns.len().max(1) as f32).sqrt();
    Ok((
        SeedResult {
            seed,
            eval_mean_return: m,
            eval_std_return: sd,
            eval_returns: returns,
            train_episode_returns: report.episode_returns,
            train_wall_s: report.wall_s,
            steps_per_s: report.steps as f64 / report.wall_s.max(1e-9),
            updates: report.updates,
            final_alpha: sac.alpha(),
        },
        sac,
    ))
}

/// The SAC config `rail pendulum` uses for `seed`.
pub fn sac_config(args: &PendulumArgs, seed: u64) -> SacConfig {
    SacConfig {
        obs_dim: 3,
        act_dim: 1,
        hidden: args.hidden.clone(),
        actor_lr: args.lr,
        critic_lr: args.lr,
        alpha_lr: args.lr,
        threads: args.threads,
        seed,
        ..SacConfig::default()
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
    if args.batch_size == 0 || args.buffer_size == 0 {
        return Err("--batch-size and --buffer-size must be positive".into());
    }
    sac_config(args, 0).validate()?;
    let dir = fresh_run_dir(&args.out)?;
    write_json(&dir.join("config.json"), &serde_json::json!({ "args": args, "sac": sac_config(args, args.seeds[0]) }))?;
    let mut results = Vec::new();
    for &seed in &args.seeds {
        let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(args.steps) };
        bar.set_style(
            ProgressStyle::with_template("seed {prefix} [{bar:30}] {pos}/{len} steps {per_sec} eta {eta} {msg}")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_prefix(seed.to_string());
        let (res, sac) = run_seed(args, seed, &bar)?;
        bar.finish_and_clear();
        println!(
            "seed {seed}: mean eval return {:.1} (std {:.1}, {} episodes), {:.1} s, {:.1} steps/s",
            res.eval_mean_return, res.eval_std_return, args.eval_episodes, res.train_wall_s, res.steps_per_s
        );
        sac.save(&dir.join(format!("seed-{seed}")).join("checkpoint.safetensors"))?;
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
