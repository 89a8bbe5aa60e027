//! `rail eval`: evaluate a run's checkpoint on held-out test scenes.
//!
//! The checkpoint is the run's latest (`eval.json`), one named by the user
//! (`eval-step-N.json`), or `best-val`: the one whose policy alone has the highest safe
//! success on the validation split (`eval-best-val.json`), the paper's protocol ("we
//! keep the best checkpoint on the validation split"). Every checkpoint of a run keeps
//! its policy for this ([`RunDir::checkpoints`]); the test split is never looked at to
//! choose.

use super::CliError;
use crate::algo::Sac;
use crate::eval::{evaluate, EvalConfig, EvalSplit, GreedyActor};
use crate::metrics::{CheckpointScore, CheckpointSelection, EvalReport};
use crate::run_dir::RunDir;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rail_core::{Rail, RailConfig};
use rail_sim::LIDAR_BEAMS;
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
    /// Run every setting without RAIL's safety layer (a method that has none, e.g. HACO
    /// under attack); the human still supervises unless --no-human.
    #[arg(long)]
    pub no_layer: bool,
    /// DR comfort bound on |longitudinal acceleration|, m/s^2.
    #[arg(long, default_value_t = 3.0)]
    pub comfort_accel: f32,
    /// Which checkpoint: `latest`, `best-val` (the highest policy-alone safe success on
    /// --val-scenes validation scenes, the later one on ties) or a checkpoint's name
    /// (`step-00025013`).
    #[arg(long, default_value = "latest")]
    pub checkpoint: String,
    /// Validation scenes per checkpoint for `--checkpoint best-val`.
    #[arg(long, default_value_t = 50)]
    pub val_scenes: u64,
    /// File written in the run directory (default: `eval.json` for the latest
    /// checkpoint, `eval-best-val.json`, or `eval-NAME.json` for a named one).
    #[arg(long)]
    pub output: Option<String>,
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
            layer: !self.no_layer,
            ..EvalConfig::default()
        };
        e.metrics.comfort_accel = self.comfort_accel;
        e
    }
}

/// Which checkpoint of a run to evaluate (`rail eval --checkpoint`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CheckpointChoice {
    /// The run's newest checkpoint.
    Latest,
    /// The best policy-alone safe success on this many validation scenes.
    BestVal(u64),
    /// A checkpoint directory's name.
    Named(String),
}

impl CheckpointChoice {
    /// From `--checkpoint` and `--val-scenes`.
    pub fn parse(name: &str, val_scenes: u64) -> Result<Self, CliError> {
        match name {
            "latest" => Ok(Self::Latest),
            "best-val" if val_scenes == 0 => Err("--val-scenes must be at least 1 with --checkpoint best-val".into()),
            "best-val" => Ok(Self::BestVal(val_scenes)),
            n if n.starts_with("step-") && !n.contains(['/', '\\']) => Ok(Self::Named(n.to_string())),
            n => {
                Err(format!("--checkpoint {n:?}: expected latest, best-val or a checkpoint name like step-00025013")
                    .into())
            }
        }
    }

    /// The file the evaluation is written to unless `--output` says otherwise.
    pub fn default_output(&self) -> String {
        match self {
            Self::Latest => "eval.json".into(),
            Self::BestVal(_) => "eval-best-val.json".into(),
            Self::Named(n) => format!("eval-{n}.json"),
        }
    }
}

/// The checkpoint `choice` names in `dir`, with how it was chosen (`None` for the
/// latest). `BestVal` evaluates every checkpoint's policy alone on the validation split
/// (in parallel), with the run's controller config `rail_cfg` (its calibrated
/// [`crate::rail_loop::LoopConfig::rail_config`], which the caller computes once).
pub fn choose_checkpoint(
    dir: &RunDir,
    choice: &CheckpointChoice,
    rail_cfg: &RailConfig<LIDAR_BEAMS, 9>,
    quiet: bool,
) -> Result<(std::path::PathBuf, Option<CheckpointSelection>), CliError> {
    let none = || format!("{}: no checkpoint to evaluate", dir.path().display());
    match choice {
        CheckpointChoice::Latest => Ok((dir.latest_checkpoint()?.ok_or_else(none)?, None)),
        CheckpointChoice::Named(n) => {
            let ck = dir.checkpoints()?.into_iter().find(|p| p.ends_with(n)).ok_or_else(|| {
                format!("{}: no complete checkpoint named {n}", dir.path().join("checkpoints").display())
            })?;
            let sel =
                CheckpointSelection { checkpoint: n.clone(), rule: "named".into(), val_scenes: 0, candidates: vec![] };
            Ok((ck, Some(sel)))
        }
        CheckpointChoice::BestVal(scenes) => {
            use rayon::prelude::*;
            let cfg = dir.read_config()?;
            let cks = dir.checkpoints()?;
            if cks.is_empty() {
                return Err(none().into());
            }
            let ecfg = EvalConfig {
                scenes: *scenes,
                attacks: vec![],
                human: false,
                agent_alone: false,
                policy_alone: true,
                split: EvalSplit::Validation,
                ..EvalConfig::default()
            };
            let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(*scenes * cks.len() as u64) };
            bar.set_style(
                ProgressStyle::with_template("select {bar:30} {pos}/{len} validation episodes eta {eta}")
                    .map_err(|e| e.to_string())?,
            );
            let scores: Vec<Result<CheckpointScore, CliError>> = cks
                .par_iter()
                .map(|ck| {
                    let actor = greedy_actor(&cfg, ck)?;
                    let state = RunDir::load_state(ck)?;
                    let rail = Rail::new(rail_cfg.clone()).map_err(|e| format!("rail-core config: {e:?}"))?;
                    let r = evaluate(&cfg, &actor, &rail, &ecfg, state.counters, &|| bar.inc(1))?;
                    let s = r.setting("policy-alone").ok_or("the validation run has no policy-alone setting")?;
                    let name = ck.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
                    Ok(CheckpointScore {
                        checkpoint: name,
                        env_steps: state.counters.env_steps,
                        tsr: s.tsr,
                        arrival: s.arrival,
                    })
                })
                .collect();
            bar.finish_and_clear();
            let candidates = scores.into_iter().collect::<Result<Vec<_>, _>>()?;
            let best = best_of(&candidates);
            let sel = CheckpointSelection {
                checkpoint: candidates[best].checkpoint.clone(),
                rule: "best-val".into(),
                val_scenes: *scenes,
                candidates,
            };
            Ok((cks[best].clone(), Some(sel)))
        }
    }
}

/// The deterministic actor of checkpoint `ck` of a run with config `cfg`, by the run's
/// learner: SAC's `tanh(mean)` (also HACO's, saved as SAC), PPO's and CPO's clipped mean
/// after the run's frozen `VecNormalize` statistics.
pub fn greedy_actor(cfg: &crate::rail_loop::LoopConfig, ck: &std::path::Path) -> Result<GreedyActor, CliError> {
    use crate::algo::Algorithm as _;
    match cfg.learner()? {
        crate::algo::Ppo::NAME => {
            let ppo = RunDir::load_learner::<crate::algo::Ppo>(ck)?;
            let input = RunDir::load_normalizer(ck)?.and_then(|n| n.frozen().map(|m| (m, n.cfg.clip_obs)));
            Ok(GreedyActor::clipped(ppo.policy_net(), input))
        }
        crate::algo::Cpo::NAME => {
            let cpo = RunDir::load_learner::<crate::algo::Cpo>(ck)?;
            let input = RunDir::load_normalizer(ck)?.and_then(|n| n.frozen().map(|m| (m, n.cfg.clip_obs)));
            Ok(GreedyActor::clipped(cpo.policy_net(), input))
        }
        crate::algo::Bc::NAME => Ok(GreedyActor::new(RunDir::load_learner::<crate::algo::Bc>(ck)?.policy_net())),
        _ => Ok(GreedyActor::new(RunDir::load_learner::<Sac>(ck)?.policy_net())),
    }
}

/// The index of the best candidate: the highest validation safe success, the later
/// checkpoint (more training) on ties. `candidates` is not empty.
fn best_of(candidates: &[CheckpointScore]) -> usize {
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.tsr >= candidates[best].tsr {
            best = i;
        }
    }
    best
}

/// Evaluate the latest checkpoint of `dir` under `ecfg`, write `eval.json` and return
/// the report.
pub fn eval_in(dir: &RunDir, ecfg: &EvalConfig, quiet: bool) -> Result<EvalReport, CliError> {
    eval_checkpoint(dir, &CheckpointChoice::Latest, ecfg, "eval.json", quiet)
}

/// Evaluate the checkpoint `choice` names under `ecfg`, write the report to `output` in
/// the run directory and return it.
pub fn eval_checkpoint(
    dir: &RunDir,
    choice: &CheckpointChoice,
    ecfg: &EvalConfig,
    output: &str,
    quiet: bool,
) -> Result<EvalReport, CliError> {
    let cfg = dir.read_config()?;
    let rail_cfg = cfg.rail_config()?;
    let (ck, selection) = choose_checkpoint(dir, choice, &rail_cfg, quiet)?;
    let actor = greedy_actor(&cfg, &ck)?;
    let state = RunDir::load_state(&ck)?;
    let saved = RunDir::load_rail_state(&ck)?;
    let mut rail = Rail::new(rail_cfg).map_err(|e| format!("rail-core config: {e:?}"))?;
    let rs = ck.join(crate::run_dir::RAIL_STATE_FILE);
    rail.restore_state(saved).map_err(|e| format!("{}: {e}", rs.display()))?;
    let n = ecfg.scenes
        * (ecfg.attacks.len() as u64
            + u64::from(ecfg.agent_alone && ecfg.human && ecfg.layer)
            + u64::from(ecfg.policy_alone));
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(n) };
    bar.set_style(
        ProgressStyle::with_template("eval  {bar:30} {pos}/{len} episodes eta {eta}").map_err(|e| e.to_string())?,
    );
    let mut report = evaluate(&cfg, &actor, &rail, ecfg, state.counters, &|| bar.inc(1))?;
    bar.finish_and_clear();
    report.selection = selection;
    dir.write_json(output, &report)?;
    Ok(report)
}

/// `rail eval`.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let dir = RunDir::open(&args.run)?;
    let choice = CheckpointChoice::parse(&args.checkpoint, args.val_scenes)?;
    let output = args.output.clone().unwrap_or_else(|| choice.default_output());
    if output.contains(['/', '\\']) || !output.ends_with(".json") {
        return Err(format!(
            "--output {output:?}: expected a file name ending in .json (written in the run directory)"
        )
        .into());
    }
    let report = eval_checkpoint(&dir, &choice, &args.eval_config(), &output, args.quiet)?;
    if let Some(sel) = &report.selection {
        for c in &sel.candidates {
            println!("validation {}: safe success {:.3}, arrival {:.3}", c.checkpoint, c.tsr, c.arrival);
        }
        println!("evaluated {} ({})", sel.checkpoint, sel.rule);
    }
    print!("{}", report.table());
    println!("written {}", dir.file(&output).display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(steps: u64, tsr: f64) -> CheckpointScore {
        CheckpointScore { checkpoint: format!("step-{steps:08}"), env_steps: steps, tsr, arrival: tsr }
    }

    #[test]
    fn the_best_validation_score_wins_and_ties_go_to_the_later_checkpoint() {
        assert_eq!(best_of(&[score(5, 0.5), score(10, 0.7), score(15, 0.6)]), 1);
        assert_eq!(best_of(&[score(5, 0.7), score(10, 0.6), score(15, 0.7)]), 2);
        assert_eq!(best_of(&[score(5, 0.0)]), 0);
    }

    #[test]
    fn checkpoint_choices_parse_and_name_their_output() {
        assert_eq!(CheckpointChoice::parse("latest", 50).unwrap().default_output(), "eval.json");
        assert_eq!(CheckpointChoice::parse("best-val", 50).unwrap(), CheckpointChoice::BestVal(50));
        assert_eq!(CheckpointChoice::parse("best-val", 7).unwrap().default_output(), "eval-best-val.json");
        let named = CheckpointChoice::parse("step-00025013", 50).unwrap();
        assert_eq!(named.default_output(), "eval-step-00025013.json");
        for bad in ["best", "../step-1", "step-1/../x", ""] {
            assert!(CheckpointChoice::parse(bad, 50).is_err(), "{bad:?}");
        }
        assert!(CheckpointChoice::parse("best-val", 0).unwrap_err().to_string().contains("--val-scenes"));
    }
}
