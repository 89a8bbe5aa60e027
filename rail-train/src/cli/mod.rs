//! The `rail` command line (clap). One file per subcommand; [`main`] is what the
//! workspace's `rail` binary calls.
//!
//! Every subcommand that trains writes a run directory: its config, its metrics as JSON
//! and its checkpoints.

pub mod dataset;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod pendulum;
pub mod report;
pub mod train;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Errors of a subcommand, printed to the user as they are.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;

/// RAIL: risk-aware human-in-the-loop learning for autonomous driving.
#[derive(Debug, Parser)]
#[command(name = "rail", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check the SAC on gymnasium's Pendulum-v1: train on each seed, report the mean
    /// evaluation return (SB3's SAC reaches about -140 in 20,000 steps).
    Pendulum(pendulum::PendulumArgs),
    /// Train a RAIL agent (SAC + rail-core safety layer + simulated human) on rail-sim
    /// into a run directory, or resume one with --resume.
    Train(Box<train::TrainArgs>),
    /// Evaluate a run's last checkpoint on held-out test scenes, nominal and under
    /// attack; writes eval.json.
    Eval(eval::EvalArgs),
    /// Draw a run's training curves (per window of steps) into report.svg.
    Report(report::ReportArgs),
    /// Train RAIL's learner for 30,000 steps (about five minutes on two cores), evaluate
    /// it nominal and under CAN injection and LiDAR spoofing, the agent alone and the
    /// policy alone, and print the metrics table.
    Demo(demo::DemoArgs),
    /// Run one of the paper's experiments (table1, robustness, curves) as a resumable
    /// job list, locally or on Slurm, and build its tables from the run directories.
    Experiment(Box<experiment::ExperimentArgs>),
    /// Record offline datasets (the expert driving the training scenes).
    Dataset(dataset::DatasetArgs),
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Pendulum(args) => pendulum::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Experiment(args) => experiment::run(&args),
        Command::Dataset(args) => dataset::run(&args),
    }
}

/// Parse the process arguments, run, and turn an error into a message and exit code 1.
pub fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A fresh run directory: `base` itself if it does not exist yet, else `base-2`,
/// `base-3`, ... so a new run never overwrites an old one.
pub fn fresh_run_dir(base: &std::path::Path) -> Result<std::path::PathBuf, CliError> {
    let mut dir = base.to_path_buf();
    let mut k = 2;
    while dir.exists() {
        dir = base.with_file_name(format!("{}-{k}", base.file_name().and_then(|s| s.to_str()).unwrap_or("run")));
        k += 1;
    }
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create run directory {}: {e}", dir.display()))?;
    Ok(dir)
}

/// Write `value` as pretty JSON to `path`, atomically.
pub fn write_json<T: serde::Serialize>(path: &std::path::Path, value: &T) -> Result<(), CliError> {
    let s = serde_json::to_string_pretty(value)?;
    rail_std::fsutil::write_atomic(path, (s + "\n").as_bytes()).map_err(|e| format!("cannot write {e}"))?;
    Ok(())
}
