//! `rail demo`: train a small RAIL agent for a few minutes, evaluate it nominal and
//! under CAN injection and LiDAR spoofing on held-out test scenes, print the metrics.

use super::CliError;
use crate::cli::eval::eval_in;
use crate::cli::train::train_in;
use crate::eval::EvalConfig;
use crate::rail_loop::{LoopConfig, RailTrainer};
use crate::run_dir::RunDir;
use clap::Args;
use std::path::PathBuf;

/// Options of `rail demo` (the defaults finish in a few minutes on two cores).
#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Training steps (the paper's RAIL budget: 30,000).
    #[arg(long, default_value_t = 30_000)]
    pub steps: u64,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "64,64")]
    pub hidden: Vec<usize>,
    /// SAC batch size.
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    /// Learning rate (the demo's short budget uses a larger one than the paper's 1e-4).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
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
        LoopConfig {
            seed: self.seed,
            steps: self.steps,
            batch: self.batch,
            hidden: self.hidden.clone(),
            lr: self.lr,
            replay_capacity: self.steps.max(self.batch as u64) as usize,
            checkpoint_every: (self.steps / 2).max(1),
            ..LoopConfig::default()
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
        "rail demo: training RAIL (SAC {:?}, batch {}) for {} steps on rail-sim's training scenes, simulated human on",
        cfg.hidden, cfg.batch, cfg.steps
    );
    let t = train_in(&dir, RailTrainer::new(cfg)?, args.quiet)?;
    let t_train = t0.elapsed().as_secs_f64();
    let c = t.counters();
    drop(t);
    let ecfg = EvalConfig { scenes: args.scenes, ..EvalConfig::default() };
    eprintln!("evaluating on {} held-out test scenes per setting: nominal, CAN injection, LiDAR spoof (human supervising), and the agent alone", args.scenes);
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
