//! The RAIL human-in-the-loop training loop over rail-sim.
//!
//! One control tick is rail-sim's closed loop ([`rail_sim::closed_loop`], whose docs give
//! the order: policy, CAN injection before the layer, [`rail_core::Rail`], human, CAN
//! injection at the actuator, simulator, sensor tampering, bandit feedback), driven by
//! [`World::tick`]. The policy is the SAC actor (stochastic in training, `tanh(mean)` in
//! evaluation; uniform random before `learning_starts`, as Stable-Baselines3 does). In
//! training, the transition `(s, u_exec, r_dual, s', terminated)` is stored with its
//! annotations (`a`, `a~`, IRS, `c`, `i*`, arm, `alpha`, flags) and SAC updates from the
//! risk-prioritized replay after `learning_starts` (SAC by default, any
//! [`crate::algo::OffPolicy`] learner through [`RailTrainer`]'s type parameter).
//!
//! One controller serves the whole run and every episode begins with
//! [`rail_core::Rail::begin_episode`] (the closed loop's one episode-start policy): the
//! bandit keeps learning over the whole run, which is the point of an online shield
//! selector, while the IRS EMA, the authority and the pending feedback start afresh.
//!
//! A checkpoint keeps the controller's whole state ([`rail_core::state::RailState`]:
//! bandit parameters, temperature, generator, tick, EMA, authority, pending ring) as
//! data, and a resumed run or an evaluation puts it back with
//! [`rail_core::Rail::restore_state`] into a controller built from the run's config.

use crate::algo::settings::Overrides;
use crate::algo::LearnerContext;
use crate::buffer::{PriorityConfig, ReplayConfig};
use crate::metrics::MetricsConfig;
use crate::policy::ObsNorm;
use crate::rewards::DualRewardConfig;
use rail_core::RailConfig;
use rail_sim::human::HumanConfig;
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, LIDAR_BEAMS};
use serde::{Deserialize, Serialize};

mod attacks;
mod expert_data;
mod on_policy;
mod trainer;
mod world;
pub use attacks::{make_attack, parse_attack};
pub use expert_data::{record_expert, RecordStats};
pub use on_policy::{total_counters, DrivingTask, OnPolicyTrainer};
pub use rail_sim::attack::{AttackKind, AttackModel, InjectionPoint};
pub use trainer::{LoopState, RailTrainer, TrainProgress};
pub use world::{build_loop, build_world, RunLayer, Tick, World};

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
    /// The controller refused a saved state (it does not fit the run's config).
    #[error("saved controller state: {0}")]
    RailState(rail_core::state::StateError),
    /// The simulated human refused its config.
    #[error("simulated human: {0}")]
    Human(String),
    /// OOD calibration failed.
    #[error("OOD calibration: {0}")]
    Calibration(#[from] rail_std::ood::CalibrationError),
    /// The SAC agent refused its config.
    #[error(transparent)]
    Sac(#[from] crate::algo::SacError),
    /// The learner refused its settings (or is not the one the run names).
    #[error("learner: {0}")]
    Algo(crate::algo::AlgoError),
    /// The replay buffer refused a config or a transition.
    #[error(transparent)]
    Replay(#[from] crate::buffer::ReplayError),
    /// The dual reward refused its weights.
    #[error(transparent)]
    Reward(#[from] crate::rewards::RewardConfigError),
    /// The metrics refused their config.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsConfigError),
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
    /// Off-policy updates happen on every this many environment steps (SB3's
    /// `train_freq`; 1: every step): with `updates_per_step` it sets the update-to-data
    /// ratio, `updates_per_step / train_every`.
    pub train_every: u64,
    /// On-policy learners: steps of each environment per rollout (SB3's `n_steps`).
    pub rollout_steps: usize,
    /// On-policy learners: environments stepped together, in parallel (SB3's `n_envs`).
    pub n_envs: usize,
    /// On-policy learners: running standardisation of observations and rewards (SB3's
    /// `VecNormalize`; [`crate::runner::vec_normalize`]); `None`: off.
    pub vec_normalize: Option<crate::runner::vec_normalize::VecNormalizeConfig>,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Risk-prioritized replay (`None`: uniform).
    pub priority: Option<PriorityConfig>,
    /// When the learner samples balanced batches (its `human_fraction`): draw each part
    /// by the risk priorities within its group instead of uniformly
    /// ([`crate::buffer::ReplayConfig::balanced_priority`]). Needs `priority`.
    pub balanced_priority: bool,
    /// Steps each replayed row sums its reward and cost over before it bootstraps
    /// ([`crate::buffer::NStep`], discounted by [`LoopConfig::gamma`]); 1: one-step TD.
    pub n_step: usize,
    /// Dual-reward weights.
    pub reward: DualRewardConfig,
    /// Attack during training, by rail-sim's name (`none`, `can`, `spoof`, `mask`,
    /// `blind`, `freeze`, `combined`).
    pub attack: String,
    /// Put CAN injection at the actuator instead of before the safety layer.
    pub can_at_actuator: bool,
    /// The simulator (default [`SimConfig::haco`]; a partial object fills its missing
    /// keys from [`SimConfig::default`], so write it in full).
    pub sim: SimConfig,
    /// The simulated human's parameters.
    pub human: HumanConfig,
    /// A simulated human supervises training (evaluation decides for itself, see
    /// [`crate::eval::EvalConfig::human`]).
    pub human_in_training: bool,
    /// Metrics settings (DR comfort bound, ASR window).
    pub metrics: MetricsConfig,
    /// Steps per window of the per-window training diagnostics
    /// ([`crate::metrics::WindowReport`], `windows.jsonl`).
    pub window_steps: u64,
    /// Save a checkpoint at the first episode end after every this many steps (0: only
    /// at the end).
    pub checkpoint_every: u64,
    /// Scenes calibrating the OOD cue (expert driving on training scenes).
    pub ood_calibration_scenes: u64,
    /// SAC compute threads.
    pub threads: usize,
    /// Weight of the behaviour-cloning term on takeover transitions in the actor loss
    /// ([`crate::algo::BehaviourCloning`], attached to the learner by the trainer): how
    /// strongly the policy learns from the human's corrections directly. 0 is the plain
    /// learner on the dual reward.
    pub bc_weight: f32,
    /// The behaviour-cloning loss: squared error of the mean action, or the
    /// likelihood of the human's action, which also trains the log-std
    /// ([`crate::algo::BcLoss`]).
    pub bc_loss: crate::algo::BcLoss,
    /// Standardise the observation for actor and critics with the mean and deviation
    /// of the expert's drive on the OOD calibration scenes ([`observation_norm`]).
    pub obs_norm: bool,
    /// RAIL's safety layer: rail-core's controller config in its serde form (weights,
    /// authority map, cues, bandit; `layer.weights = [0.5, 0.0, 0.5]` drops the TTC cue).
    /// Its OOD model is not part of it: that is calibrated on the expert's drive
    /// ([`calibrated_layer`]), and its bandit seed is the run's.
    pub layer: RailConfig<LIDAR_BEAMS, 9>,
    /// RAIL's layer acts on the vehicle in training (its shield blends into the executed
    /// action). Off for methods without such a layer (HACO and the other baselines): the
    /// controller then only observes ([`RunLayer`]). Evaluation decides for
    /// itself ([`crate::eval::EvalConfig::layer`]).
    pub layer_acts: bool,
    /// The method, by its [`crate::algo::METHODS`] name (which names its learner).
    pub algo: String,
    /// Overrides of the learner's config (dotted keys, see [`crate::algo::settings`]),
    /// laid over what the shared settings above give.
    pub algo_settings: Overrides,
    /// Offline learners: the recorded dataset they learn from (`rail dataset record`);
    /// their `steps` count gradient updates, no environment step is taken.
    pub dataset: Option<String>,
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
            train_every: 1,
            rollout_steps: 2048,
            n_envs: 1,
            vec_normalize: None,
            replay_capacity: 100_000,
            priority: Some(PriorityConfig::default()),
            balanced_priority: false,
            n_step: 1,
            reward: DualRewardConfig::default(),
            attack: "none".to_string(),
            can_at_actuator: false,
            sim: SimConfig::haco(),
            human: HumanConfig::default(),
            human_in_training: true,
            metrics: MetricsConfig::default(),
            window_steps: 1_000,
            checkpoint_every: 5_000,
            ood_calibration_scenes: 6,
            threads: 1,
            bc_weight: 0.0,
            bc_loss: crate::algo::BcLoss::Mse,
            obs_norm: false,
            layer: RailConfig::default(),
            layer_acts: true,
            algo: <crate::algo::Sac as crate::algo::Algorithm>::NAME.to_string(),
            algo_settings: Overrides::new(),
            dataset: None,
        }
    }
}

impl LoopConfig {
    /// The run's controller config: [`LoopConfig::layer`] with the OOD model calibrated
    /// on `ood_calibration_scenes` expert drives and the bandit seeded from `seed`.
    pub fn rail_config(&self) -> Result<RailConfig<LIDAR_BEAMS, 9>, LoopError> {
        calibrated_layer(&self.layer, &self.sim, self.ood_calibration_scenes, self.seed)
    }

    /// RAIL's learner as `rail train` runs it by default: the best configuration of the
    /// named switches measured on the learning target (results/learning, "SAC as PVP"):
    /// SAC with PVP's bounded proxy values on takeover rows and no environment reward in
    /// the critics, half of each batch from the human's rows, a fixed entropy coefficient
    /// of 0.01, observation v2 standardised with the expert drive's statistics, no
    /// takeover penalty in the reward, batch 256, learning rate 3e-4; and a lane command in the observation
    /// (rail-sim's [`rail_sim::LaneCommand::Planner`]: which way a lane planner that sees
    /// what the LiDAR can would change lanes) with the expert, and so the simulated
    /// human, seeing as far as the LiDAR, so that the command is the human's own lane
    /// choice. Everything else is the paper's setup ([`LoopConfig::default`]).
    pub fn rail() -> Self {
        let mut algo_settings = Overrides::new();
        for (k, v) in [
            ("hitl.reward", serde_json::Value::Bool(false)),
            ("hitl.proxy", serde_json::Value::from("pvp")),
            ("hitl.human_fraction", serde_json::Value::from(0.5)),
            ("auto_alpha", serde_json::Value::Bool(false)),
            ("init_alpha", serde_json::Value::from(0.01)),
        ] {
            algo_settings.insert(k.to_string(), v);
        }
        let d = Self::default();
        let v2 = d.sim.clone().with_obs_v2();
        let sim = rail_sim::SimConfig {
            lane_command: rail_sim::LaneCommand::Planner,
            expert_sight: Some(v2.lidar_range_m()),
            ..v2
        };
        Self {
            batch: 256,
            lr: 3e-4,
            sim,
            obs_norm: true,
            reward: DualRewardConfig { takeover: 0.0, ..d.reward.clone() },
            algo_settings,
            ..d
        }
    }
}

/// The episodic cost limit of the safe-RL baselines: at most one episode in five ends in
/// a collision or off road (a violation ends the episode in this world, so an episode's
/// cost is 0 or 1).
pub const BASELINE_EPISODE_COST_LIMIT: f32 = 0.2;

impl LoopConfig {
    /// What the RL and safe-RL baseline `method` (`ppo`, `sac-rs`, `ppo-rs`, `sac-lag`,
    /// `ppo-lag`, `cpo`) starts from: RAIL's world and observation ([`LoopConfig::rail`]: v2 with
    /// the lane command, the expert-drive standardisation for SAC) without the human and
    /// with RAIL's layer only observing, the task reward (with
    /// [`DualRewardConfig::shaped`] for the `-rs` methods), the environment's safety cost
    /// (1 on a tick with a collision or off road) for the `-lag` methods, and a budget that
    /// fits 20 minutes of this 2-core machine (the paper trains them for 1M steps):
    ///
    /// - SAC (256x256, batch 256): 200,000 steps, one update every 4 steps for SAC-RS
    ///   (50,000 updates, update-to-data 1/4) and every 6 for SAC-Lag, whose two cost
    ///   critics make an update about 1.5x SAC's (33,333 updates);
    /// - PPO (SB3's defaults, 64x64 tanh networks, 10 epochs, minibatch 256 instead of 64
    ///   for throughput) and CPO (OmniSafe's, the same networks): the paper's 1,000,000
    ///   steps, 8 environments of 1,024-step rollouts, `VecNormalize` on observations and
    ///   rewards.
    ///
    /// SAC-Lag's limit is on the cost critic, `E[Q_c] <= d / (horizon (1 - gamma))` for the
    /// episodic limit `d` ([`crate::algo::SacLagrange::for_episode_limit`]); PPO-Lag's on
    /// the mean episode cost, with Stooke et al.'s PID multiplier (`kp` 0.5, `ki` 0.035),
    /// and CPO's on the mean episode cost. All three use `d` =
    /// [`BASELINE_EPISODE_COST_LIMIT`]. `bc` learns from a dataset of the expert driving
    /// this world (`rail dataset record`) for 20,000 updates of batch 256.
    pub fn baseline(method: &str) -> Result<Self, LoopError> {
        let m = crate::algo::method(method).map_err(|e| LoopError::Algo(e.into()))?;
        let rail = Self::rail();
        let mut c = Self {
            algo: m.name.to_string(),
            algo_settings: Overrides::new(),
            human_in_training: false,
            layer_acts: false,
            reward: DualRewardConfig::env_only(),
            ..rail
        };
        use crate::algo::Algorithm as _;
        let (sac, ppo, cpo) = (crate::algo::Sac::NAME, crate::algo::Ppo::NAME, crate::algo::Cpo::NAME);
        let bc = crate::algo::Bc::NAME;
        let set = |c: &mut Self, k: &str, v: serde_json::Value| c.algo_settings.insert(k.to_string(), v);
        match (m.learner, m.name) {
            (l, name) if l == sac && matches!(name, "sac-rs" | "sac-lag") => {
                c.steps = 200_000;
                // SAC-Lag's twin cost critics make its update about 1.5x SAC's.
                c.train_every = if name == "sac-lag" { 6 } else { 4 };
                c.checkpoint_every = 20_000;
                if name == "sac-lag" {
                    let lag = crate::algo::SacLagrange::for_episode_limit(
                        BASELINE_EPISODE_COST_LIMIT,
                        c.sim.horizon,
                        c.gamma,
                    );
                    set(&mut c, "hitl.cost_critic", serde_json::Value::from("environment"));
                    set(&mut c, "lagrangian", serde_json::to_value(lag).expect("a plain struct"));
                }
            }
            (l, name) if l == ppo || l == cpo => {
                c.steps = 1_000_000;
                c.hidden = vec![64, 64];
                c.obs_norm = false;
                c.n_envs = 8;
                c.rollout_steps = 1024;
                c.checkpoint_every = 100_000;
                c.vec_normalize =
                    Some(crate::runner::vec_normalize::VecNormalizeConfig { gamma: c.gamma, ..Default::default() });
                if l == ppo {
                    set(&mut c, "batch_size", serde_json::Value::from(256));
                } else {
                    set(&mut c, "cost_limit", serde_json::Value::from(BASELINE_EPISODE_COST_LIMIT));
                }
                if name == "ppo-lag" {
                    let lag = crate::algo::ppo::LagrangeConfig {
                        cost_limit: BASELINE_EPISODE_COST_LIMIT,
                        kp: 0.5,
                        ..Default::default()
                    };
                    set(&mut c, "lagrangian", serde_json::to_value(lag).expect("a plain struct"));
                }
            }
            (l, _) if l == bc => {
                // Gradient updates on the recorded dataset (the paper's offline budget is
                // its 49K steps of data).
                c.steps = 20_000;
            }
            _ => {
                return Err(LoopError::Algo(
                    format!("`{method}` is not a baseline; its run starts from --preset rail or paper").into(),
                ))
            }
        }
        if m.name.ends_with("-rs") {
            c.reward = DualRewardConfig::shaped();
        }
        Ok(c)
    }

    /// The method's learner ([`crate::algo::MethodName::learner`]).
    pub fn learner(&self) -> Result<&'static str, LoopError> {
        crate::algo::method(&self.algo).map(|m| m.learner).map_err(|e| LoopError::Algo(e.into()))
    }

    /// A fresh learner `A` for this run: its base config for the run's shared settings
    /// (with the expert drive's observation standardisation when
    /// [`LoopConfig::obs_norm`]) under the run's [`LoopConfig::algo_settings`].
    pub fn build_learner<A: crate::algo::Algorithm>(&self) -> Result<A, LoopError> {
        let norm = if self.obs_norm { Some(observation_norm(&self.sim, self.ood_calibration_scenes)?) } else { None };
        let algo_cfg =
            crate::algo::settings::overlay(&A::base_config(&self.learner_context(norm)), &self.algo_settings, A::NAME)
                .map_err(|e| LoopError::Algo(e.into()))?;
        A::build(algo_cfg).map_err(LoopError::Algo)
    }

    /// Refuse a trainer of the learner `name` for a run whose method has another.
    pub fn expect_learner(&self, name: &str) -> Result<(), LoopError> {
        let learner = self.learner()?;
        if learner != name {
            return Err(LoopError::Algo(
                format!("the run asks for `{}` (learner `{learner}`), this trainer is `{name}`", self.algo).into(),
            ));
        }
        Ok(())
    }

    /// The on-policy runner's settings for this run.
    pub fn on_policy_config(&self) -> crate::runner::on_policy::OnPolicyConfig {
        crate::runner::on_policy::OnPolicyConfig {
            total_steps: self.steps,
            rollout_steps: self.rollout_steps,
            n_envs: self.n_envs,
            seed: self.seed,
            normalize: self.vec_normalize.clone(),
        }
    }
}

fn bad(field: &'static str, value: impl std::fmt::Debug, why: &'static str) -> LoopError {
    LoopError::Config { field, value: format!("{value:?}"), why }
}

impl LoopConfig {
    /// Check every setting once, the world's and the human's through their own checks.
    pub fn validate(&self) -> Result<(), LoopError> {
        self.sim.validate()?;
        self.human.validate().map_err(|e| LoopError::Human(e.to_string()))?;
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
        // `n_step` (0 and beyond the replay's bound too) is checked by the replay config.
        self.replay_config().validate()?;
        if self.window_steps == 0 {
            return Err(bad("window_steps", self.window_steps, "must be >= 1"));
        }
        if self.train_every == 0 {
            return Err(bad("train_every", self.train_every, "must be >= 1"));
        }
        if self.rollout_steps == 0 || self.n_envs == 0 {
            return Err(bad("rollout_steps/n_envs", (self.rollout_steps, self.n_envs), "must be >= 1"));
        }
        if let Some(v) = &self.vec_normalize {
            v.validate().map_err(|e| LoopError::Algo(e.into()))?;
        }
        if self.ood_calibration_scenes < 2 {
            return Err(bad(
                "ood_calibration_scenes",
                self.ood_calibration_scenes,
                "need >= 2 (fit and held-out halves)",
            ));
        }
        crate::algo::check_name(&self.algo).map_err(|e| LoopError::Algo(e.into()))?;
        parse_attack(&self.attack)?;
        self.reward.validate()?;
        self.metrics.validate()?;
        // The controller's own check, for the shield set and ring the loop runs it with.
        use rail_core::ShieldSet as _;
        let shields = rail_core::StandardShields::default().len();
        self.layer.validate(shields, rail_core::state::DEFAULT_RING).map_err(LoopError::Core)?;
        Ok(())
    }

    /// The shared settings the learner's config starts from, with the observation
    /// standardisation `obs_norm` (fitted by the caller when [`LoopConfig::obs_norm`]).
    pub fn learner_context(&self, obs_norm: Option<ObsNorm>) -> LearnerContext {
        LearnerContext {
            obs_dim: self.sim.obs_dim(),
            act_dim: 2,
            hidden: self.hidden.clone(),
            lr: self.lr,
            gamma: self.gamma,
            tau: self.tau,
            threads: self.threads,
            seed: self.seed,
            obs_norm,
        }
    }

    /// The replay config.
    pub fn replay_config(&self) -> ReplayConfig {
        ReplayConfig {
            capacity: self.replay_capacity,
            obs_dim: self.sim.obs_dim(),
            act_dim: 2,
            priority: self.priority.clone(),
            balanced_priority: self.balanced_priority,
            n_step: (self.n_step != 1).then_some(crate::buffer::NStep { steps: self.n_step, gamma: self.gamma }),
        }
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
    let mut obs = vec![0.0; sim.obs_dim()];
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

/// Fit rail-core's OOD model on clean scans of the expert's drive (`expert_drive`; even
/// ticks fit the covariance, odd ticks set the threshold), and return the paper-default
/// controller config with it and the bandit seeded from `seed`.
pub fn calibrated_rail_config(
    sim: &SimConfig,
    scenes: u64,
    seed: u64,
) -> Result<RailConfig<LIDAR_BEAMS, 9>, LoopError> {
    calibrated_layer(&RailConfig::default(), sim, scenes, seed)
}

/// [`calibrated_rail_config`] around the controller config `layer` (its OOD model
/// replaced by the calibrated one, its bandit seeded from `seed`).
pub fn calibrated_layer(
    layer: &RailConfig<LIDAR_BEAMS, 9>,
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
    let mut cfg = RailConfig::<LIDAR_BEAMS, 9> { ood, ..layer.clone() };
    cfg.bandit.seed = seed;
    Ok(cfg)
}

/// Smallest deviation [`observation_norm`] divides by: a column the expert's drive
/// barely moves (e.g. the lane index on a one-lane stretch) must not be blown up when the
/// agent does move it.
pub const OBS_NORM_MIN_SCALE: f32 = 0.01;

/// Mean and deviation of each observation column over the expert's drive
/// (`expert_drive`, the OOD calibration's): fixed statistics for standardising SAC's
/// inputs, deterministic in the config alone.
pub fn observation_norm(sim: &SimConfig, scenes: u64) -> Result<ObsNorm, LoopError> {
    let mut rows = Vec::new();
    expert_drive(sim, scenes, |_, obs, _| {
        rows.extend_from_slice(obs);
        Ok(())
    })?;
    Ok(ObsNorm::fit(&rows, sim.obs_dim(), OBS_NORM_MIN_SCALE))
}
