//! `rail experiment NAME`: run one of the paper's experiments as a resumable job list
//! and build its tables ([`crate::experiment`]).

use super::CliError;
use crate::experiment::backend::{self, SlurmOptions};
use crate::experiment::{self, tables, Experiment, JobState, Options};
use clap::Args;
use std::path::PathBuf;

/// Options of `rail experiment`.
#[derive(Debug, Clone, Args)]
pub struct ExperimentArgs {
    /// The experiment: table1 (Table I), robustness (Table III), curves (Figure 3).
    pub name: String,
    /// Training seeds, comma-separated (default: 0-4; with --quick: 0).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// The smoke version: 300-step runs of small networks, 2 test and validation scenes,
    /// under ROOT/quick/.
    #[arg(long)]
    pub quick: bool,
    /// Root of the run directories, logs and tables.
    #[arg(long, default_value = "runs/experiments")]
    pub root: PathBuf,
    /// Test scenes per evaluation (default 50; with --quick: 2).
    #[arg(long)]
    pub scenes: Option<u64>,
    /// Validation scenes per checkpoint for the best-checkpoint choice (default 50;
    /// with --quick: 2).
    #[arg(long)]
    pub val_scenes: Option<u64>,
    /// Jobs at a time (local: child processes; slurm: array tasks, 0 for Slurm's limit).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Where jobs run: local or slurm (one array task per job, `sbatch --wait`).
    #[arg(long, default_value = "local")]
    pub backend: String,
    /// The sbatch program (slurm backend).
    #[arg(long, default_value = "sbatch")]
    pub sbatch: PathBuf,
    /// An extra sbatch option (e.g. --sbatch-arg=--partition=gpu); repeatable.
    #[arg(long = "sbatch-arg", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// List the jobs, their state and the time estimate; run nothing.
    #[arg(long)]
    pub plan: bool,
    /// Only build the tables from the run directories that exist.
    #[arg(long, conflicts_with = "plan")]
    pub tables_only: bool,
    /// Also copy the tables and the jobs' small run files (config, evaluations,
    /// training windows) into DIR (`DIR/<experiment>/`, `DIR/runs/<run>/`), e.g. a
    /// repository's results folder.
    #[arg(long, value_name = "DIR")]
    pub results: Option<PathBuf>,
    /// Run the one job ID in this process (what both backends run per job).
    #[arg(long, value_name = "ID")]
    pub job: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl ExperimentArgs {
    /// The experiment and its options.
    pub fn options(&self) -> Result<(Experiment, Options), CliError> {
        let exp = Experiment::parse(&self.name)?;
        let mut o = Options::new(&self.root, self.quick);
        if let Some(s) = &self.seeds {
            if s.is_empty() {
                return Err("--seeds: give at least one seed".into());
            }
            o.seeds = s.clone();
        }
        if let Some(n) = self.scenes {
            o.scenes = n;
        }
        if let Some(n) = self.val_scenes {
            o.val_scenes = n;
        }
        if o.scenes == 0 || o.val_scenes == 0 {
            return Err("--scenes and --val-scenes must be at least 1".into());
        }
        Ok((exp, o))
    }
}

fn hours(s: f64) -> String {
    if s < 3600.0 {
        format!("{:.0} min", (s / 60.0).ceil())
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// `rail experiment`.
pub fn run(args: &ExperimentArgs) -> Result<(), CliError> {
    let (exp, opts) = args.options()?;
    if let Some(id) = &args.job {
        let job = experiment::find_job(exp, &opts, id)?;
        eprintln!("job {id} of {}: {}", exp.name(), job.dir.display());
        return job.run();
    }
    let jobs = experiment::plan(exp, &opts);
    let states: Vec<JobState> = jobs.iter().map(|j| j.state()).collect::<Result<_, _>>()?;
    let done = states.iter().filter(|s| **s == JobState::Done).count();
    let parallel = args.jobs.max(1);
    println!(
        "{}: {} jobs ({} done), about {} of work left at {} at a time (each method's step time and {} s per \
         evaluation, measured on the 2-core development machine)",
        exp.name(),
        jobs.len(),
        done,
        hours(experiment::estimate_seconds(&jobs, parallel)),
        parallel,
        experiment::SECONDS_PER_EVAL
    );
    let missing: Vec<_> = exp.methods().into_iter().filter(|m| !m.available()).map(|m| m.label).collect();
    if !missing.is_empty() {
        println!("no learner yet (their rows stay missing): {}", missing.join(", "));
    }
    if args.plan {
        for (j, s) in jobs.iter().zip(&states) {
            println!("  {:<22} {:<28} {}", j.id, format!("{s:?}"), j.dir.display());
        }
        return Ok(());
    }
    let mut failed = Vec::new();
    if !args.tables_only {
        let program = std::env::current_exe().map_err(|e| format!("cannot find the rail binary: {e}"))?;
        let outcome = match args.backend.as_str() {
            "local" => backend::run_local(&program, exp, &opts, &jobs, parallel, args.quiet)?,
            "slurm" => {
                let slurm =
                    SlurmOptions { sbatch: args.sbatch.clone(), parallel: args.jobs, extra: args.sbatch_args.clone() };
                backend::run_slurm(&program, exp, &opts, &jobs, &slurm)?
            }
            other => return Err(format!("--backend `{other}`: expected local or slurm").into()),
        };
        failed = outcome.failed;
    }
    let files = tables::write(exp, &opts)?;
    let md = std::fs::read_to_string(&files[0]).map_err(|e| format!("{}: {e}", files[0].display()))?;
    println!("\n{md}");
    for f in &files {
        println!("written {}", f.display());
    }
    if let Some(dir) = &args.results {
        let copied = tables::export(exp, &opts, &jobs, dir)?;
        println!("copied {} files into {}", copied.len(), dir.display());
    }
    if failed.is_empty() {
        Ok(())
    } else {
        let list: Vec<String> = failed.iter().map(|(id, log)| format!("{id} (log {})", log.display())).collect();
        Err(format!("{} jobs failed: {}; rerun the same command to retry them", failed.len(), list.join(", ")).into())
    }
}
