//! The run directory: config, training progress, evaluation and checkpoints of one run.
//!
//! ```text
//! runs/<name>/
//!   config.json          the LoopConfig (what `rail train --resume` reloads)
//!   metrics.jsonl        one TrainProgress JSON object per finished training episode
//!   windows.jsonl        one WindowReport per window of training steps (diagnostics)
//!   report.svg           the training curves of `rail report`
//!   eval.json            the EvalReport of `rail eval` / `rail demo`
//!   checkpoints/
//!     latest             name of the newest complete checkpoint (e.g. `step-00005012`)
//!     step-00005012/     learner.safetensors  replay.safetensors  rail_state.json  loop.json
//!                        (on-policy runs: no replay; normalizer.json with VecNormalize)
//! ```
//!
//! A checkpoint is written into `step-N.tmp/` (every file through
//! [`rail_std::fsutil::write_atomic`]) and renamed to `step-N/` only when every file is
//! on disk; `latest` is then replaced the same way. A
//! run killed at any moment therefore leaves `latest` naming a complete checkpoint (or no
//! `latest` at all before the first one). The two newest checkpoints are kept whole;
//! older ones keep their policy (learner, controller state, loop state) and lose only
//! the replay buffer, which dominates their size and which a resume from `latest`
//! never reads: [`RunDir::checkpoints`] lists them for checkpoint selection on the
//! validation split (the paper keeps the best checkpoint on it).
//!
//! Checkpoints are taken at episode boundaries (the simulator's mid-episode state is not
//! saved), so resuming continues exactly where the saved run was: same networks, Adam
//! moments, replay contents and priorities, RNG positions, counters, and the
//! controller's whole state (`rail_state.json`, rail-core's `RailState` with every float
//! bit for bit), put back with `Rail::restore_state`. Progress and window lines written after the
//! checkpoint are dropped on resume, since the resumed run writes them again.

use crate::algo::{Algorithm, OffPolicy};
use crate::buffer::Replay;
use crate::rail_loop::{LoopConfig, LoopError, LoopState, RailTrainer};
use crate::runner::vec_normalize::VecNormalize;
use rail_core::state::RailState;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The per-episode progress lines.
pub const PROGRESS_FILE: &str = "metrics.jsonl";
/// The per-window diagnostics lines.
pub const WINDOWS_FILE: &str = "windows.jsonl";
/// The checkpoint file holding the controller's state.
pub const RAIL_STATE_FILE: &str = "rail_state.json";
/// The checkpoint file holding the learner ([`Algorithm::save`]); which learner it is,
/// the run's config says (`algo`).
pub const LEARNER_FILE: &str = "learner.safetensors";
/// The checkpoint file holding the replay buffer (only in the two newest checkpoints).
pub const REPLAY_FILE: &str = "replay.safetensors";
/// The checkpoint file of an on-policy run's running standardisation.
pub const NORMALIZER_FILE: &str = "normalizer.json";

/// A run-directory operation that failed: what, on which path, and why.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// A file could not be read, written or parsed.
    #[error("{path}: {why}")]
    File {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        why: String,
    },
    /// Building the trainer from the saved parts failed.
    #[error(transparent)]
    Loop(#[from] LoopError),
}

fn ferr(path: &Path, why: impl std::fmt::Display) -> RunDirError {
    RunDirError::File { path: path.to_path_buf(), why: why.to_string() }
}

fn werr(e: rail_std::fsutil::AtomicWriteError) -> RunDirError {
    let why = format!("{}: {}", e.step, e.source);
    RunDirError::File { path: e.path, why }
}

/// Replace `path` with `bytes` atomically ([`rail_std::fsutil::write_atomic`]).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    rail_std::fsutil::write_atomic(path, bytes).map_err(werr)
}

/// A run directory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The directory `root` (created, with `checkpoints/`, if missing).
    pub fn create(root: impl Into<PathBuf>) -> Result<Self, RunDirError> {
        let root = root.into();
        let ck = root.join("checkpoints");
        std::fs::create_dir_all(&ck).map_err(|e| ferr(&ck, format!("create: {e}")))?;
        Ok(Self { root })
    }

    /// An existing run directory (it must hold a `config.json`).
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, RunDirError> {
        let root = root.into();
        let cfg = root.join("config.json");
        if !cfg.is_file() {
            return Err(ferr(&cfg, "missing: not a run directory (no config.json)"));
        }
        Self::create(root)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.root
    }

    /// Path of a file inside it.
    pub fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Save the run's config.
    pub fn write_config(&self, cfg: &LoopConfig) -> Result<(), RunDirError> {
        let s = serde_json::to_string_pretty(cfg).map_err(|e| ferr(&self.file("config.json"), e))?;
        write_atomic(&self.file("config.json"), s.as_bytes())
    }

    /// Load the run's config.
    pub fn read_config(&self) -> Result<LoopConfig, RunDirError> {
        let p = self.file("config.json");
        let s = std::fs::read_to_string(&p).map_err(|e| ferr(&p, format!("read: {e}")))?;
        serde_json::from_str(&s).map_err(|e| ferr(&p, format!("parse: {e}")))
    }

    /// Append one JSON line to `metrics.jsonl` (one per training episode).
    pub fn append_progress<T: serde::Serialize>(&self, line: &T) -> Result<(), RunDirError> {
        self.append_line(PROGRESS_FILE, line)
    }

    /// Append one closed diagnostics window to `windows.jsonl`.
    pub fn append_window(&self, w: &crate::metrics::WindowReport) -> Result<(), RunDirError> {
        self.append_line(WINDOWS_FILE, w)
    }

    fn append_line<T: serde::Serialize>(&self, name: &str, line: &T) -> Result<(), RunDirError> {
        let p = self.file(name);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| ferr(&p, format!("open: {e}")))?;
        let s = serde_json::to_string(line).map_err(|e| ferr(&p, e))?;
        writeln!(f, "{s}").map_err(|e| ferr(&p, format!("append: {e}")))
    }

    /// Keep only the progress lines of episodes and the windows that ended at or before
    /// `env_steps` (what a checkpoint taken then had written).
    pub fn truncate_progress(&self, env_steps: u64) -> Result<(), RunDirError> {
        self.truncate_lines(PROGRESS_FILE, env_steps, |v| v.get("counters")?.get("env_steps")?.as_u64())?;
        self.truncate_lines(WINDOWS_FILE, env_steps, |v| v.get("end_step")?.as_u64())
    }

    fn truncate_lines(
        &self,
        name: &str,
        env_steps: u64,
        step_of: impl Fn(&serde_json::Value) -> Option<u64>,
    ) -> Result<(), RunDirError> {
        let p = self.file(name);
        let Ok(s) = std::fs::read_to_string(&p) else { return Ok(()) };
        let mut kept = String::new();
        for line in s.lines() {
            let v: Option<serde_json::Value> = serde_json::from_str(line).ok();
            if v.as_ref().and_then(&step_of).is_some_and(|n| n <= env_steps) {
                kept.push_str(line);
                kept.push('\n');
            }
        }
        write_atomic(&p, kept.as_bytes())
    }

    /// Save `value` as pretty JSON in `name`.
    pub fn write_json<T: serde::Serialize>(&self, name: &str, value: &T) -> Result<(), RunDirError> {
        let p = self.file(name);
        let s = serde_json::to_string_pretty(value).map_err(|e| ferr(&p, e))?;
        write_atomic(&p, s.as_bytes())
    }

    /// The newest complete checkpoint, if any.
    pub fn latest_checkpoint(&self) -> Result<Option<PathBuf>, RunDirError> {
        let p = self.root.join("checkpoints").join("latest");
        match std::fs::read_to_string(&p) {
            Ok(name) => {
                let dir = self.root.join("checkpoints").join(name.trim());
                if dir.is_dir() {
                    Ok(Some(dir))
                } else {
                    Err(ferr(&dir, "named by checkpoints/latest but missing"))
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(ferr(&p, format!("read: {e}"))),
        }
    }

    /// Save a checkpoint of `t` (call at an episode boundary).
    pub fn save_checkpoint<A: OffPolicy>(&self, t: &RailTrainer<A>) -> Result<PathBuf, RunDirError> {
        self.commit_checkpoint(&t.state(), t.world.rail().state(), |tmp| {
            t.agent.save(&tmp.join(LEARNER_FILE)).map_err(|e| ferr(tmp, e))?;
            t.replay.save(&tmp.join(REPLAY_FILE)).map_err(|e| ferr(tmp, e))
        })
    }

    /// Save a checkpoint of a run without a replay buffer (on-policy,
    /// [`crate::rail_loop::OnPolicyTrainer`], or offline): the learner, the controller's
    /// state, the counters in `state`, and the running standardisation `normalizer`
    /// (`normalizer.json`) that evaluation applies frozen.
    pub fn save_learner_checkpoint<A: Algorithm>(
        &self,
        agent: &A,
        state: &LoopState,
        rail: &RailState,
        normalizer: Option<&VecNormalize>,
    ) -> Result<PathBuf, RunDirError> {
        self.commit_checkpoint(state, rail, |tmp| {
            agent.save(&tmp.join(LEARNER_FILE)).map_err(|e| ferr(tmp, e))?;
            if let Some(n) = normalizer {
                let p = tmp.join(NORMALIZER_FILE);
                let js = serde_json::to_string_pretty(n).map_err(|e| ferr(&p, e))?;
                write_atomic(&p, js.as_bytes())?;
            }
            Ok(())
        })
    }

    /// The running standardisation of checkpoint `dir`, if its run had one.
    pub fn load_normalizer(dir: &Path) -> Result<Option<VecNormalize>, RunDirError> {
        let p = dir.join(NORMALIZER_FILE);
        match std::fs::read_to_string(&p) {
            Ok(s) => serde_json::from_str(&s).map(Some).map_err(|e| ferr(&p, format!("parse: {e}"))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(ferr(&p, format!("read: {e}"))),
        }
    }

    /// Write a checkpoint named by `state`'s step count: `write_files` puts the
    /// learner's files into the temporary directory, then the controller and loop state
    /// go beside them, and the directory is renamed into place and made `latest`
    /// (module docs).
    fn commit_checkpoint(
        &self,
        state: &LoopState,
        rail: &RailState,
        write_files: impl FnOnce(&Path) -> Result<(), RunDirError>,
    ) -> Result<PathBuf, RunDirError> {
        let ck = self.root.join("checkpoints");
        let name = format!("step-{:08}", state.counters.env_steps);
        let dir = ck.join(&name);
        let tmp = ck.join(format!("{name}.tmp"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| ferr(&tmp, format!("remove stale: {e}")))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| ferr(&tmp, format!("create: {e}")))?;
        write_files(&tmp)?;
        let rs = tmp.join(RAIL_STATE_FILE);
        let js = serde_json::to_string_pretty(rail).map_err(|e| ferr(&rs, e))?;
        write_atomic(&rs, js.as_bytes())?;
        let js = serde_json::to_string_pretty(state).map_err(|e| ferr(&tmp, e))?;
        write_atomic(&tmp.join("loop.json"), js.as_bytes())?;
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| ferr(&dir, format!("remove old: {e}")))?;
        }
        rail_std::fsutil::rename_durable(&tmp, &dir).map_err(werr)?;
        write_atomic(&ck.join("latest"), name.as_bytes())?;
        self.prune(&name)?;
        Ok(dir)
    }

    /// Every complete checkpoint (one with its learner), oldest first; the older ones
    /// may lack the replay buffer (module docs), so they can be evaluated, not resumed.
    pub fn checkpoints(&self) -> Result<Vec<PathBuf>, RunDirError> {
        let ck = self.root.join("checkpoints");
        let mut names: Vec<String> = std::fs::read_dir(&ck)
            .map_err(|e| ferr(&ck, format!("list: {e}")))?
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.starts_with("step-") && !n.ends_with(".tmp"))
            .filter(|n| ck.join(n).join(LEARNER_FILE).is_file())
            .collect();
        names.sort();
        Ok(names.into_iter().map(|n| ck.join(n)).collect())
    }

    /// Drop the replay buffer of all but the two newest checkpoints (never `keep`).
    fn prune(&self, keep: &str) -> Result<(), RunDirError> {
        let ck = self.root.join("checkpoints");
        let mut names: Vec<String> = std::fs::read_dir(&ck)
            .map_err(|e| ferr(&ck, format!("list: {e}")))?
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.starts_with("step-") && !n.ends_with(".tmp"))
            .collect();
        names.sort();
        let n = names.len();
        for old in names.iter().take(n.saturating_sub(2)) {
            if old != keep {
                let replay = ck.join(old).join(REPLAY_FILE);
                match std::fs::remove_file(&replay) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(ferr(&replay, format!("remove: {e}"))),
                }
            }
        }
        Ok(())
    }

    /// Load the learner of checkpoint `dir` (for a resume, or the actor evaluation
    /// needs); `A` must be the run's learner (`LoopConfig::algo`).
    pub fn load_learner<A: Algorithm>(dir: &Path) -> Result<A, RunDirError> {
        let p = dir.join(LEARNER_FILE);
        A::load(&p).map_err(|e| ferr(&p, format!("load {}: {e}", A::NAME)))
    }

    /// Load the controller state of checkpoint `dir` (for `Rail::restore_state`). A
    /// checkpoint without one (written before the controller's state was saved) cannot
    /// be resumed or evaluated: a fresh controller would silently forget what its bandit
    /// learnt.
    pub fn load_rail_state(dir: &Path) -> Result<RailState, RunDirError> {
        let p = dir.join(RAIL_STATE_FILE);
        let s = match std::fs::read_to_string(&p) {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(ferr(
                    &p,
                    "missing: the checkpoint has no saved controller state (a checkpoint from before \
                     it was saved?); it cannot be resumed or evaluated, train a new run",
                ))
            }
            Err(e) => return Err(ferr(&p, format!("read: {e}"))),
        };
        serde_json::from_str(&s).map_err(|e| ferr(&p, format!("parse: {e}")))
    }

    /// Load the loop state of checkpoint `dir`.
    pub fn load_state(dir: &Path) -> Result<LoopState, RunDirError> {
        let p = dir.join("loop.json");
        let s = std::fs::read_to_string(&p).map_err(|e| ferr(&p, format!("read: {e}")))?;
        serde_json::from_str(&s).map_err(|e| ferr(&p, format!("parse: {e}")))
    }

    /// Rebuild the trainer of checkpoint `dir` under `cfg` (the run's config, possibly
    /// with a larger `steps`).
    pub fn resume<A: OffPolicy>(&self, cfg: LoopConfig, dir: &Path) -> Result<RailTrainer<A>, RunDirError> {
        let agent = Self::load_learner::<A>(dir)?;
        let replay = Replay::load(&dir.join(REPLAY_FILE)).map_err(|e| ferr(dir, e))?;
        let rail = Self::load_rail_state(dir)?;
        let state = Self::load_state(dir)?;
        self.truncate_progress(state.counters.env_steps)?;
        Ok(RailTrainer::restore(cfg, agent, replay, rail, &state)?)
    }
}
