//! `rail eval`: evaluate a run's last checkpoint on held-out test scenes.

use super::CliError;
use crate::algo::Sac;
use crate::eval::{evaluate, EvalConfig};
use crate::metrics::EvalReport;
use crate::rail_loop::calibrated_rail_config;
use crate::run_dir::RunDir;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rail_core::Rail;
use std::path::PathBuf;

/// Options of `rail eval`.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// The run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Test scenes per setting.
    #[arg(long, default_value_t = 20)]
    pub scenes: u64,
    /// Settings: `all`, or a comma-separated list of none, can, spoof, mask, blind,
    /// freeze, combined.
    #[arg(long, default_value = "none,can,spoof")]
    pub attacks: String,
    /// Evaluate without the simulated human (DRA is then 0 by construction).
    #[arg(long)]
    pub no_human: bool,
    /// Skip the extra `agent-alone` run (nominal, no human) of a supervised evaluation.
    #[arg(long)]
    pub no_agent_alone: bool,
    /// Skip the extra `policy-alone` run (nominal, no human, no safety layer).
    #[arg(long)]
    pub no_policy_alone: bool,
    /// DR comfort bound on |longitudinal acceleration|, m/s^2.
    #[arg(long, default_value_t = 3.0)]
    pub comfort_accel: f32,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl EvalArgs {
    /// The evaluation config these options describe.
    pub fn eval_config(&self) -> EvalConfig {
        let attacks = if self.attacks.trim() == "all" {
            EvalConfig::all_attacks()
        } else {
            self.attacks.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()
        };
        let mut e = EvalConfig {
            scenes: self.scenes,
            attacks,
            human: !self.no_human,
            agent_alone: !self.no_agent_alone,
            policy_alone: !self.no_policy_alone,
            ..EvalConfig::default()
        };
        e.metrics.comfort_accel = self.comfort_accel;
        e
    }
}

/// Evaluate the last checkpoint of `dir` under `ecfg`, write `eval.json` and return the
/// report.
pub fn eval_in(dir: &RunDir, ecfg: &EvalConfig, quiet: bool) -> Result<EvalReport, CliError> {
    let cfg = dir.read_config()?;
    let ck = dir.latest_checkpoint()?.ok_or_else(|| format!("{}: no checkpoint to evaluate", dir.path().display()))?;
    let sac = RunDir::load_learner::<Sac>(&ck)?;
    let state = RunDir::load_state(&ck)?;
    let saved = RunDir::load_rail_state(&ck)?;
    let rail_cfg = calibrated_rail_config(&cfg.sim, cfg.ood_calibration_scenes, cfg.seed)?;
    let mut rail = Rail::new(rail_cfg).map_err(|e| format!("rail-core config: {e:?}"))?;
    let rs = ck.join(crate::run_dir::RAIL_STATE_FILE);
    rail.restore_state(saved).map_err(|e| format!("{}: {e}", rs.display()))?;
    let n = ecfg.scenes
        * (ecfg.attacks.len() as u64 + u64::from(ecfg.agent_alone && ecfg.human) + u64::from(ecfg.policy_alone));
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(n) };
    bar.set_style(
        ProgressStyle::with_template("eval  {bar:30} {pos}/{len} episodes eta {eta}").map_err(|e| e.to_string())?,
    );
    let report = evaluate(&cfg, &sac.policy_net(), &rail, ecfg, state.counters, &|| bar.inc(1))?;
    bar.finish_and_clear();
    dir.write_json("eval.json", &report)?;
    Ok(report)
}

/// `rail eval`.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let dir = RunDir::open(&args.run)?;
    let report = eval_in(&dir, &args.eval_config(), args.quiet)?;
    print!("{}", report.table());
    println!("written {}", dir.file("eval.json").display());
    Ok(())
}
