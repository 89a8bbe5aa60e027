//! The paper's experiments as job lists: `rail experiment NAME`.
//!
//! An experiment ([`Experiment`]) expands into independent [`Job`]s, one per method and
//! seed (and variant, for the ablations), each a run directory under the experiments'
//! root plus the evaluations the experiment reads from it. Jobs are the unit of work
//! for both backends ([`backend`]): locally, up to `--jobs` child processes of `rail`
//! itself; on a cluster, one Slurm array task each. A job is resumable by construction:
//! a finished training is not redone, a killed one resumes from its last checkpoint
//! (`rail train --resume`), and an evaluation whose file exists is not rerun. Several
//! experiments share the training runs they have in common (Table I's RAIL and HACO
//! runs are the ones Table III attacks and Figure 3 plots).
//!
//! Tables ([`tables`]) are built from whatever run directories exist: a method or seed
//! that has not run, or whose learner `rail train` does not have yet, shows as missing;
//! nothing is filled in.
//!
//! ```text
//! <root>/runs/<method>-seed<k>/      one training run (rail train's run directory)
//! <root>/logs/<job>.log              a job's output
//! <root>/<experiment>/               table.md, table.json, plots
//! ```
//! `--quick` uses `<root>/quick/` instead of `<root>/`, with tiny budgets.

pub mod backend;
pub mod catalog;
pub mod cues;
pub mod job;
pub mod tables;

pub use catalog::{Method, Variant, ABLATIONS, TABLE1};
pub use job::{Job, JobState};

use std::path::PathBuf;

/// One of the paper's experiments.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Experiment {
    /// Table I: every method on MetaDrive's metrics.
    Table1,
    /// Table III: PPO, HACO, HAIM-DRL and RAIL under CAN injection and LiDAR spoofing.
    Robustness,
    /// Table IV: RAIL without each cue, with a fixed shield rule, with uniform weights,
    /// without the shield penalty.
    Ablations,
    /// Figure 3: takeover rate, disturbance, training cost and success over training.
    Curves,
    /// Figure 4: cues, IRS, authority and shield over one attacked episode.
    Cues,
}

impl Experiment {
    /// Every experiment, in the paper's order.
    pub const ALL: [Experiment; 5] =
        [Experiment::Table1, Experiment::Robustness, Experiment::Ablations, Experiment::Curves, Experiment::Cues];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Table1 => "table1",
            Self::Robustness => "robustness",
            Self::Ablations => "ablations",
            Self::Curves => "curves",
            Self::Cues => "cues",
        }
    }

    /// The experiment called `name`.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|e| e.name() == name).ok_or_else(|| {
            let known: Vec<_> = Self::ALL.iter().map(|e| e.name()).collect();
            format!("unknown experiment `{name}`; known: {}", known.join(", "))
        })
    }

    /// The methods it runs, in its table's order (available or not).
    pub fn methods(self) -> Vec<&'static Method> {
        match self {
            Self::Table1 => TABLE1.iter().collect(),
            Self::Robustness => catalog::table3().collect(),
            Self::Ablations => catalog::method("rail").into_iter().collect(),
            Self::Curves => catalog::CURVES.iter().filter_map(|k| catalog::method(k)).collect(),
            Self::Cues => catalog::method("rail").into_iter().collect(),
        }
    }
}

/// How an experiment is run: seeds, scale and where things go.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// Training seeds (the paper: five).
    pub seeds: Vec<u64>,
    /// The smoke version: tiny budgets and networks, a few scenes, run under
    /// `<root>/quick/`.
    pub quick: bool,
    /// The experiments' root (run directories, logs, tables).
    pub root: PathBuf,
    /// Test scenes per evaluation (the first of the test split).
    pub scenes: u64,
    /// Validation scenes per checkpoint for the best-checkpoint choice.
    pub val_scenes: u64,
}

impl Options {
    /// The paper's protocol: five seeds, 50 test scenes, 50 validation scenes per
    /// checkpoint; `quick` shrinks every budget.
    pub fn new(root: impl Into<PathBuf>, quick: bool) -> Self {
        Self {
            seeds: if quick { vec![0] } else { (0..5).collect() },
            quick,
            root: root.into(),
            scenes: if quick { 2 } else { 50 },
            val_scenes: if quick { 2 } else { 50 },
        }
    }

    /// Where this scale's run directories, logs and tables live.
    pub fn base(&self) -> PathBuf {
        if self.quick {
            self.root.join("quick")
        } else {
            self.root.clone()
        }
    }

    /// The environment steps `method` trains for at this scale.
    pub fn steps(&self, method: &Method) -> u64 {
        if self.quick {
            job::QUICK_STEPS
        } else {
            method.steps
        }
    }

    /// The run directory of `method` trained with `seed`.
    pub fn run_dir(&self, method: &Method, seed: u64) -> PathBuf {
        self.base().join("runs").join(format!("{}-seed{seed}", method.key))
    }

    /// The run directory of RAIL's ablation `variant` trained with `seed` (the full
    /// method's is Table I's).
    pub fn variant_dir(&self, variant: &catalog::Variant, seed: u64) -> PathBuf {
        match variant.key {
            "" => self.base().join("runs").join(format!("rail-seed{seed}")),
            k => self.base().join("runs").join(format!("rail-{k}-seed{seed}")),
        }
    }

    /// A job's log file.
    pub fn log_file(&self, job_id: &str) -> PathBuf {
        self.base().join("logs").join(format!("{job_id}.log"))
    }

    /// Where `exp`'s tables and plots are written.
    pub fn table_dir(&self, exp: Experiment) -> PathBuf {
        self.base().join(exp.name())
    }
}

/// The jobs of `exp` under `opts`, for the methods `rail train` has (the others'
/// rows stay missing in the tables).
pub fn plan(exp: Experiment, opts: &Options) -> Vec<Job> {
    let mut jobs = Vec::new();
    for m in exp.methods().into_iter().filter(|m| m.available()) {
        if exp == Experiment::Ablations {
            for v in catalog::ABLATIONS {
                jobs.extend(opts.seeds.iter().map(|&seed| Job::new(exp, m, Some(v), seed, opts)));
            }
        } else if exp == Experiment::Cues {
            // One episode of one run: the first seed's.
            jobs.extend(opts.seeds.first().map(|&seed| Job::new(exp, m, None, seed, opts)));
        } else {
            jobs.extend(opts.seeds.iter().map(|&seed| Job::new(exp, m, None, seed, opts)));
        }
    }
    jobs
}

/// The job called `id` in `exp`'s plan.
pub fn find_job(exp: Experiment, opts: &Options, id: &str) -> Result<Job, String> {
    plan(exp, opts).into_iter().find(|j| j.id == id).ok_or_else(|| {
        format!("experiment {} has no job `{id}` with these options (see --plan for its jobs)", exp.name())
    })
}

/// Wall time of one of a job's evaluations (validation choice and test settings); a
/// generous figure (measured: 4-10 s for 50 scenes).
pub const SECONDS_PER_EVAL: f64 = 30.0;

/// An estimate of the wall time `jobs` (their pending part) take with `parallel`
/// jobs at a time, in seconds.
pub fn estimate_seconds(jobs: &[Job], parallel: usize) -> f64 {
    let total: f64 = jobs
        .iter()
        .map(|j| j.remaining_steps() as f64 * j.method.step_seconds + j.pending_evals() as f64 * SECONDS_PER_EVAL)
        .sum();
    total / parallel.max(1) as f64
}
