//! The RAIL human-in-the-loop training loop over rail-sim.
//!
//! One control tick ([`World::tick`]), in this order:
//! 1. the policy proposes `a_t` (SAC actor, stochastic in training, `tanh(mean)` in
//!    evaluation; uniform random before `learning_starts`, as Stable-Baselines3 does);
//! 2. a CAN injection attack acting *before the safety layer* replaces it by
//!    `sat(a_t + eta_t)`;
//! 3. the cue inputs come from the environment (a LiDAR spoof has already tampered the
//!    scan and the perceived objects, at the end of the previous step);
//! 4. [`rail_core::Rail::step`] fuses the cues, picks a shield and blends: `u_t`;
//! 5. the simulated human sees the state and `u_t` and may take over with `u_h`; the
//!    controller is then stepped with the human's action so its audit record carries the
//!    override (the first, human-less evaluation is a clone, dropped on a takeover, so
//!    the controller advances exactly once per tick);
//! 6. a CAN injection *at the actuator* (if so configured) biases the executed action;
//! 7. the environment steps; attacks tamper the new sensors and the observation is
//!    rewritten from them;
//! 8. [`rail_core::Rail::feedback`] gets this tick's takeover flag (the bandit's delayed
//!    success signal);
//! 9. in training, the transition `(s, u_exec, r_dual, s', terminated)` is stored with
//!    its annotations (`a`, `a~`, IRS, `c`, `i*`, arm, `alpha`, flags) and SAC updates
//!    from the risk-prioritized replay after `learning_starts`.
//!
//! The controller is not reset between episodes: its bandit keeps learning over the
//! whole run, which is the point of an online shield selector. (Its IRS EMA and pending
//! feedback therefore carry a few ticks across an episode boundary; rail-core has no
//! per-episode reset that would keep the bandit.)
//!
//! Every input the controller saw is appended to a [`RailLog`], so a checkpoint can
//! rebuild the controller's exact state (bandit parameters, temperature, generator,
//! EMA, pending ring) by replaying it: rail-core's state is deliberately not
//! serialisable, and replaying ~300 bytes per tick through a 200 ns `step` is cheap.

use crate::metrics::{EpisodeAccumulator, EpisodeStats, MetricsConfig, TickRecord, TrainingCounters};
use crate::replay::{PriorityConfig, RailAnnotation, Replay, ReplayConfig, Transition, TransitionFlags};
use crate::rewards::{DualReward, DualRewardConfig, RewardInput, RewardTerms};
use crate::rng::{rng_for, RngState, TrainRng};
use crate::sac::{Batch, ObsNorm, Sac, SacConfig};
use rail_core::{Action, AuditRecord, CueInputs, Rail, RailConfig, StepInput, Threat};
use rail_sim::human::{HumanConfig, HumanDecision, Operator, SimulatedHuman};
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, StepInfo, StepOutcome, LIDAR_BEAMS, OBS_DIM};
use rand::Rng;
use serde::{Deserialize, Serialize};

mod attacks;
pub use attacks::{make_attack, parse_attack};
pub use rail_sim::attack::{AttackKind, AttackModel, InjectionPoint};

/// Errors of building or running the loop: what, and why.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// A loop setting is out of range.
    #[error("invalid loop config: `{field}` = {value}: {why}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What is required.
        why: &'static str,
    },
    /// The simulator refused its config.
    #[error(transparent)]
    Sim(#[from] rail_sim::ConfigError),
    /// rail-core refused its config.
    #[error("rail-core config: {0:?}")]
    Core(rail_core::ConfigError),
    /// The simulated human refused its config.
    #[error("simulated human: {0}")]
    Human(String),
    /// OOD calibration failed.
    #[error("OOD calibration: {0}")]
    Calibration(#[from] rail_std::ood::CalibrationError),
    /// The SAC agent refused its config.
    #[error(transparent)]
    Sac(#[from] crate::sac::SacError),
    /// The replay buffer refused a config or a transition.
    #[error(transparent)]
    Replay(#[from] crate::replay::ReplayError),
    /// The dual reward refused its weights.
    #[error(transparent)]
    Reward(#[from] crate::rewards::RewardConfigError),
    /// The metrics refused their config.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsConfigError),
}

/// The simulator settings a run can change (the rest is [`SimConfig::haco`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SimSettings {
    /// Traffic vehicles per 10 m of lane (HACO 0.06).
    pub traffic_density: f64,
    /// Probability of an accident scene per block.
    pub accident_prob: f64,
    /// Sampled blocks after the first straight.
    pub map_blocks: usize,
    /// Ego top speed, km/h (HACO 40).
    pub ego_max_speed_kmh: f64,
    /// Episode length limit, ticks.
    pub horizon: u32,
}

impl Default for SimSettings {
    fn default() -> Self {
        let h = SimConfig::haco();
        Self {
            traffic_density: h.traffic_density,
            accident_prob: h.accident_prob,
            map_blocks: h.map_blocks,
            ego_max_speed_kmh: h.ego_max_speed_kmh,
            horizon: h.horizon,
        }
    }
}

impl SimSettings {
    /// The full simulator config.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            traffic_density: self.traffic_density,
            accident_prob: self.accident_prob,
            map_blocks: self.map_blocks,
            ego_max_speed_kmh: self.ego_max_speed_kmh,
            horizon: self.horizon,
            ..SimConfig::haco()
        }
    }
}

/// The simulated human's settings a run can change (the rest is [`HumanConfig`]'s
/// default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HumanSettings {
    /// A simulated human supervises training (evaluation decides for itself, see
    /// [`crate::eval::EvalConfig::human`]).
    pub in_training: bool,
    /// Look-ahead of its danger check, ticks.
    pub danger_horizon_steps: u32,
    /// Deviation from the expert that counts as dangerous driving.
    pub deviation_threshold: f32,
    /// Minimum length of a takeover, ticks.
    pub min_takeover_steps: u32,
}

impl Default for HumanSettings {
    fn default() -> Self {
        let h = HumanConfig::default();
        Self {
            in_training: true,
            danger_horizon_steps: h.danger_horizon_steps,
            deviation_threshold: h.deviation_threshold,
            min_takeover_steps: h.min_takeover_steps,
        }
    }
}

impl HumanSettings {
    /// The full human config.
    pub fn human_config(&self) -> HumanConfig {
        HumanConfig {
            danger_horizon_steps: self.danger_horizon_steps,
            deviation_threshold: self.deviation_threshold,
            min_takeover_steps: self.min_takeover_steps,
            ..HumanConfig::default()
        }
    }
}

/// Everything that defines a RAIL training run; saved as the run's `config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoopConfig {
    /// Master seed (network init, exploration, replay sampling, bandit, attacks).
    pub seed: u64,
    /// Environment steps to train for (training data usage).
    pub steps: u64,
    /// Steps of uniform random actions before SAC starts updating (paper: 100).
    pub learning_starts: u64,
    /// SAC batch size (paper: 1024).
    pub batch: usize,
    /// Hidden layer widths of actor and critics (paper setup: 256x256).
    pub hidden: Vec<usize>,
    /// Actor, critic and entropy learning rate (paper: 1e-4).
    pub lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Polyak coefficient of the target critics.
    pub tau: f32,
    /// Gradient updates per environment step.
    pub updates_per_step: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Risk-prioritized replay (`None`: uniform).
    pub priority: Option<PriorityConfig>,
    /// Dual-reward weights.
    pub reward: DualRewardConfig,
    /// Attack during training, by rail-sim's name (`none`, `can`, `spoof`, `mask`,
    /// `blind`, `freeze`, `combined`).
    pub attack: String,
    /// Put CAN injection at the actuator instead of before the safety layer.
    pub can_at_actuator: bool,
    /// Simulator settings.
    pub sim: SimSettings,
    /// Simulated-human settings.
    pub human: HumanSettings,
    /// Metrics settings (DR comfort bound, ASR window).
    pub metrics: MetricsConfig,
    /// Save a checkpoint at the first episode end after every this many steps (0: only
    /// at the end).
    pub checkpoint_every: u64,
    /// Scenes calibrating the OOD cue (expert driving on training scenes).
    pub ood_calibration_scenes: u64,
    /// SAC compute threads.
    pub threads: usize,
    /// Weight of the behaviour-cloning term on takeover transitions in the actor loss
    /// ([`SacConfig::bc_weight`]): how strongly the policy learns from the human's
    /// corrections directly. 0 is plain SAC on the dual reward.
    pub bc_weight: f32,
    /// Standardise the observation for actor and critics with the mean and deviation
    /// of the expert's drive on the OOD calibration scenes ([`observation_norm`]).
    pub obs_norm: bool,
}

impl Default for LoopConfig {
    /// The paper's setup: 30,000 steps, batch 1024, 256x256 networks, lr 1e-4,
    /// learning starts at 100, risk-prioritized replay.
    fn default() -> Self {
        Self {
            seed: 0,
            steps: 30_000,
            learning_starts: 100,
            batch: 1024,
            hidden: vec![256, 256],
            lr: 1e-4,
            gamma: 0.99,
            tau: 0.005,
            updates_per_step: 1,
            replay_capacity: 100_000,
            priority: Some(PriorityConfig::default()),
            reward: DualRewardConfig::default(),
            attack: "none".to_string(),
            can_at_actuator: false,
            sim: SimSettings::default(),
            human: HumanSettings::default(),
            metrics: MetricsConfig::default(),
            checkpoint_every: 5_000,
            ood_calibration_scenes: 6,
            threads: 1,
            bc_weight: 0.0,
            obs_norm: false,
        }
    }
}

fn bad(field: &'static str, value: impl std::fmt::Debug, why: &'static str) -> LoopError {
    LoopError::Config { field, value: format!("{value:?}"), why }
}

impl LoopConfig {
    /// Check every setting once (the sub-configs are checked by their owners when the
    /// loop is built).
    pub fn validate(&self) -> Result<(), LoopError> {
        if self.batch == 0 {
            return Err(bad("batch", self.batch, "must be >= 1"));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(bad("hidden", &self.hidden, "at least one layer, every width >= 1"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(bad("lr", self.lr, "must be finite and > 0"));
        }
        if self.replay_capacity < self.batch {
            return Err(bad("replay_capacity", self.replay_capacity, "must be >= batch"));
        }
        if self.ood_calibration_scenes < 2 {
            return Err(bad(
                "ood_calibration_scenes",
                self.ood_calibration_scenes,
                "need >= 2 (fit and held-out halves)",
            ));
        }
        parse_attack(&self.attack)?;
        self.reward.validate()?;
        self.metrics.validate()?;
        Ok(())
    }

    /// The SAC config this loop trains with.
    pub fn sac_config(&self) -> SacConfig {
        SacConfig {
            obs_dim: OBS_DIM,
            act_dim: 2,
            hidden: self.hidden.clone(),
            actor_lr: self.lr,
            critic_lr: self.lr,
            alpha_lr: self.lr,
            gamma: self.gamma,
            tau: self.tau,
            threads: self.threads,
            seed: self.seed,
            bc_weight: self.bc_weight,
            ..SacConfig::default()
        }
    }

    /// The replay config.
    pub fn replay_config(&self) -> ReplayConfig {
        ReplayConfig { capacity: self.replay_capacity, obs_dim: OBS_DIM, act_dim: 2, priority: self.priority.clone() }
    }
}

/// RNG streams derived from the master seed.
const STREAM_POLICY: u64 = 11;
const STREAM_REPLAY: u64 = 12;
const STREAM_ATTACK: u64 = 13;

/// The seed of training episode `e`: the training scenes in turn.
pub fn train_scene(e: u64) -> u64 {
    Scenes::train().seed(e)
}

/// The expert's calibration drive: the first `scenes` training scenes, at most 400 ticks
/// each (enough for scan variety; the fits need no whole routes). `visit(tick, obs,
/// scan)` sees every tick's observation and LiDAR scan before the expert acts. The OOD
/// calibration and the observation statistics both read this one drive.
fn expert_drive(
    sim: &SimConfig,
    scenes: u64,
    mut visit: impl FnMut(u32, &[f32], &[f32; LIDAR_BEAMS]) -> Result<(), LoopError>,
) -> Result<(), LoopError> {
    let mut env = DrivingEnv::new(sim.clone())?;
    let mut obs = vec![0.0; OBS_DIM];
    for i in 0..scenes {
        env.reset(train_scene(i), &mut obs);
        for t in 0..400u32 {
            visit(t, &obs, env.scan())?;
            let a = env.expert_action();
            if env.step_action(a, Some(&mut obs)).done() {
                break;
            }
        }
    }
    Ok(())
}

/// Fit rail-core's OOD model on clean scans of the expert's drive ([`expert_drive`]; even
/// ticks fit the covariance, odd ticks set the threshold), and return the paper-default
/// controller config with it and the bandit seeded from `seed`.
pub fn calibrated_rail_config(
    sim: &SimConfig,
    scenes: u64,
    seed: u64,
) -> Result<RailConfig<LIDAR_BEAMS, 9>, LoopError> {
    let mut cal = rail_std::ood::OodCalibration::<LIDAR_BEAMS>::new();
    let mut heldout = Vec::new();
    expert_drive(sim, scenes, |t, _, scan| {
        if t % 2 == 0 {
            cal.update(scan)?;
        } else {
            heldout.push(*scan);
        }
        Ok(())
    })?;
    let (ood, _report) = cal.finish(&heldout, &rail_std::ood::CalibrationOptions::default())?;
    let mut cfg = RailConfig::<LIDAR_BEAMS, 9> { ood, ..RailConfig::default() };
    cfg.bandit.seed = seed;
    Ok(cfg)
}

/// Smallest deviation [`observation_norm`] divides by: a column the expert's drive
/// barely moves (e.g. the lane index on a one-lane stretch) must not be blown up when the
/// agent does move it.
pub const OBS_NORM_MIN_SCALE: f32 = 0.01;

/// Mean and deviation of each observation column over the expert's drive
/// ([`expert_drive`], the OOD calibration's): fixed statistics for standardising SAC's
/// inputs, deterministic in the config alone.
pub fn observation_norm(sim: &SimConfig, scenes: u64) -> Result<ObsNorm, LoopError> {
    let mut rows = Vec::new();
    expert_drive(sim, scenes, |_, obs, _| {
        rows.extend_from_slice(obs);
        Ok(())
    })?;
    Ok(ObsNorm::fit(&rows, OBS_DIM, OBS_NORM_MIN_SCALE))
}

/// One record of a [`RailLog`]: what `Rail::step` got and what `Rail::feedback` got.
const LOG_FLOATS: usize = 3 + 3 + LIDAR_BEAMS + 2 + 3 + 1;
/// Bytes per record.
pub const LOG_RECORD_BYTES: usize = 4 * LOG_FLOATS;

/// Every controller input of a run, to rebuild the controller's state by replay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RailLog {
    bytes: Vec<u8>,
}

impl RailLog {
    /// Ticks recorded.
    pub fn len(&self) -> usize {
        self.bytes.len() / LOG_RECORD_BYTES
    }
    /// Nothing recorded.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    /// The raw records.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }
    /// A log from raw records; a trailing partial record (a torn write) is dropped.
    pub fn from_bytes(mut bytes: Vec<u8>) -> Self {
        bytes.truncate(bytes.len() / LOG_RECORD_BYTES * LOG_RECORD_BYTES);
        Self { bytes }
    }
    /// Keep the first `n` records.
    pub fn truncate(&mut self, n: usize) {
        self.bytes.truncate(n * LOG_RECORD_BYTES);
    }

    fn push(&mut self, input: &StepInput<LIDAR_BEAMS>, takeover: bool) {
        let c = &input.cues;
        let (has_t, t) = match c.threat {
            Some(t) => (1.0, t),
            None => (0.0, Threat { gap: 0.0, closing_speed: 0.0 }),
        };
        let (has_h, h) = match input.human {
            Some(h) => (1.0, h),
            None => (0.0, Action::ZERO),
        };
        let head = [c.kappa_plan, c.yaw_rate, c.speed, has_t, t.gap, t.closing_speed];
        let tail = [input.action.steer, input.action.accel, has_h, h.steer, h.accel, if takeover { 1.0 } else { 0.0 }];
        for x in head.iter().chain(c.ranges.iter()).chain(tail.iter()) {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
    }

    fn record(&self, i: usize) -> (StepInput<LIDAR_BEAMS>, bool) {
        let r = &self.bytes[i * LOG_RECORD_BYTES..(i + 1) * LOG_RECORD_BYTES];
        let f = |k: usize| f32::from_le_bytes([r[4 * k], r[4 * k + 1], r[4 * k + 2], r[4 * k + 3]]);
        let ranges: [f32; LIDAR_BEAMS] = core::array::from_fn(|b| f(6 + b));
        let o = 6 + LIDAR_BEAMS;
        let input = StepInput {
            cues: CueInputs {
                kappa_plan: f(0),
                yaw_rate: f(1),
                speed: f(2),
                threat: (f(3) != 0.0).then(|| Threat { gap: f(4), closing_speed: f(5) }),
                ranges,
            },
            action: Action::new(f(o), f(o + 1)),
            human: (f(o + 2) != 0.0).then(|| Action::new(f(o + 3), f(o + 4))),
        };
        (input, f(o + 5) != 0.0)
    }

    /// Replay every record through `rail` (step, then feedback), reproducing the state
    /// the controller had after the last one.
    pub fn replay_into(&self, rail: &mut Rail) {
        for i in 0..self.len() {
            let (input, takeover) = self.record(i);
            rail.step(&input);
            rail.feedback(takeover);
        }
    }
}

/// What one [`World::tick`] did.
#[derive(Clone, Debug)]
pub struct Tick {
    /// The policy's proposal as the safety layer received it (after a CAN injection
    /// placed before it).
    pub proposed: Action,
    /// The controller's audit record of the tick.
    pub audit: AuditRecord<9>,
    /// The human's decision.
    pub human: HumanDecision,
    /// The action the environment executed (after a CAN injection at the actuator).
    pub executed: Action,
    /// The environment's step.
    pub outcome: StepOutcome<StepInfo>,
    /// An attack burst was active.
    pub burst: bool,
}

impl Tick {
    /// A crash or an out-of-road event on this tick.
    pub fn safety_event(&self) -> bool {
        self.outcome.info.crash() || self.outcome.info.out_of_road
    }
    /// The record the metrics need.
    pub fn record(&self) -> TickRecord {
        let i = &self.outcome.info;
        TickRecord {
            env_reward: self.outcome.reward,
            accel_long: i.accel_long,
            speed: i.speed,
            irs: self.audit.irs,
            takeover: self.human.takeover,
            burst: self.burst,
            crash: i.crash(),
            out_of_road: i.out_of_road,
            success: i.success,
        }
    }
}

/// The closed loop without learning: environment, RAIL controller, optional simulated
/// human and optional attack. Training ([`RailTrainer`]) and evaluation both drive it.
#[derive(Debug)]
pub struct World {
    /// The simulator.
    pub env: DrivingEnv,
    /// The RAIL controller.
    pub rail: Rail,
    /// The human supervisor, if any.
    pub human: Option<Operator<SimulatedHuman>>,
    /// The attack, if any.
    pub attack: Option<AttackModel>,
    /// Every controller input, when recording.
    pub log: Option<RailLog>,
}

impl World {
    /// Start episode `seed`; the first observation goes into `obs`.
    pub fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.env.reset(seed, obs);
        if let Some(h) = self.human.as_mut() {
            h.reset();
        }
        if let Some(a) = self.attack.as_mut() {
            a.reset(seed);
            if a.apply_sensors(&mut self.env) {
                self.env.write_observation(obs);
            }
        }
    }

    /// One control tick with the policy's action `a` (see the module docs for the
    /// order); the next observation goes into `next_obs`.
    pub fn tick(&mut self, a: Action, next_obs: &mut [f32]) -> Tick {
        let t = self.env.steps();
        let proposed = match self.attack.as_ref() {
            Some(x) => x.tamper_action(a, InjectionPoint::BeforeSafetyLayer, t),
            None => a,
        };
        let cues = self.env.cue_inputs();
        let mut input = StepInput { cues, action: proposed, human: None };
        let mut probe = self.rail.clone();
        let mut out = probe.step(&input);
        let human = match self.human.as_mut() {
            Some(h) => h.observe(&self.env, out.executed),
            None => HumanDecision::NONE,
        };
        if human.action.is_some() {
            input.human = human.action;
            out = self.rail.step(&input);
        } else {
            self.rail = probe;
        }
        if let Some(log) = self.log.as_mut() {
            log.push(&input, human.takeover);
        }
        let executed = match self.attack.as_ref() {
            Some(x) => x.tamper_action(out.executed, InjectionPoint::AtActuator, t),
            None => out.executed,
        };
        let outcome = self.env.step_action(executed, Some(next_obs));
        let burst = match self.attack.as_mut() {
            Some(x) => {
                if x.apply_sensors(&mut self.env) {
                    self.env.write_observation(next_obs);
                }
                x.is_active(t)
            }
            None => false,
        };
        self.rail.feedback(human.takeover);
        Tick { proposed, audit: out.audit, human, executed, outcome, burst }
    }
}

/// Build a world for `cfg`: a simulator, the controller `rail`, the human if `human`,
/// the attack `attack` seeded from `attack_seed`.
pub fn build_world(
    cfg: &LoopConfig,
    rail: Rail,
    human: bool,
    attack: AttackKind,
    attack_seed: u64,
) -> Result<World, LoopError> {
    let attack = make_attack(attack, cfg.can_at_actuator, attack_seed)?;
    let env = DrivingEnv::new(cfg.sim.sim_config())?;
    let human = if human {
        Some(Operator::new(SimulatedHuman::new(cfg.human.human_config()).map_err(|e| LoopError::Human(e.to_string()))?))
    } else {
        None
    };
    Ok(World { env, rail, human, attack, log: None })
}

/// A progress report of training.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainProgress {
    /// Counters so far.
    pub counters: TrainingCounters,
    /// Environment return of the episode that just ended.
    pub episode_return: f64,
    /// Its dual-reward return.
    pub episode_dual_return: f64,
    /// Its length.
    pub episode_steps: u32,
    /// It reached the goal.
    pub episode_success: bool,
    /// Its takeover ticks.
    pub episode_takeover_ticks: u32,
    /// Its mean IRS.
    pub episode_airs: f64,
    /// Current entropy coefficient.
    pub sac_alpha: f32,
    /// Last critic loss.
    pub critic_loss: f32,
}

/// The loop's own resumable state (everything except networks, replay and controller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// Counters.
    pub counters: TrainingCounters,
    /// Exploration RNG.
    pub policy_rng: RngState,
    /// Replay-sampling RNG.
    pub replay_rng: RngState,
    /// Ticks in the controller's log.
    pub rail_ticks: u64,
}

/// The RAIL trainer: a [`World`] plus SAC, replay and the dual reward.
#[derive(Debug)]
pub struct RailTrainer {
    cfg: LoopConfig,
    /// The closed loop.
    pub world: World,
    /// The agent.
    pub sac: Sac,
    /// The replay buffer.
    pub replay: Replay,
    reward: DualReward,
    policy_rng: TrainRng,
    replay_rng: TrainRng,
    counters: TrainingCounters,
    batch: Batch,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    /// Set when an episode ended on the last step (the next step resets).
    need_reset: bool,
    ep: EpisodeAccumulator,
    ep_dual: f64,
    last_critic_loss: f32,
}

impl RailTrainer {
    /// A fresh trainer: validates `cfg`, calibrates the OOD cue, builds everything.
    pub fn new(cfg: LoopConfig) -> Result<Self, LoopError> {
        cfg.validate()?;
        let rail_cfg = calibrated_rail_config(&cfg.sim.sim_config(), cfg.ood_calibration_scenes, cfg.seed)?;
        let rail = Rail::new(rail_cfg).map_err(LoopError::Core)?;
        let mut world =
            build_world(&cfg, rail, cfg.human.in_training, parse_attack(&cfg.attack)?, cfg.seed ^ STREAM_ATTACK)?;
        world.log = Some(RailLog::default());
        let mut sac_cfg = cfg.sac_config();
        if cfg.obs_norm {
            sac_cfg.obs_norm = Some(observation_norm(&cfg.sim.sim_config(), cfg.ood_calibration_scenes)?);
        }
        let sac = Sac::new(sac_cfg)?;
        let replay = Replay::new(cfg.replay_config())?;
        let reward = DualReward::new(cfg.reward.clone())?;
        Ok(Self {
            batch: Batch::with_capacity(cfg.batch, OBS_DIM, 2),
            policy_rng: rng_for(cfg.seed, STREAM_POLICY),
            replay_rng: rng_for(cfg.seed, STREAM_REPLAY),
            counters: TrainingCounters::default(),
            obs: vec![0.0; OBS_DIM],
            next_obs: vec![0.0; OBS_DIM],
            need_reset: true,
            ep: EpisodeAccumulator::new(&cfg.metrics, 0),
            ep_dual: 0.0,
            last_critic_loss: 0.0,
            world,
            sac,
            replay,
            reward,
            cfg,
        })
    }

    /// Rebuild a trainer from saved parts: the controller is replayed from `log`.
    pub fn restore(
        cfg: LoopConfig,
        sac: Sac,
        replay: Replay,
        log: RailLog,
        state: &LoopState,
    ) -> Result<Self, LoopError> {
        let mut t = Self::new(cfg)?;
        let mut log = log;
        log.truncate(state.rail_ticks as usize);
        log.replay_into(&mut t.world.rail);
        t.world.log = Some(log);
        t.sac = sac;
        t.replay = replay;
        t.counters = state.counters;
        t.policy_rng = state.policy_rng.restore();
        t.replay_rng = state.replay_rng.restore();
        t.need_reset = true;
        Ok(t)
    }

    /// The validated config.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// Counters so far.
    pub fn counters(&self) -> TrainingCounters {
        self.counters
    }

    /// The resumable state of the loop itself (valid at an episode boundary).
    pub fn state(&self) -> LoopState {
        LoopState {
            counters: self.counters,
            policy_rng: RngState::of(&self.policy_rng),
            replay_rng: RngState::of(&self.replay_rng),
            rail_ticks: self.world.log.as_ref().map_or(0, |l| l.len() as u64),
        }
    }

    /// No episode is in progress (a checkpoint taken now resumes exactly).
    pub fn at_episode_boundary(&self) -> bool {
        self.need_reset
    }

    /// The controller's input log.
    pub fn rail_log(&self) -> Option<&RailLog> {
        self.world.log.as_ref()
    }

    /// One environment step (and its SAC updates). Returns the progress report when an
    /// episode ended on this step.
    pub fn step(&mut self) -> Result<Option<TrainProgress>, LoopError> {
        if self.need_reset {
            let seed = train_scene(self.counters.episodes);
            self.world.reset(seed, &mut self.obs);
            self.ep = EpisodeAccumulator::new(&self.cfg.metrics, seed);
            self.ep_dual = 0.0;
            self.need_reset = false;
        }
        let mut a = [0.0f32; 2];
        if self.counters.env_steps < self.cfg.learning_starts {
            a = [self.policy_rng.random_range(-1.0..=1.0), self.policy_rng.random_range(-1.0..=1.0)];
        } else {
            self.sac.act(&self.obs, false, &mut self.policy_rng, &mut a);
        }
        let tick = self.world.tick(Action::new(a[0], a[1]), &mut self.next_obs);
        let event = tick.safety_event();
        let terms = self.reward.terms(&RewardInput {
            env_reward: tick.outcome.reward,
            takeover_start: tick.human.first_step,
            safety_event: event,
            irs: tick.audit.irs,
            alpha: tick.audit.alpha,
        });
        self.store(&a, &tick, &terms)?;
        let c = &mut self.counters;
        c.env_steps += 1;
        c.safety_violations += u64::from(event);
        c.takeover_ticks += u64::from(tick.human.takeover);
        c.takeovers += u64::from(tick.human.first_step);
        c.shield_ticks += u64::from(tick.audit.alpha > 0.0);
        self.ep.push(&tick.record());
        self.ep_dual += f64::from(terms.total());
        if c.env_steps > self.cfg.learning_starts && !self.replay.is_empty() {
            for _ in 0..self.cfg.updates_per_step {
                let size = self.cfg.batch.min(self.replay.len());
                self.replay.sample(size, &mut self.batch, &mut self.replay_rng)?;
                let stats = self.sac.update(&self.batch);
                self.replay.update_priorities(&self.batch.indices, &stats.td_abs);
                self.last_critic_loss = stats.critic_loss;
                self.counters.updates += 1;
            }
        }
        core::mem::swap(&mut self.obs, &mut self.next_obs);
        if tick.outcome.done() {
            self.need_reset = true;
            self.counters.episodes += 1;
            let s: EpisodeStats = *self.ep.stats();
            self.counters.successes += u64::from(s.safe_success());
            return Ok(Some(TrainProgress {
                counters: self.counters,
                episode_return: s.env_return,
                episode_dual_return: self.ep_dual,
                episode_steps: s.steps,
                episode_success: s.safe_success(),
                episode_takeover_ticks: s.takeover_ticks,
                episode_airs: if s.steps > 0 { s.irs_sum / f64::from(s.steps) } else { 0.0 },
                sac_alpha: self.sac.alpha(),
                critic_loss: self.last_critic_loss,
            }));
        }
        Ok(None)
    }

    fn store(&mut self, policy_action: &[f32; 2], tick: &Tick, terms: &RewardTerms) -> Result<(), LoopError> {
        let au = &tick.audit;
        let shield = [au.shield_action.steer, au.shield_action.accel];
        let exec = [tick.executed.steer, tick.executed.accel];
        let flags = TransitionFlags {
            takeover: tick.human.takeover,
            takeover_start: tick.human.first_step,
            shield_active: au.alpha > 0.0,
            safety_event: tick.safety_event(),
            attack_active: tick.burst,
            input_flagged: au.flags.0
                & (rail_core::Flags::CURV_INPUT_FAULT.0
                    | rail_core::Flags::TTC_INPUT_FAULT.0
                    | rail_core::Flags::OOD_INPUT_FAULT.0
                    | rail_core::Flags::ACTION_NON_FINITE.0)
                != 0,
            truncated: tick.outcome.truncated,
        };
        self.replay.push(&Transition {
            obs: &self.obs,
            action: &exec,
            reward: terms.total(),
            cost: tick.outcome.cost,
            next_obs: &self.next_obs,
            terminated: tick.outcome.terminated,
            rail: Some(RailAnnotation {
                policy_action,
                shield_action: &shield,
                irs: au.irs,
                cues: au.cues,
                dominant_cue: au.dominant as u8,
                arm: au.arm,
                alpha: au.alpha,
                flags,
            }),
        })?;
        Ok(())
    }

    /// Train until `steps` environment steps in total (or until `stop` says so after a
    /// step), calling `on_step` after every step and `on_episode` at every episode end.
    pub fn run_until(
        &mut self,
        steps: u64,
        mut on_step: impl FnMut(&Self) -> bool,
        mut on_episode: impl FnMut(&Self, &TrainProgress),
    ) -> Result<(), LoopError> {
        while self.counters.env_steps < steps {
            if let Some(p) = self.step()? {
                on_episode(self, &p);
            }
            if !on_step(self) {
                break;
            }
        }
        Ok(())
    }
}
