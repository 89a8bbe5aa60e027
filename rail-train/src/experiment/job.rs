//! One job: a method trained with one seed into its run directory, then the
//! evaluations an experiment reads from it; what of it is done, and running the rest.

use super::catalog::{Method, Variant};
use super::{Experiment, Options};
use crate::cli::{self, Cli, CliError};
use crate::run_dir::RunDir;
use clap::Parser;
use std::path::{Path, PathBuf};

/// One evaluation of a job, writing `output` in the run directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Evaluation {
    /// The file it writes (in the run directory).
    pub output: String,
    /// What it runs.
    pub kind: EvalKind,
}

/// What an [`Evaluation`] runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EvalKind {
    /// `rail eval` with these arguments (after `eval`).
    Cli(Vec<String>),
    /// Figure 4's traces ([`super::cues::trace_run`]) of the best validation checkpoint.
    CueTrace {
        /// Validation scenes per checkpoint.
        val_scenes: u64,
    },
}

/// A method x seed of an experiment ([`super::plan`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    /// `<method>-seed<k>`: unique within its experiment.
    pub id: String,
    /// The experiment it belongs to.
    pub experiment: Experiment,
    /// The method.
    pub method: &'static Method,
    /// The variant of RAIL (Table IV), if any.
    pub variant: Option<&'static Variant>,
    /// The training seed.
    pub seed: u64,
    /// Its run directory.
    pub dir: PathBuf,
    /// The environment steps it trains for.
    pub steps: u64,
    /// `rail train`'s arguments (after `train`) for a new run into `dir`.
    pub train_args: Vec<String>,
    /// What the experiment evaluates on it.
    pub evals: Vec<Evaluation>,
    /// Where its output goes.
    pub log: PathBuf,
}

/// How far a job is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JobState {
    /// Nothing on disk (or a directory with no config: nothing worth keeping).
    Fresh,
    /// Training started: it resumes from its last checkpoint (`env_steps` of them done).
    Training {
        /// Steps in the latest checkpoint.
        env_steps: u64,
    },
    /// Trained; `pending` evaluations still to write.
    Evaluating {
        /// Evaluations whose file is missing.
        pending: usize,
    },
    /// Trained and every evaluation written.
    Done,
}

/// The steps a quick job trains for.
pub const QUICK_STEPS: u64 = 300;

impl Job {
    /// The job of `method` (in `variant`, for the ablations) with `seed` in `exp`
    /// under `opts`.
    pub fn new(
        exp: Experiment,
        method: &'static Method,
        variant: Option<&'static Variant>,
        seed: u64,
        opts: &Options,
    ) -> Self {
        let dir = match variant {
            Some(v) => opts.variant_dir(v, seed),
            None => opts.run_dir(method, seed),
        };
        let steps = opts.steps(method);
        let s = |x: &str| x.to_string();
        let mut train_args = vec![s("--algo"), s(method.algo)];
        train_args.extend(method.train_args.iter().map(|a| s(a)));
        train_args.extend(variant.into_iter().flat_map(|v| v.args.iter().map(|a| s(a))));
        train_args.extend([s("--seed"), seed.to_string(), s("--steps"), steps.to_string()]);
        if opts.quick {
            train_args.extend(
                ["--batch", "32", "--hidden", "32,32", "--learning-starts", "50", "--checkpoint-every", "100"].map(s),
            );
            let small = ["ood_calibration_scenes=2", "sim.horizon=150", "window_steps=50"];
            train_args.extend(small.iter().flat_map(|kv| [s("--config-set"), s(kv)]));
        }
        train_args.extend([s("--threads"), s("1"), s("--quiet"), s("--out"), dir.display().to_string()]);
        let run = dir.display().to_string();
        let mut common = vec![s("--run"), run, s("--quiet"), s("--scenes"), opts.scenes.to_string()];
        common.extend([s("--checkpoint"), s("best-val"), s("--val-scenes"), opts.val_scenes.to_string()]);
        if !method.layer {
            common.push(s("--no-layer"));
        }
        let evals = match exp {
            Experiment::Table1 => {
                let mut args = common.clone();
                args.extend([s("--attacks"), s("none"), s("--output"), s(TABLE1_EVAL)]);
                vec![Evaluation { output: s(TABLE1_EVAL), kind: EvalKind::Cli(args) }]
            }
            Experiment::Robustness => {
                let mut args = common.clone();
                args.extend([s("--attacks"), s("can,spoof"), s("--no-agent-alone"), s("--no-policy-alone")]);
                args.extend([s("--output"), s(ROBUSTNESS_EVAL)]);
                vec![Evaluation { output: s(ROBUSTNESS_EVAL), kind: EvalKind::Cli(args) }]
            }
            Experiment::Ablations => {
                let mut args = common.clone();
                args.extend([s("--attacks"), s("none"), s("--output"), s(ABLATION_EVAL)]);
                vec![Evaluation { output: s(ABLATION_EVAL), kind: EvalKind::Cli(args) }]
            }
            Experiment::Cues => {
                vec![Evaluation { output: s(CUES_TRACE), kind: EvalKind::CueTrace { val_scenes: opts.val_scenes } }]
            }
            Experiment::Curves => vec![],
        };
        let id = dir.file_name().and_then(|n| n.to_str()).expect("run directories have UTF-8 names").to_string();
        let log = opts.log_file(&format!("{}-{id}", exp.name()));
        Self { id, experiment: exp, method, variant, seed, dir, steps, train_args, evals, log }
    }

    /// What of it is on disk.
    pub fn state(&self) -> Result<JobState, CliError> {
        if !self.dir.join("config.json").is_file() {
            return Ok(JobState::Fresh);
        }
        let env_steps = trained_steps(&self.dir)?;
        if env_steps < self.steps {
            return Ok(JobState::Training { env_steps });
        }
        let pending = self.evals.iter().filter(|e| !self.dir.join(&e.output).is_file()).count();
        Ok(if pending == 0 { JobState::Done } else { JobState::Evaluating { pending } })
    }

    /// Training steps still to run (for estimates; an unreadable run counts as fresh).
    pub fn remaining_steps(&self) -> u64 {
        match self.state() {
            Ok(JobState::Training { env_steps }) => self.steps - env_steps,
            Ok(JobState::Evaluating { .. } | JobState::Done) => 0,
            _ => self.steps,
        }
    }

    /// Evaluations still to write.
    pub fn pending_evals(&self) -> usize {
        match self.state() {
            Ok(JobState::Done) => 0,
            Ok(JobState::Evaluating { pending }) => pending,
            _ => self.evals.len(),
        }
    }

    /// Run what is left of it in this process: train (new, or resumed from the last
    /// checkpoint), then each missing evaluation. Refused while another process holds
    /// the run directory's lock.
    pub fn run(&self) -> Result<(), CliError> {
        if self.state()? == JobState::Done {
            return Ok(());
        }
        if let Some(parent) = self.dir.parent() {
            std::fs::create_dir_all(parent).map_err(|e| format!("{}: create: {e}", parent.display()))?;
        }
        let _lock = Lock::take(&self.dir)?;
        match self.state()? {
            JobState::Fresh => {
                // A directory without a config holds no training (a start killed before
                // it wrote one): `rail train --out` must find the name free.
                if self.dir.exists() {
                    std::fs::remove_dir_all(&self.dir).map_err(|e| format!("{}: remove: {e}", self.dir.display()))?;
                }
                run_cli("train", &self.train_args)?;
            }
            JobState::Training { .. }
                if crate::algo::method(self.method.algo)?.kind != crate::algo::LearnerKind::OffPolicy =>
            {
                // An on-policy run is not resumed (its environments' mid-episode state is
                // not saved): the job starts it over, to the same result.
                std::fs::remove_dir_all(&self.dir).map_err(|e| format!("{}: remove: {e}", self.dir.display()))?;
                run_cli("train", &self.train_args)?;
            }
            JobState::Training { .. } => {
                let dir = self.dir.display().to_string();
                run_cli("train", &["--resume".into(), dir, "--quiet".into()])?;
            }
            JobState::Evaluating { .. } | JobState::Done => {}
        }
        for e in &self.evals {
            if !self.dir.join(&e.output).is_file() {
                match &e.kind {
                    EvalKind::Cli(args) => run_cli("eval", args)?,
                    EvalKind::CueTrace { val_scenes } => {
                        super::cues::trace_run(&self.dir, *val_scenes, &e.output)?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// The file Table I's evaluation writes in a run directory.
pub const TABLE1_EVAL: &str = "eval-table1.json";
/// The file Table III's evaluation writes in a run directory.
pub const ROBUSTNESS_EVAL: &str = "eval-robustness.json";
/// The file Table IV's evaluation writes in a run directory.
pub const ABLATION_EVAL: &str = "eval-ablation.json";
/// The file Figure 4's traces are written to in a run directory.
pub const CUES_TRACE: &str = "trace-cues.json";

/// Environment steps of `dir`'s latest checkpoint (0 without one).
pub(super) fn trained_steps(dir: &Path) -> Result<u64, CliError> {
    let run = RunDir::open(dir)?;
    Ok(match run.latest_checkpoint()? {
        Some(ck) => RunDir::load_state(&ck)?.counters.env_steps,
        None => 0,
    })
}

/// Run `rail <sub> <args>` in this process.
fn run_cli(sub: &str, args: &[String]) -> Result<(), CliError> {
    let argv = std::iter::once("rail").chain(std::iter::once(sub)).chain(args.iter().map(String::as_str));
    let parsed = Cli::try_parse_from(argv).map_err(|e| format!("rail {sub} {}: {e}", args.join(" ")))?;
    cli::run(parsed)
}

/// The lock of a run directory, `<dir>.lock` beside it: one job at a time per run
/// directory (two experiments sharing a run, or a job started twice, would train it
/// twice).
struct Lock(PathBuf);

/// The lock file of the run directory `dir`.
pub fn lock_file(dir: &Path) -> PathBuf {
    let mut name = dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".lock");
    dir.with_file_name(name)
}

impl Lock {
    fn take(dir: &Path) -> Result<Self, CliError> {
        let p = lock_file(dir);
        let holder = format!("pid {} on {}", std::process::id(), hostname());
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&p) {
                Ok(mut f) => {
                    use std::io::Write;
                    f.write_all(holder.as_bytes()).map_err(|e| format!("{}: write: {e}", p.display()))?;
                    return Ok(Self(p));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let by = std::fs::read_to_string(&p).unwrap_or_default();
                    if is_stale(&by) {
                        // Its job was killed on this host (no Drop ran): nothing holds it.
                        std::fs::remove_file(&p).map_err(|e| format!("{}: remove stale lock: {e}", p.display()))?;
                        continue;
                    }
                    return Err(format!(
                        "{} is held by another job ({by}); if no job runs there any more, remove {} and rerun",
                        dir.display(),
                        p.display()
                    )
                    .into());
                }
                Err(e) => return Err(format!("{}: create: {e}", p.display()).into()),
            }
        }
        Err(format!("{}: the lock keeps coming back; another job is starting there", p.display()).into())
    }
}

/// A lock written by a process of this host that no longer runs (`/proc` says so).
/// Locks of other hosts (a cluster's nodes) are never judged stale from here.
fn is_stale(holder: &str) -> bool {
    let Some((pid, host)) = holder.strip_prefix("pid ").and_then(|r| r.split_once(" on ")) else {
        return false;
    };
    let proc = Path::new("/proc");
    host == hostname() && proc.is_dir() && pid.parse::<u32>().is_ok_and(|pid| !proc.join(pid.to_string()).exists())
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).unwrap_or_else(|_| "this host".into())
}
