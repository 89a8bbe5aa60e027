//! `rail train`: train a RAIL agent into a run directory, or resume one.
//!
//! `--algo NAME` picks the learner ([`crate::algo::KNOWN`]); its settings are its
//! config's fields, set from a TOML file (`--algo-config FILE`) and then from
//! `--set key=value` flags (dotted keys for nested fields), both laid over what the
//! shared flags (`--hidden`, `--lr`, `--threads`, ...) give, through serde
//! ([`crate::algo::settings`]): every field can be set, none has its own flag. The
//! overrides are saved in the run's `config.json`, so `--resume` keeps them.
//!
//! A new run starts from a preset (`--preset rail`, RAIL's learner, the default with
//! `sac`; `--preset paper`, the paper-literal setup, the default with other learners).
//! The run's own settings (the world, the human, the dual reward, the loop: the keys of
//! `config.json`) are set the same way: `--config FILE` (TOML, `[sim]`, `[human]`, ...
//! tables) and then `--config-set key=value`, laid over the defaults (or, with
//! `--resume`, over the run's config), before the dedicated flags, which win.

use super::CliError;
use crate::algo::{check_name, settings, Algorithm, Bc, Cpo, Haco, OffPolicy, OnPolicy, Ppo, Sac};
use crate::rail_loop::{total_counters, LoopConfig, LoopState, OnPolicyTrainer, RailTrainer, TrainProgress};
use crate::run_dir::RunDir;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Options of `rail train`. Unset options keep the preset's values ([`TrainArgs::base`]:
/// RAIL's learner, [`LoopConfig::rail`], or the paper's setup, [`LoopConfig::default`]).
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// The method (sac, haco, ppo, sac-rs, ppo-rs, sac-lag, ppo-lag, cpo): RAIL's and HACO's
    /// learners, or a baseline without the human, which starts from its own preset. With
    /// --resume: the run's unless given.
    #[arg(long)]
    pub algo: Option<String>,
    /// TOML file of learner settings (keys of the learner's config; tables for nested
    /// fields).
    #[arg(long, value_name = "FILE")]
    pub algo_config: Option<PathBuf>,
    /// One learner setting, KEY=VALUE (value in TOML syntax: 3e-4, true, [64, 64]);
    /// repeatable, applied after --algo-config.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// What a new run starts from: `rail`, RAIL's learner (SAC as PVP observing the lane
    /// command, the best measured configuration; the default with the `sac` learner), or
    /// `paper`, the paper-literal setup (the default with any other learner). Not with
    /// --resume.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// TOML file of run settings: the keys of the run's config.json (tables `[sim]`,
    /// `[human]`, `[reward]`, ...); applied first, the other flags over it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// One run setting, KEY=VALUE (dotted keys: human.motion.lane_offset=0.6);
    /// repeatable, applied after --config.
    #[arg(long = "config-set", value_name = "KEY=VALUE")]
    pub config_set: Vec<String>,
    /// Environment steps to train for (with --resume: the new total).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Attack during training: none, can, spoof, mask, blind, freeze, combined.
    #[arg(long)]
    pub attack: Option<String>,
    /// Put the CAN injection at the actuator instead of before the safety layer.
    #[arg(long)]
    pub can_at_actuator: bool,
    /// Master seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run directory of a new run (a suffix is added if it exists).
    #[arg(long, default_value = "runs/rail")]
    pub out: PathBuf,
    /// Continue the run in DIR from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// SAC batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Hidden layer widths, comma-separated (e.g. 256,256).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Learning rate of actor, critics and entropy coefficient.
    #[arg(long)]
    pub lr: Option<f32>,
    /// Random-action steps before SAC updates start.
    #[arg(long)]
    pub learning_starts: Option<u64>,
    /// Gradient updates per environment step.
    #[arg(long)]
    pub updates_per_step: Option<usize>,
    /// Off-policy updates on every this many environment steps (update-to-data ratio
    /// updates-per-step / train-every).
    #[arg(long)]
    pub train_every: Option<u64>,
    /// Checkpoint at the first episode end after every this many steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Replay capacity.
    #[arg(long)]
    pub replay_capacity: Option<usize>,
    /// Uniform replay instead of risk-prioritized.
    #[arg(long)]
    pub uniform_replay: bool,
    /// Train without the simulated human.
    #[arg(long)]
    pub no_human: bool,
    /// Dual reward: takeover penalty weight.
    #[arg(long)]
    pub w_takeover: Option<f32>,
    /// Dual reward: safety-event penalty weight.
    #[arg(long)]
    pub w_event: Option<f32>,
    /// Dual reward: low-IRS shaping weight.
    #[arg(long)]
    pub w_irs: Option<f32>,
    /// Dual reward: shield-use penalty weight (0 = the "w/o shield penalty" ablation).
    #[arg(long)]
    pub w_shield: Option<f32>,
    /// Traffic density (vehicles per 10 m of lane).
    #[arg(long)]
    pub density: Option<f64>,
    /// SafeMetaDrive's mode: crashes cost and are penalised but do not end the episode.
    #[arg(long)]
    pub safe_env: bool,
    /// Observation layout: v1 (95 values, 72-beam 60 m LiDAR) or v2 (nearest objects,
    /// 240-beam 50 m LiDAR and its range rates; rail-sim's `observation` module). Not
    /// changeable on --resume (the networks are sized by it).
    #[arg(long)]
    pub observation: Option<String>,
    /// SAC compute threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Weight of the behaviour-cloning term on takeover transitions (0: plain SAC).
    #[arg(long)]
    pub bc_weight: Option<f32>,
    /// Behaviour-cloning loss: mse (of the mean action) or nll (likelihood of the
    /// human's action; also trains the log-std).
    #[arg(long)]
    pub bc_loss: Option<String>,
    /// Standardise SAC's observations with the expert drive's statistics.
    #[arg(long)]
    pub obs_norm: bool,
    /// The recorded dataset an offline learner (bc) learns from (`rail dataset record`).
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    /// The config a new run starts from ([`TrainArgs::preset`]), before the other options.
    pub fn base(&self) -> Result<LoopConfig, CliError> {
        let name = crate::algo::method(self.algo.as_deref().unwrap_or(Sac::NAME))?.name;
        let sac = name == Sac::NAME;
        if name != Sac::NAME && name != Haco::NAME {
            return match &self.preset {
                None => Ok(LoopConfig::baseline(name)?),
                Some(p) => Err(format!(
                    "--preset {p}: the baseline `{name}` starts from its own preset (LoopConfig::baseline); \
                     --preset is for sac and haco"
                )
                .into()),
            };
        }
        match self.preset.as_deref() {
            None if sac => Ok(LoopConfig::rail()),
            None | Some("paper") => Ok(LoopConfig::default()),
            Some("rail") if sac => Ok(LoopConfig::rail()),
            Some("rail") => Err(format!(
                "--preset rail is RAIL's learner on `sac`; with --algo {} use --preset paper",
                self.algo.as_deref().unwrap_or_default()
            )
            .into()),
            Some(other) => Err(format!("--preset `{other}`: expected rail or paper").into()),
        }
    }

    /// `base` with every option given on the command line applied; the learner's
    /// settings are checked against its config here, before anything is written.
    pub fn apply(&self, mut c: LoopConfig) -> Result<LoopConfig, CliError> {
        let mut run = match &self.config {
            Some(p) => settings::read_toml(p)?,
            None => settings::Overrides::new(),
        };
        for kv in &self.config_set {
            let (k, v) = settings::parse_set(kv)?;
            run.insert(k, v);
        }
        c = settings::overlay(&c, &run, "run")?;
        if let Some(v) = &self.algo {
            c.algo = check_name(v)?.to_string();
        }
        if let Some(p) = &self.algo_config {
            c.algo_settings.extend(settings::read_toml(p)?);
        }
        for kv in &self.set {
            let (k, v) = settings::parse_set(kv)?;
            c.algo_settings.insert(k, v);
        }
        if let Some(v) = self.steps {
            c.steps = v;
        }
        if let Some(v) = &self.attack {
            c.attack = v.clone();
        }
        if self.can_at_actuator {
            c.can_at_actuator = true;
        }
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.batch {
            c.batch = v;
        }
        if let Some(v) = &self.hidden {
            c.hidden = v.clone();
        }
        if let Some(v) = self.lr {
            c.lr = v;
        }
        if let Some(v) = self.bc_weight {
            c.bc_weight = v;
        }
        if let Some(v) = &self.bc_loss {
            c.bc_loss = match v.as_str() {
                "mse" => crate::algo::BcLoss::Mse,
                "nll" => crate::algo::BcLoss::Nll,
                other => return Err(format!("--bc-loss `{other}`: expected mse or nll").into()),
            };
        }
        if self.obs_norm {
            c.obs_norm = true;
        }
        if let Some(v) = self.learning_starts {
            c.learning_starts = v;
        }
        if let Some(v) = self.updates_per_step {
            c.updates_per_step = v;
        }
        if let Some(v) = self.train_every {
            c.train_every = v;
        }
        if let Some(v) = self.checkpoint_every {
            c.checkpoint_every = v;
        }
        if let Some(v) = self.replay_capacity {
            c.replay_capacity = v;
        }
        if self.uniform_replay {
            c.priority = None;
        }
        if self.no_human {
            c.human_in_training = false;
        }
        if let Some(v) = self.w_takeover {
            c.reward.takeover = v;
        }
        if let Some(v) = self.w_event {
            c.reward.safety_event = v;
        }
        if let Some(v) = self.w_irs {
            c.reward.low_irs = v;
        }
        if let Some(v) = self.w_shield {
            c.reward.shield_use = v;
        }
        if let Some(v) = self.density {
            c.sim.traffic_density = v;
        }
        if self.safe_env {
            c.sim = c.sim.safe();
        }
        if let Some(v) = &self.observation {
            let base = rail_sim::SimConfig { lidar_beams: None, lidar_range: None, ..c.sim.clone() };
            c.sim = match v.as_str() {
                "v1" => rail_sim::SimConfig { observation: rail_sim::ObsVersion::V1, ..base },
                "v2" => base.with_obs_v2(),
                other => return Err(format!("--observation `{other}`: expected v1 or v2").into()),
            };
        }
        if let Some(v) = self.threads {
            c.threads = v;
        }
        if let Some(p) = &self.dataset {
            c.dataset = Some(p.display().to_string());
        }
        check_learner_settings(&c)?;
        c.validate()?;
        Ok(c)
    }
}

/// Refuse a run whose learner is unknown or whose learner settings do not fit its config
/// (unknown key, wrong type), naming the key.
pub fn check_learner_settings(c: &LoopConfig) -> Result<(), CliError> {
    fn check<A: Algorithm>(c: &LoopConfig) -> Result<(), CliError> {
        settings::overlay(&A::base_config(&c.learner_context(None)), &c.algo_settings, A::NAME)?;
        Ok(())
    }
    if crate::algo::method(&c.algo)?.kind == crate::algo::LearnerKind::Offline && c.dataset.is_none() {
        return Err(format!(
            "`{}` learns from a recorded dataset: give --dataset FILE (`rail dataset record` writes one)",
            c.algo
        )
        .into());
    }
    match c.learner()? {
        Sac::NAME => check::<Sac>(c),
        Haco::NAME => check::<Haco>(c),
        Ppo::NAME => check::<Ppo>(c),
        Cpo::NAME => check::<Cpo>(c),
        Bc::NAME => check::<Bc>(c),
        other => Err(format!("`{other}` has no trainer in `rail train` yet").into()),
    }
}

/// The training progress bar over `total` `unit`s (hidden when `quiet`).
fn train_bar(total: u64, quiet: bool, unit: &str) -> Result<ProgressBar, CliError> {
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    let template = format!("train {{bar:30}} {{pos}}/{{len}} {unit} {{per_sec}} eta {{eta}} {{msg}}");
    bar.set_style(ProgressStyle::with_template(&template).map_err(|e| e.to_string())?);
    Ok(bar)
}

/// Train `t` in `dir` up to its config's `steps`: progress lines into `metrics.jsonl`,
/// a checkpoint at the first episode end after every `checkpoint_every` steps and one at
/// the end.
pub fn train_in<A: OffPolicy>(dir: &RunDir, mut t: RailTrainer<A>, quiet: bool) -> Result<RailTrainer<A>, CliError> {
    let total = t.config().steps;
    let every = t.config().checkpoint_every;
    let bar = train_bar(total, quiet, "steps")?;
    bar.set_position(t.counters().env_steps);
    let next_after = |steps: u64| steps.checked_div(every).map_or(u64::MAX, |q| (q + 1) * every);
    let mut next_ck = next_after(t.counters().env_steps);
    let mut err: Option<CliError> = None;
    let mut werr: Option<CliError> = None;
    t.run_until(
        total,
        |tr| {
            if let Some(w) = tr.closed_window() {
                if let Err(e) = dir.append_window(w) {
                    werr.get_or_insert(e.into());
                }
            }
            true
        },
        |tr, p| {
            if let Err(e) = dir.append_progress(p) {
                err.get_or_insert(e.into());
            }
            if tr.counters().env_steps >= next_ck {
                if let Err(e) = dir.save_checkpoint(tr) {
                    err.get_or_insert(e.into());
                }
                next_ck = next_after(tr.counters().env_steps);
            }
            bar.set_position(tr.counters().env_steps);
            bar.set_message(format!(
                "ep {} ret {:.1} TO {} viol {}",
                p.counters.episodes, p.episode_return, p.counters.takeovers, p.counters.safety_violations
            ));
        },
    )?;
    if let Some(e) = err.or(werr) {
        return Err(e);
    }
    dir.save_checkpoint(&t)?;
    bar.finish_and_clear();
    Ok(t)
}

/// What a run's networks read: the layout, its LiDAR and its lane command.
fn observes(sim: &rail_sim::SimConfig) -> (rail_sim::ObsVersion, usize, u64, rail_sim::LaneCommand) {
    (sim.observation, sim.beams(), sim.lidar_range_m().to_bits(), sim.lane_command)
}

fn describe_observation(sim: &rail_sim::SimConfig) -> String {
    format!(
        "{} with {} beams to {} m and lane command {}",
        sim.observation,
        sim.beams(),
        sim.lidar_range_m(),
        sim.lane_command
    )
}

/// `rail train`: the run's config and directory (new, or the one resumed), then the
/// run with the learner the config names.
pub fn run(args: &TrainArgs) -> Result<(), CliError> {
    let t0 = std::time::Instant::now();
    let (dir, cfg, resume) = match &args.resume {
        Some(d) => {
            if args.preset.is_some() {
                return Err("--preset names what a new run starts from; a resumed run keeps its config".into());
            }
            let dir = RunDir::open(d)?;
            let old = dir.read_config()?;
            let cfg = args.apply(old.clone())?;
            if observes(&cfg.sim) != observes(&old.sim) {
                return Err(format!(
                    "the run in {} observes {} ({} values) and would go on observing {}; its networks \
                     read one observation",
                    d.display(),
                    describe_observation(&old.sim),
                    old.sim.obs_dim(),
                    describe_observation(&cfg.sim),
                )
                .into());
            }
            dir.write_config(&cfg)?;
            (dir, cfg, true)
        }
        None => {
            let cfg = args.apply(args.base()?)?;
            let dir = RunDir::create(super::fresh_run_dir(&args.out)?)?;
            dir.write_config(&cfg)?;
            (dir, cfg, false)
        }
    };
    match cfg.learner()? {
        Sac::NAME => run_with::<Sac>(&dir, cfg, resume, args.quiet, t0),
        Haco::NAME => run_with::<Haco>(&dir, cfg, resume, args.quiet, t0),
        Ppo::NAME => run_on_policy::<Ppo>(&dir, cfg, resume, args.quiet, t0),
        Cpo::NAME => run_on_policy::<Cpo>(&dir, cfg, resume, args.quiet, t0),
        Bc::NAME => run_offline::<Bc>(&dir, cfg, resume, args.quiet, t0),
        other => Err(format!("`{other}` has no trainer in `rail train` yet").into()),
    }
}

/// Train the on-policy run in `dir` with the learner `A` (a fresh run: on-policy runs
/// are not resumed, [`OnPolicyTrainer`]): one progress line per finished episode (its
/// counters those at the end of the rollout it ended in), a checkpoint after the update
/// of each rollout that passes a multiple of `checkpoint_every` steps, and one at the end.
fn run_on_policy<A: OnPolicy>(
    dir: &RunDir,
    cfg: LoopConfig,
    resume: bool,
    quiet: bool,
    t0: std::time::Instant,
) -> Result<(), CliError> {
    if resume {
        return Err(format!(
            "{}: `{}` is on-policy, and an on-policy run is not resumed (its environments' \
             mid-episode state is not saved); train a new run with the larger --steps",
            dir.path().display(),
            cfg.algo
        )
        .into());
    }
    let mut t = OnPolicyTrainer::<A>::build(cfg.clone())?;
    let bar = train_bar(cfg.steps, quiet, "steps")?;
    let every = cfg.checkpoint_every;
    let mut next_ck = if every == 0 { u64::MAX } else { every };
    let mut written = vec![0usize; cfg.n_envs];
    let mut err: Option<CliError> = None;
    fn save<A: OnPolicy>(
        dir: &RunDir,
        cfg: &LoopConfig,
        agent: &A,
        envs: &[crate::rail_loop::DrivingTask],
        rollouts: u64,
        norm: Option<&crate::runner::vec_normalize::VecNormalize>,
    ) -> Result<(), CliError> {
        let state = LoopState::fresh(cfg, total_counters(envs, rollouts));
        dir.save_learner_checkpoint(agent, &state, envs[0].rail_state(), norm)?;
        Ok(())
    }
    let report = t.run(|agent, stats, done| {
        let counters = total_counters(done.envs, done.rollouts);
        let learner: std::collections::BTreeMap<String, f32> =
            crate::algo::UpdateStats::scalars(stats).into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        let mut last = None;
        for (env, seen) in done.envs.iter().zip(written.iter_mut()) {
            for (s, shaped) in &env.finished()[*seen..] {
                let p = TrainProgress {
                    counters,
                    episode_return: s.env_return,
                    episode_dual_return: *shaped,
                    episode_steps: s.steps,
                    episode_success: s.safe_success(),
                    episode_takeover_ticks: 0,
                    episode_airs: if s.steps > 0 { s.irs_sum / f64::from(s.steps) } else { 0.0 },
                    learner: learner.clone(),
                };
                if let Err(e) = dir.append_progress(&p) {
                    err.get_or_insert(e.into());
                }
                last = Some(p);
            }
            *seen = env.finished().len();
        }
        if done.steps >= next_ck {
            if let Err(e) = save(dir, &cfg, agent, done.envs, done.rollouts, done.normalizer) {
                err.get_or_insert(e);
            }
            next_ck = (done.steps / every + 1) * every;
        }
        bar.set_position(done.steps);
        if let Some(p) = last {
            bar.set_message(format!(
                "ep {} ret {:.1} viol {}",
                counters.episodes, p.episode_return, counters.safety_violations
            ));
        }
    });
    if let Some(e) = err {
        return Err(e);
    }
    save(dir, &cfg, &t.agent, &t.envs, report.rollouts, report.normalizer.as_ref())?;
    bar.finish_and_clear();
    let c = total_counters(&t.envs, report.rollouts);
    println!(
        "trained {} steps with {} ({} episodes, {} updates) in {:.1} s: {} safety violations; run directory {}",
        c.env_steps,
        cfg.algo,
        c.episodes,
        c.updates,
        t0.elapsed().as_secs_f64(),
        c.safety_violations,
        dir.path().display()
    );
    Ok(())
}

/// Train the offline run in `dir` with the learner `A` on the run's dataset: `steps`
/// gradient updates, then one checkpoint whose counters say what the data cost (data
/// usage: the dataset's rows; training safety violations: its rows with a safety cost).
fn run_offline<A: OffPolicy>(
    dir: &RunDir,
    cfg: LoopConfig,
    resume: bool,
    quiet: bool,
    t0: std::time::Instant,
) -> Result<(), CliError> {
    if resume {
        return Err(format!("{}: an offline run is not resumed; train a new one", dir.path().display()).into());
    }
    let path = cfg.dataset.as_deref().ok_or_else(|| {
        format!("`{}` learns from a recorded dataset: give --dataset FILE (`rail dataset record` writes one)", cfg.algo)
    })?;
    let data = crate::buffer::Dataset::load(std::path::Path::new(path))?;
    if data.obs_dim() != cfg.sim.obs_dim() || data.act_dim() != 2 {
        return Err(format!(
            "{path}: rows of {} observation and {} action values; the run's world observes {} ({}) with 2 actions",
            data.obs_dim(),
            data.act_dim(),
            cfg.sim.obs_dim(),
            describe_observation(&cfg.sim)
        )
        .into());
    }
    let mut agent: A = cfg.build_learner()?;
    let bar = train_bar(cfg.steps, quiet, "updates")?;
    let oc = crate::runner::offline::OfflineConfig { updates: cfg.steps, batch_size: cfg.batch, seed: cfg.seed };
    crate::runner::offline::train(&mut agent, &data, &oc, |k, _| {
        if k % 100 == 0 {
            bar.set_position(k);
        }
    })?;
    bar.finish_and_clear();
    let rows = data.rows();
    let counters = crate::metrics::TrainingCounters {
        env_steps: rows.len() as u64,
        episodes: rows.iter().filter(|r| r.terminated || r.truncated).count() as u64,
        safety_violations: rows.iter().filter(|r| r.cost > 0.0).count() as u64,
        updates: cfg.steps,
        ..Default::default()
    };
    let rail = rail_core::Rail::new(cfg.rail_config()?).map_err(|e| format!("rail-core config: {e:?}"))?;
    let state = LoopState::fresh(&cfg, counters);
    dir.save_learner_checkpoint(&agent, &state, rail.state(), None)?;
    println!(
        "trained {} with {} updates on {} rows of {path} in {:.1} s; run directory {}",
        cfg.algo,
        cfg.steps,
        rows.len(),
        t0.elapsed().as_secs_f64(),
        dir.path().display()
    );
    Ok(())
}

/// Train the run in `dir` with the learner `A`: from its last checkpoint when `resume`
/// (from scratch when it has none), else fresh.
fn run_with<A: OffPolicy>(
    dir: &RunDir,
    cfg: LoopConfig,
    resume: bool,
    quiet: bool,
    t0: std::time::Instant,
) -> Result<(), CliError> {
    let ck = if resume { dir.latest_checkpoint()? } else { None };
    let t = match ck {
        Some(ck) => {
            eprintln!("resuming {} from {}", dir.path().display(), ck.display());
            dir.resume::<A>(cfg, &ck)?
        }
        None => {
            if resume {
                eprintln!("no checkpoint in {}: starting over", dir.path().display());
                dir.truncate_progress(0)?;
            }
            RailTrainer::<A>::build(cfg)?
        }
    };
    let t = train_in(dir, t, quiet)?;
    let c = t.counters();
    println!(
        "trained {} steps with {} ({} episodes, {} updates) in {:.1} s: {} safety violations, {} takeovers; run directory {}",
        c.env_steps,
        t.config().algo,
        c.episodes,
        c.updates,
        t0.elapsed().as_secs_f64(),
        c.safety_violations,
        c.takeovers,
        dir.path().display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn args(extra: &[&str]) -> TrainArgs {
        let argv = ["rail", "train"].iter().chain(extra).copied();
        match Cli::try_parse_from(argv).unwrap().command {
            Command::Train(a) => *a,
            other => panic!("parsed {other:?}"),
        }
    }

    #[test]
    fn algo_and_its_settings_come_from_flags_and_a_file() {
        let dir = std::env::temp_dir().join(format!("rail-train-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("sac.toml");
        std::fs::write(&file, "actor_lr = 0.5\ntarget_entropy = -3.0\n").unwrap();
        let f = file.to_str().unwrap();
        let a = args(&[
            "--algo",
            "sac",
            "--algo-config",
            f,
            "--set",
            "actor_lr=2e-4",
            "--set",
            "hidden=[8, 8]",
            "--lr",
            "0.01",
        ]);
        let c = a.apply(LoopConfig::default()).unwrap();
        assert_eq!(c.algo, "sac");
        let sac = settings::overlay(&Sac::base_config(&c.learner_context(None)), &c.algo_settings, "sac").unwrap();
        // --set wins over the file, the file over the shared flags; the rest is shared.
        assert_eq!((sac.actor_lr, sac.critic_lr, sac.target_entropy), (2e-4, 0.01, Some(-3.0)));
        assert_eq!(sac.hidden, vec![8, 8]);
        // Existing flags keep working beside them.
        let c = args(&["--steps", "7", "--bc-weight", "3"]).apply(LoopConfig::default()).unwrap();
        assert_eq!((c.steps, c.bc_weight, c.algo.as_str()), (7, 3.0, "sac"));
        assert!(c.sim.crash_vehicle_done && c.sim.crash_object_done);
        let c = args(&["--safe-env"]).apply(LoopConfig::default()).unwrap();
        assert!(!c.sim.crash_vehicle_done && !c.sim.crash_object_done);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn run_settings_come_from_a_file_and_config_set_under_the_flags() {
        let dir = std::env::temp_dir().join(format!("rail-train-run-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("run.toml");
        std::fs::write(&file, "steps = 900\n[human]\nfree_level = 0.8\n[human.motion]\nlane_offset = 0.7\n").unwrap();
        let f = file.to_str().unwrap();
        let c = args(&[
            "--config",
            f,
            "--config-set",
            "human.motion.lane_offset=0.6",
            "--config-set",
            "sim.slow_mover_prob=0",
        ])
        .apply(LoopConfig::default())
        .unwrap();
        let d = LoopConfig::default();
        assert_eq!((c.steps, c.human.free_level, c.human.motion.lane_offset), (900, 0.8, 0.6));
        assert_eq!(c.sim.slow_mover_prob, 0.0);
        // Everything the file does not name keeps its default.
        assert_eq!(
            (c.human.motion.heading_error, c.sim.traffic_density),
            (d.human.motion.heading_error, d.sim.traffic_density)
        );
        // The dedicated flags win over the file.
        let c = args(&["--config", f, "--steps", "5"]).apply(LoopConfig::default()).unwrap();
        assert_eq!(c.steps, 5);
        let e =
            args(&["--config-set", "human.motion.lane_ofset=1"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("unknown run setting `human.motion.lane_ofset`") && e.contains("lane_offset"), "{e}");
        let e = args(&["--config-set", "steps=many"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("run setting `steps` = \"many\"") && e.contains("string"), "{e}");
        // Values the world or the human refuse are refused here, before a run directory
        // is written.
        let e = args(&["--config-set", "human.free_level=2"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("`free_level` = 2"), "{e}");
        let e = args(&["--config-set", "sim.traffic_density=-1"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("`traffic_density` = -1"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn rail_train_starts_from_rails_learner_and_the_paper_preset_is_literal() {
        // The default is the recipe of results/learning's "SAC as PVP" runs with the lane
        // command, flag for flag.
        let recipe = args(&[
            "--preset",
            "paper",
            "--algo",
            "sac",
            "--batch",
            "256",
            "--observation",
            "v2",
            "--obs-norm",
            "--set",
            "hitl.reward=false",
            "--set",
            "hitl.proxy=pvp",
            "--set",
            "hitl.human_fraction=0.5",
            "--set",
            "auto_alpha=false",
            "--set",
            "init_alpha=0.01",
            "--w-takeover",
            "0",
            "--config-set",
            "sim.lane_command=planner",
            "--config-set",
            "sim.expert_sight=50.0",
            "--lr",
            "3e-4",
        ]);
        let recipe = recipe.apply(recipe.base().unwrap()).unwrap();
        let plain = args(&[]);
        assert_eq!(plain.apply(plain.base().unwrap()).unwrap(), recipe);
        assert_eq!(LoopConfig::rail(), recipe);
        let sac =
            settings::overlay(&Sac::base_config(&recipe.learner_context(None)), &recipe.algo_settings, "sac").unwrap();
        assert!(!sac.hitl.reward && sac.hitl.proxy == crate::algo::Proxy::Pvp && !sac.auto_alpha);
        assert_eq!((sac.hitl.human_fraction, sac.init_alpha, sac.obs_dim), (Some(0.5), 0.01, 526));
        // The paper preset is the library default; other learners start from it.
        for a in
            [args(&["--preset", "paper"]), args(&["--algo", "haco"]), args(&["--algo", "haco", "--preset", "paper"])]
        {
            assert_eq!(a.base().unwrap(), LoopConfig::default());
        }
        let e = args(&["--algo", "haco", "--preset", "rail"]).base().unwrap_err().to_string();
        assert!(e.contains("--preset paper"), "{e}");
        let e = args(&["--preset", "fast"]).base().unwrap_err().to_string();
        assert!(e.contains("`fast`") && e.contains("rail or paper"), "{e}");
    }

    #[test]
    fn unknown_learners_and_settings_are_refused_by_name() {
        let e = args(&["--algo", "trpo"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("unknown algorithm `trpo`") && e.contains("known: sac, haco, ppo"), "{e}");
        let c = args(&["--algo", "haco", "--set", "hitl.proxy=pvp", "--bc-loss", "nll"])
            .apply(LoopConfig::default())
            .unwrap();
        assert_eq!((c.algo.as_str(), c.bc_loss), ("haco", crate::algo::BcLoss::Nll));
        let h = settings::overlay(&Haco::base_config(&c.learner_context(None)), &c.algo_settings, "haco").unwrap();
        assert_eq!(h.hitl.proxy, crate::algo::Proxy::Pvp, "PVP's bounded variant of HACO");
        let e = args(&["--bc-loss", "l1"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("--bc-loss `l1`"), "{e}");
        let e = args(&["--set", "hitl.proxy=soft"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("soft"), "{e}");
        let e = args(&["--set", "actor_rate=1"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("unknown sac setting `actor_rate`"), "{e}");
        let e = args(&["--set", "gamma=high"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("sac setting `gamma`") && e.contains("string"), "{e}");
        let e = args(&["--set", "gamma"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("key=value"), "{e}");
    }

    #[test]
    fn observation_v2_sizes_the_learner_and_is_recorded_in_the_run_config() {
        let c = args(&["--observation", "v2"]).apply(LoopConfig::default()).unwrap();
        assert_eq!(c.sim, rail_sim::SimConfig::haco().with_obs_v2());
        assert_eq!((c.sim.obs_dim(), c.learner_context(None).obs_dim, c.replay_config().obs_dim), (523, 523, 523));
        let sac = settings::overlay(&Sac::base_config(&c.learner_context(None)), &c.algo_settings, "sac").unwrap();
        assert_eq!(sac.obs_dim, 523);
        let v: serde_json::Value = serde_json::to_value(&c).unwrap();
        assert_eq!(v["sim"]["observation"], "v2");
        let back: LoopConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back, c);
        // The default run is v1, and an old config without the key reads as v1.
        let d = LoopConfig::default();
        assert_eq!((d.sim.observation, d.learner_context(None).obs_dim), (rail_sim::ObsVersion::V1, 95));
        assert_eq!(serde_json::to_value(&d).unwrap()["sim"]["observation"], "v1");
        let c = args(&["--observation", "v1"]).apply(c).unwrap();
        assert_eq!(c.sim, rail_sim::SimConfig::haco());
        let e = args(&["--observation", "v3"]).apply(LoopConfig::default()).unwrap_err().to_string();
        assert!(e.contains("`v3`") && e.contains("v1 or v2"), "{e}");
    }

    #[test]
    fn a_lane_command_sizes_the_learner_and_a_resumed_run_must_keep_it() {
        let c = args(&["--config-set", "sim.lane_command=planner"]).apply(LoopConfig::default()).unwrap();
        assert_eq!(c.sim.lane_command, rail_sim::LaneCommand::Planner);
        assert_eq!((c.sim.obs_dim(), c.learner_context(None).obs_dim, c.replay_config().obs_dim), (98, 98, 98));
        let v: serde_json::Value = serde_json::to_value(&c).unwrap();
        assert_eq!(v["sim"]["lane_command"], "planner");
        let back: LoopConfig = serde_json::from_value(v).unwrap();
        assert_eq!(back, c);
        // A config written before the field reads as no command.
        let mut old = serde_json::to_value(LoopConfig::rail()).unwrap();
        old["sim"].as_object_mut().unwrap().remove("lane_command");
        old["sim"].as_object_mut().unwrap().remove("expert_sight");
        let old: LoopConfig = serde_json::from_value(old).unwrap();
        assert_eq!((old.sim.lane_command, old.sim.expert_sight), (rail_sim::LaneCommand::None, None));
        // Resuming compares what the networks read, the command included, even where the
        // sizes agree (the planner and the oracle both add three entries).
        let oracle = args(&["--config-set", "sim.lane_command=expert"]).apply(c.clone()).unwrap();
        assert_eq!(oracle.sim.obs_dim(), c.sim.obs_dim());
        assert_ne!(observes(&oracle.sim), observes(&c.sim));
        // A world setting the networks do not read may change on resume.
        let denser = args(&["--config-set", "sim.traffic_density=0.2"]).apply(c.clone()).unwrap();
        assert_ne!(denser.sim, c.sim);
        assert_eq!(observes(&denser.sim), observes(&c.sim));
        assert!(describe_observation(&c.sim).contains("lane command planner"), "{}", describe_observation(&c.sim));
        let e = args(&["--config-set", "sim.lane_command=route"]).apply(LoopConfig::rail()).unwrap_err().to_string();
        assert!(e.contains("`sim.lane_command` = \"route\"") && e.contains("planner"), "{e}");
    }
}
