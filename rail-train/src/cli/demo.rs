//! `rail demo`: train RAIL's learner (the `rail train` default, [`LoopConfig::rail`])
//! for the paper's 30,000 steps, evaluate it nominal and under CAN injection and LiDAR
//! spoofing on held-out test scenes, the agent alone with RAIL's layer and the policy
//! alone, and print the metrics.
//!
//! The learner is SAC as PVP: PVP's bounded proxy values on the takeover rows (the
//! human's action up, the agent's down), no environment reward in the critics, half of
//! each batch from the human's rows, a fixed entropy coefficient, observation v2
//! standardised with the expert drive's statistics and followed by rail-sim's planner
//! lane command, under rail-sim's default simulated human (the density rule) deciding
//! its lane changes on what the LiDAR's range shows. `--bc-weight W` adds behaviour cloning on the takeover
//! rows; `--human-legacy --human-min-takeover 5` is the human the demo had before the
//! density rule.

use super::CliError;
use crate::cli::eval::eval_in;
use crate::cli::train::train_in;
use crate::eval::EvalConfig;
use crate::rail_loop::{LoopConfig, RailTrainer};
use crate::run_dir::RunDir;
use clap::Args;
use std::path::PathBuf;

/// Options of `rail demo` (the defaults take about seven minutes on two cores).
#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Training steps (the paper's RAIL budget: 30,000).
    #[arg(long, default_value_t = 30_000)]
    pub steps: u64,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    pub hidden: Vec<usize>,
    /// SAC batch size.
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Learning rate of actor and critics (RAIL's learner's; the paper's is 1e-4).
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f32,
    /// Weight of a behaviour-cloning term on the human's takeover actions in the actor
    /// loss (0: none, RAIL's learner).
    #[arg(long, default_value_t = 0.0)]
    pub bc_weight: f32,
    /// SAC compute threads (2: the twin critics side by side).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Feed SAC raw observations instead of standardising them with the expert drive's
    /// statistics.
    #[arg(long)]
    pub raw_obs: bool,
    /// Minimum length of a takeover of the simulated human, ticks (default: the rule's,
    /// 1 for the density rule, 20 for the legacy rule; with 2 s per correction the legacy
    /// human drives ~95 % of the ticks, hence the old demo's 5).
    #[arg(long)]
    pub human_min_takeover: Option<u32>,
    /// Deviation from the expert that makes the legacy human take over (rail-sim: 0.4).
    #[arg(long)]
    pub human_deviation: Option<f32>,
    /// The simulated human follows rail-sim's legacy rule (`HumanConfig::legacy`)
    /// instead of the density rule.
    #[arg(long)]
    pub human_legacy: bool,
    /// Gradient updates per environment step.
    #[arg(long, default_value_t = 1)]
    pub updates_per_step: usize,
    /// Test scenes per setting.
    #[arg(long, default_value_t = 10)]
    pub scenes: u64,
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory (a suffix is added if it exists).
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl DemoArgs {
    /// The training config of the demo.
    pub fn loop_config(&self) -> LoopConfig {
        let base = if self.human_legacy {
            rail_sim::human::HumanConfig::legacy()
        } else {
            rail_sim::human::HumanConfig::default()
        };
        let human = rail_sim::human::HumanConfig {
            min_takeover_steps: self.human_min_takeover.unwrap_or(base.min_takeover_steps),
            deviation_threshold: self.human_deviation.unwrap_or(base.deviation_threshold),
            ..base
        };
        LoopConfig {
            human,
            seed: self.seed,
            steps: self.steps,
            batch: self.batch,
            hidden: self.hidden.clone(),
            lr: self.lr,
            bc_weight: self.bc_weight,
            updates_per_step: self.updates_per_step,
            obs_norm: !self.raw_obs,
            threads: self.threads,
            replay_capacity: self.steps.max(self.batch as u64) as usize,
            checkpoint_every: (self.steps / 2).max(1),
            ..LoopConfig::rail()
        }
    }
}

/// `rail demo`.
pub fn run(args: &DemoArgs) -> Result<(), CliError> {
    let t0 = std::time::Instant::now();
    let cfg = args.loop_config();
    let dir = RunDir::create(super::fresh_run_dir(&args.out)?)?;
    dir.write_config(&cfg)?;
    eprintln!(
        "rail demo: training RAIL's learner (SAC as PVP with the lane command, {:?}, batch {}) for {} steps on rail-sim's training scenes, simulated human on",
        cfg.hidden, cfg.batch, cfg.steps
    );
    let t = train_in(&dir, RailTrainer::new(cfg)?, args.quiet)?;
    let t_train = t0.elapsed().as_secs_f64();
    let c = t.counters();
    drop(t);
    let ecfg = EvalConfig { scenes: args.scenes, ..EvalConfig::default() };
    eprintln!("evaluating on {} held-out test scenes per setting: nominal, CAN injection, LiDAR spoof (human supervising), the agent alone (RAIL's layer, no human) and the policy alone (no layer)", args.scenes);
    let report = eval_in(&dir, &ecfg, args.quiet)?;
    println!("{}", report.table().trim_end());
    println!(
        "trained {} steps ({} episodes, {} SAC updates) in {:.0} s, evaluated in {:.0} s; run directory {}",
        c.env_steps,
        c.episodes,
        c.updates,
        t_train,
        t0.elapsed().as_secs_f64() - t_train,
        dir.path().display()
    );
    Ok(())
}
