//! `rail dataset record`: the privileged expert driving RAIL's world (or a world set by
//! `--config`/`--config-set`, the keys of a run's config.json), written as an offline
//! dataset ([`crate::buffer::dataset`], version 2) for `rail train --algo bc --dataset`.

use super::CliError;
use crate::algo::settings;
use crate::rail_loop::{record_expert, LoopConfig};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// `rail dataset`.
#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: DatasetCommand,
}

/// `rail dataset` subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum DatasetCommand {
    /// Record the expert driving the training scenes into a dataset file.
    Record(RecordArgs),
}

/// Options of `rail dataset record`.
#[derive(Debug, Clone, Args)]
pub struct RecordArgs {
    /// The file to write (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Rows to record (the paper's offline budget: 49,000).
    #[arg(long, default_value_t = 49_000)]
    pub steps: u64,
    /// Perturb the expert's action with the simulated human's noise model.
    #[arg(long)]
    pub noisy: bool,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// TOML file of run settings (the keys of a run's config.json), over RAIL's preset.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// One run setting, KEY=VALUE; repeatable, after --config.
    #[arg(long = "config-set", value_name = "KEY=VALUE")]
    pub config_set: Vec<String>,
}

/// `rail dataset`.
pub fn run(args: &DatasetArgs) -> Result<(), CliError> {
    match &args.command {
        DatasetCommand::Record(r) => record(r),
    }
}

fn record(args: &RecordArgs) -> Result<(), CliError> {
    if args.steps == 0 {
        return Err("--steps 0: a dataset needs at least one row".into());
    }
    let mut run = match &args.config {
        Some(p) => settings::read_toml(p)?,
        None => settings::Overrides::new(),
    };
    for kv in &args.config_set {
        let (k, v) = settings::parse_set(kv)?;
        run.insert(k, v);
    }
    let cfg: LoopConfig = settings::overlay(&LoopConfig::rail(), &run, "run")?;
    let t0 = std::time::Instant::now();
    let (data, s) = record_expert(&cfg, args.steps, args.noisy, args.seed)?;
    data.save(&args.out)?;
    println!(
        "recorded {} rows ({} episodes, {} reached the goal, {} safety violations) of {} values in {:.1} s: {}",
        s.rows,
        s.episodes,
        s.successes,
        s.violations,
        data.obs_dim(),
        t0.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}
