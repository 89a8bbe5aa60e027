//! `rail train`: train a RAIL agent into a run directory, or resume one.

use super::CliError;
use crate::rail_loop::{LoopConfig, RailTrainer};
use crate::run_dir::RunDir;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Options of `rail train`. Unset options keep the paper's setup (30,000 steps, batch
/// 1024, 256x256 networks, lr 1e-4, learning starts 100).
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Environment steps to train for (with --resume: the new total).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Attack during training: none, can, spoof, mask, blind, freeze, combined.
    #[arg(long)]
    pub attack: Option<String>,
    /// Put the CAN injection at the actuator instead of before the safety layer.
    #[arg(long)]
    pub can_at_actuator: bool,
    /// Master seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory of a new run (a suffix is added if it exists).
    #[arg(long, default_value = "runs/rail")]
    pub out: PathBuf,
    /// Continue the run in DIR from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// SAC batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Hidden layer widths, comma-separated (e.g. 256,256).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Learning rate of actor, critics and entropy coefficient.
    #[arg(long)]
    pub lr: Option<f32>,
    /// Random-action steps before SAC updates start.
    #[arg(long)]
    pub learning_starts: Option<u64>,
    /// Gradient updates per environment step.
    #[arg(long)]
    pub updates_per_step: Option<usize>,
    /// Checkpoint at the first episode end after every this many steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Replay capacity.
    #[arg(long)]
    pub replay_capacity: Option<usize>,
    /// Uniform replay instead of risk-prioritized.
    #[arg(long)]
    pub uniform_replay: bool,
    /// Train without the simulated human.
    #[arg(long)]
    pub no_human: bool,
    /// Dual reward: takeover penalty weight.
    #[arg(long)]
    pub w_takeover: Option<f32>,
    /// Dual reward: safety-event penalty weight.
    #[arg(long)]
    pub w_event: Option<f32>,
    /// Dual reward: low-IRS shaping weight.
    #[arg(long)]
    pub w_irs: Option<f32>,
    /// Dual reward: shield-use penalty weight (0 = the "w/o shield penalty" ablation).
    #[arg(long)]
    pub w_shield: Option<f32>,
    /// Traffic density (vehicles per 10 m of lane).
    #[arg(long)]
    pub density: Option<f64>,
    /// SAC compute threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Weight of the behaviour-cloning term on takeover transitions (0: plain SAC).
    #[arg(long)]
    pub bc_weight: Option<f32>,
    /// Standardise SAC's observations with the expert drive's statistics.
    #[arg(long)]
    pub obs_norm: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    /// `base` with every option given on the command line applied.
    pub fn apply(&self, mut c: LoopConfig) -> LoopConfig {
        if let Some(v) = self.steps {
            c.steps = v;
        }
        if let Some(v) = &self.attack {
            c.attack = v.clone();
        }
        if self.can_at_actuator {
            c.can_at_actuator = true;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.batch {
            c.batch = v;
        }
        if let Some(v) = &self.hidden {
            c.hidden = v.clone();
        }
        if let Some(v) = self.lr {
            c.lr = v;
        }
        if let Some(v) = self.bc_weight {
            c.bc_weight = v;
        }
        if self.obs_norm {
            c.obs_norm = true;
        }
        if let Some(v) = self.learning_starts {
            c.learning_starts = v;
        }
        if let Some(v) = self.updates_per_step {
            c.updates_per_step = v;
        }
        if let Some(v) = self.checkpoint_every {
            c.checkpoint_every = v;
        }
        if let Some(v) = self.replay_capacity {
            c.replay_capacity = v;
        }
        if self.uniform_replay {
            c.priority = None;
        }
        if self.no_human {
            c.human_in_training = false;
        }
        if let Some(v) = self.w_takeover {
            c.reward.takeover = v;
        }
        if let Some(v) = self.w_event {
            c.reward.safety_event = v;
        }
        if let Some(v) = self.w_irs {
            c.reward.low_irs = v;
        }
        if let Some(v) = self.w_shield {
            c.reward.shield_use = v;
        }
        if let Some(v) = self.density {
            c.sim.traffic_density = v;
        }
        if let Some(v) = self.threads {
            c.threads = v;
        }
        c
    }
}

/// Train `t` in `dir` up to its config's `steps`: progress lines into `metrics.jsonl`,
/// a checkpoint at the first episode end after every `checkpoint_every` steps and one at
/// the end.
pub fn train_in(dir: &RunDir, mut t: RailTrainer, quiet: bool) -> Result<RailTrainer, CliError> {
    let total = t.config().steps;
    let every = t.config().checkpoint_every;
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    bar.set_style(
        ProgressStyle::with_template("train {bar:30} {pos}/{len} steps {per_sec} eta {eta} {msg}")
            .map_err(|e| e.to_string())?,
    );
    bar.set_position(t.counters().env_steps);
    let next_after = |steps: u64| steps.checked_div(every).map_or(u64::MAX, |q| (q + 1) * every);
    let mut next_ck = next_after(t.counters().env_steps);
    let mut err: Option<CliError> = None;
    t.run_until(
        total,
        |_| true,
        |tr, p| {
            if let Err(e) = dir.append_progress(p) {
                err.get_or_insert(e.into());
            }
            if tr.counters().env_steps >= next_ck {
                if let Err(e) = dir.save_checkpoint(tr) {
                    err.get_or_insert(e.into());
                }
                next_ck = next_after(tr.counters().env_steps);
            }
            bar.set_position(tr.counters().env_steps);
            bar.set_message(format!(
                "ep {} ret {:.1} TO {} viol {}",
                p.counters.episodes, p.episode_return, p.counters.takeovers, p.counters.safety_violations
            ));
        },
    )?;
    if let Some(e) = err {
        return Err(e);
    }
    dir.save_checkpoint(&t)?;
    bar.finish_and_clear();
    Ok(t)
}

/// `rail train`.
pub fn run(args: &TrainArgs) -> Result<(), CliError> {
    let t0 = std::time::Instant::now();
    let (dir, t) = match &args.resume {
        Some(d) => {
            let dir = RunDir::open(d)?;
            let cfg = args.apply(dir.read_config()?);
            dir.write_config(&cfg)?;
            let t = match dir.latest_checkpoint()? {
                Some(ck) => {
                    eprintln!("resuming {} from {}", dir.path().display(), ck.display());
                    dir.resume(cfg, &ck)?
                }
                None => {
                    eprintln!("no checkpoint in {}: starting over", dir.path().display());
                    dir.truncate_progress(0)?;
                    RailTrainer::new(cfg)?
                }
            };
            (dir, t)
        }
        None => {
            let cfg = args.apply(LoopConfig::default());
            let dir = RunDir::create(super::fresh_run_dir(&args.out)?)?;
            dir.write_config(&cfg)?;
            (dir, RailTrainer::new(cfg)?)
        }
    };
    let t = train_in(&dir, t, args.quiet)?;
    let c = t.counters();
    println!(
        "trained {} steps ({} episodes, {} updates) in {:.1} s: {} safety violations, {} takeovers; run directory {}",
        c.env_steps,
        c.episodes,
        c.updates,
        t0.elapsed().as_secs_f64(),
        c.safety_violations,
        c.takeovers,
        dir.path().display()
    );
    Ok(())
}
