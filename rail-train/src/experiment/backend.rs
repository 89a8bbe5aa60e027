//! Where jobs run: child processes on this machine, or a Slurm array.
//!
//! Both run each job as `rail experiment NAME --job ID` (with the experiment's options),
//! so a job does the same work wherever it runs ([`super::Job::run`]); its output goes to
//! its log file. Slurm is driven through its own tools (`sbatch`), never reimplemented:
//! the array script is written beside the logs and submitted with `--wait`, so the
//! command returns when every task has ended and the tables can be built from the
//! shared run directories.

use super::{Experiment, Job, JobState, Options};
use crate::cli::CliError;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The command line that runs one job of `exp` under `opts` (after the program name).
pub fn job_args(exp: Experiment, opts: &Options, job_id: &str) -> Vec<String> {
    let mut a = vec!["experiment".to_string(), exp.name().to_string()];
    a.extend(option_args(opts));
    a.extend(["--job".to_string(), job_id.to_string()]);
    a
}

/// `opts` as `rail experiment` flags.
pub fn option_args(opts: &Options) -> Vec<String> {
    let seeds: Vec<String> = opts.seeds.iter().map(u64::to_string).collect();
    let mut a = vec!["--root".into(), opts.root.display().to_string(), "--seeds".into(), seeds.join(",")];
    a.extend(["--scenes".into(), opts.scenes.to_string(), "--val-scenes".into(), opts.val_scenes.to_string()]);
    if opts.quick {
        a.push("--quick".into());
    }
    a
}

/// What a backend did with a list of jobs.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Jobs that ran to the end.
    pub finished: Vec<String>,
    /// Jobs that failed, with their log files.
    pub failed: Vec<(String, PathBuf)>,
}

/// Run the pending `jobs` as child processes of `program` (the `rail` binary), at most
/// `parallel` at a time, with a progress bar over jobs unless `quiet`.
pub fn run_local(
    program: &Path,
    exp: Experiment,
    opts: &Options,
    jobs: &[Job],
    parallel: usize,
    quiet: bool,
) -> Result<Outcome, CliError> {
    let pending: Vec<&Job> = jobs.iter().filter(|j| !matches!(j.state(), Ok(JobState::Done))).collect();
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(pending.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template("jobs {bar:30} {pos}/{len} elapsed {elapsed} eta {eta} {msg}")
            .map_err(|e| e.to_string())?,
    );
    let next = std::sync::atomic::AtomicUsize::new(0);
    let outcome = std::sync::Mutex::new(Outcome::default());
    let spawn_error = std::sync::Mutex::new(None::<String>);
    std::thread::scope(|scope| {
        for _ in 0..parallel.max(1).min(pending.len().max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(job) = pending.get(k) else { break };
                bar.set_message(job.id.clone());
                match run_child(program, exp, opts, job) {
                    Ok(true) => outcome.lock().expect("no panics hold it").finished.push(job.id.clone()),
                    Ok(false) => {
                        outcome.lock().expect("no panics hold it").failed.push((job.id.clone(), job.log.clone()))
                    }
                    Err(e) => {
                        spawn_error.lock().expect("no panics hold it").get_or_insert(e);
                        break;
                    }
                }
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = spawn_error.into_inner().expect("no panics hold it") {
        return Err(e.into());
    }
    Ok(outcome.into_inner().expect("no panics hold it"))
}

/// One job as a child process; `Ok(false)` when it exited with an error.
fn run_child(program: &Path, exp: Experiment, opts: &Options, job: &Job) -> Result<bool, String> {
    let log = open_log(&job.log)?;
    let err = log.try_clone().map_err(|e| format!("{}: {e}", job.log.display()))?;
    let status = Command::new(program)
        .args(job_args(exp, opts, &job.id))
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .status()
        .map_err(|e| format!("cannot start {}: {e}", program.display()))?;
    Ok(status.success())
}

fn open_log(path: &Path) -> Result<std::fs::File, String> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: create: {e}", d.display()))?;
    }
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| format!("{}: open: {e}", path.display()))
}

/// How to submit to Slurm.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlurmOptions {
    /// The `sbatch` program.
    pub sbatch: PathBuf,
    /// Most array tasks running at once (`--array=...%N`; 0: Slurm's limit).
    pub parallel: usize,
    /// Extra `sbatch` options (partition, account, time limit), passed as they are.
    pub extra: Vec<String>,
}

/// The Slurm array script for the pending `jobs`: one task per job, each running
/// `program experiment NAME --job ID` with the experiment's options; task `i` runs the
/// `i`-th pending job, its output in that job's log.
pub fn slurm_script(program: &Path, exp: Experiment, opts: &Options, jobs: &[&Job], parallel: usize) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("#!/bin/bash\n");
    let _ = writeln!(s, "#SBATCH --job-name=rail-{}", exp.name());
    let throttle = if parallel > 0 { format!("%{parallel}") } else { String::new() };
    let _ = writeln!(s, "#SBATCH --array=0-{}{throttle}", jobs.len().saturating_sub(1));
    let _ = writeln!(s, "#SBATCH --ntasks=1");
    let _ = writeln!(s, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(s, "#SBATCH --output=/dev/null");
    s.push_str("# One task per pending job; each appends to its job's log.\n");
    s.push_str("ids=(");
    for j in jobs {
        let _ = write!(s, " {}", shell_quote(&j.id));
    }
    s.push_str(" )\nlogs=(");
    for j in jobs {
        let _ = write!(s, " {}", shell_quote(&j.log.display().to_string()));
    }
    s.push_str(" )\nid=${ids[$SLURM_ARRAY_TASK_ID]}\nlog=${logs[$SLURM_ARRAY_TASK_ID]}\n");
    let mut cmd = vec![shell_quote(&program.display().to_string())];
    cmd.extend(
        job_args(exp, opts, "ID").into_iter().map(|a| if a == "ID" { "\"$id\"".into() } else { shell_quote(&a) }),
    );
    let _ = writeln!(s, "exec {} >> \"$log\" 2>&1", cmd.join(" "));
    s
}

/// Submit the pending `jobs` as one Slurm array and wait for every task to end
/// (`sbatch --wait`). The script is kept in `<base>/slurm/`.
pub fn run_slurm(
    program: &Path,
    exp: Experiment,
    opts: &Options,
    jobs: &[Job],
    slurm: &SlurmOptions,
) -> Result<Outcome, CliError> {
    let pending: Vec<&Job> = jobs.iter().filter(|j| !matches!(j.state(), Ok(JobState::Done))).collect();
    if pending.is_empty() {
        return Ok(Outcome::default());
    }
    for j in &pending {
        open_log(&j.log)?;
    }
    let dir = opts.base().join("slurm");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: create: {e}", dir.display()))?;
    let script = dir.join(format!("{}.sbatch", exp.name()));
    let text = slurm_script(program, exp, opts, &pending, slurm.parallel);
    rail_std::fsutil::write_atomic(&script, text.as_bytes()).map_err(|e| format!("cannot write {e}"))?;
    let status = Command::new(&slurm.sbatch)
        .arg("--wait")
        .arg("--parsable")
        .args(&slurm.extra)
        .arg(&script)
        .stdin(Stdio::null())
        .status()
        .map_err(|e| format!("cannot run {}: {e} (is Slurm installed?)", slurm.sbatch.display()))?;
    // `--wait` exits non-zero when any task failed; which ones, the run directories say.
    let mut out = Outcome::default();
    for j in pending {
        match j.state()? {
            JobState::Done => out.finished.push(j.id.clone()),
            _ => out.failed.push((j.id.clone(), j.log.clone())),
        }
    }
    if !status.success() && out.failed.is_empty() {
        return Err(format!("{} {} exited with {status}", slurm.sbatch.display(), script.display()).into());
    }
    Ok(out)
}

/// `s` quoted for bash.
fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./,=:+".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_array_script_runs_one_pending_job_per_task() {
        let opts = Options::new("/tmp/exp root", true);
        let jobs = super::super::plan(Experiment::Table1, &opts);
        let refs: Vec<&Job> = jobs.iter().collect();
        let s = slurm_script(Path::new("/opt/rail/bin/rail"), Experiment::Table1, &opts, &refs, 2);
        assert!(s.starts_with("#!/bin/bash\n#SBATCH --job-name=rail-table1\n"), "{s}");
        assert!(s.contains(&format!("#SBATCH --array=0-{}%2\n", refs.len() - 1)), "{s}");
        assert!(
            s.contains("ids=( sac-rs-seed0 ppo-rs-seed0 sac-lag-seed0 ppo-lag-seed0 cpo-seed0 haco-seed0 rail-seed0 )"),
            "{s}"
        );
        assert!(s.contains("'/tmp/exp root/quick/logs/table1-rail-seed0.log'"), "{s}");
        assert!(
            s.contains("exec /opt/rail/bin/rail experiment table1 --root '/tmp/exp root' --seeds 0 --scenes 2 --val-scenes 2 --quick --job \"$id\" >> \"$log\" 2>&1"),
            "{s}"
        );
    }

    #[test]
    fn quoting_leaves_plain_words_alone() {
        assert_eq!(shell_quote("a-b_c.d/e,f=1"), "a-b_c.d/e,f=1");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
