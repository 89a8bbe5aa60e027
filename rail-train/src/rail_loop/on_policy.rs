//! The on-policy baselines on the driving world: [`DrivingTask`], one copy of the run's
//! world as an [`Env`], and [`OnPolicyTrainer`], the runner of
//! [`crate::runner::on_policy`] over `n_envs` of them.
//!
//! The world is the one RAIL trains in ([`build_world`]) without the human: RAIL's
//! controller runs every tick but only observes ([`LoopConfig::layer_acts`] off), so the
//! IRS and the cues are recorded as in every other run. The reward is the run's
//! [`DualReward`] (the task reward, or the baselines' shaping), the cost the
//! simulator's safety cost (1 on a tick with a collision or off road). Episode `k` of
//! an environment starts on training scene `episode_seed mod 50` ([`train_scene`]), the
//! runner's seeds drawing scenes from the training split.
//!
//! Checkpoints are written after the update of every rollout that passes a multiple of
//! [`LoopConfig::checkpoint_every`] steps, and at the end; an on-policy run is not
//! resumed (the environments' mid-episode state is not saved), so its `loop.json` holds
//! the counters and the streams' starting positions ([`super::LoopState::fresh`]).

use super::world::{build_world, World};
use super::{parse_attack, train_scene, LoopConfig, LoopError, STREAM_ATTACK};
use crate::algo::OnPolicy;
use crate::metrics::{EpisodeAccumulator, EpisodeStats, TickRecord, TrainingCounters};
use crate::rewards::{DualReward, RewardInput};
use crate::runner::on_policy::{train_vec, OnPolicyReport, RolloutDone};
use rail_core::state::RailState;
use rail_core::{Action, Rail};
use rail_sim::{Env, StepOutcome};

/// One environment of an on-policy run (module docs).
#[derive(Debug)]
pub struct DrivingTask {
    world: World,
    reward: DualReward,
    metrics: crate::metrics::MetricsConfig,
    obs_dim: usize,
    counters: TrainingCounters,
    ep: EpisodeAccumulator,
    ep_reward: f64,
    /// Every finished episode: its statistics and its return under the run's reward.
    finished: Vec<(EpisodeStats, f64)>,
}

impl DrivingTask {
    /// A copy of `cfg`'s world around the controller `rail`, its attack seeded from
    /// `attack_seed`.
    pub fn new(cfg: &LoopConfig, rail: Rail, attack_seed: u64) -> Result<Self, LoopError> {
        let world = build_world(cfg, rail, false, parse_attack(&cfg.attack)?, attack_seed)?;
        Ok(Self {
            world,
            reward: DualReward::new(cfg.reward.clone())?,
            metrics: cfg.metrics.clone(),
            obs_dim: cfg.sim.obs_dim(),
            counters: TrainingCounters::default(),
            ep: EpisodeAccumulator::new(&cfg.metrics, 0),
            ep_reward: 0.0,
            finished: Vec::new(),
        })
    }

    /// Its counters (steps, episodes, safety violations, successes).
    pub fn counters(&self) -> TrainingCounters {
        self.counters
    }

    /// Its finished episodes, oldest first, each with its return under the run's reward.
    pub fn finished(&self) -> &[(EpisodeStats, f64)] {
        &self.finished
    }

    /// The controller's state.
    pub fn rail_state(&self) -> &RailState {
        self.world.rail().state()
    }
}

impl Env for DrivingTask {
    type Info = ();

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        let scene = train_scene(seed);
        self.world.reset(scene, obs);
        self.ep = EpisodeAccumulator::new(&self.metrics, scene);
        self.ep_reward = 0.0;
    }

    fn step(&mut self, a: &[f32], obs: &mut [f32]) -> StepOutcome<()> {
        let tick = self.world.tick(Action::new(a[0], a[1]), obs);
        let event = tick.safety_event();
        let reward = self.reward.reward(&RewardInput {
            env_reward: tick.outcome.reward,
            takeover_start: false,
            safety_event: event,
            irs: tick.audit.irs,
            alpha: tick.audit.alpha,
            action: [tick.executed.steer, tick.executed.accel],
        });
        let c = &mut self.counters;
        c.env_steps += 1;
        c.safety_violations += u64::from(event);
        c.shield_ticks += u64::from(tick.audit.alpha > 0.0);
        self.ep.push(&TickRecord::from(&tick));
        self.ep_reward += f64::from(reward);
        if tick.outcome.done() {
            let s = *self.ep.stats();
            c.episodes += 1;
            c.successes += u64::from(s.safe_success());
            self.finished.push((s, self.ep_reward));
        }
        StepOutcome {
            reward,
            cost: tick.outcome.cost,
            terminated: tick.outcome.terminated,
            truncated: tick.outcome.truncated,
            info: (),
        }
    }
}

/// The counters of all `envs` together, with `updates` learner updates.
pub fn total_counters(envs: &[DrivingTask], updates: u64) -> TrainingCounters {
    let mut t = TrainingCounters { updates, ..TrainingCounters::default() };
    for e in envs {
        let c = e.counters();
        t.env_steps += c.env_steps;
        t.episodes += c.episodes;
        t.safety_violations += c.safety_violations;
        t.shield_ticks += c.shield_ticks;
        t.successes += c.successes;
    }
    t
}

/// An on-policy learner `A` on `n_envs` copies of the run's world (module docs).
#[derive(Debug)]
pub struct OnPolicyTrainer<A: OnPolicy> {
    cfg: LoopConfig,
    /// The learner.
    pub agent: A,
    /// The environments.
    pub envs: Vec<DrivingTask>,
}

impl<A: OnPolicy> OnPolicyTrainer<A> {
    /// A fresh trainer: validates `cfg`, calibrates the OOD cue once, builds the learner
    /// and the environments; `A` must be the learner `cfg.algo` names.
    pub fn build(cfg: LoopConfig) -> Result<Self, LoopError> {
        cfg.validate()?;
        cfg.expect_learner(A::NAME)?;
        let rail = Rail::new(cfg.rail_config()?).map_err(LoopError::Core)?;
        let envs = (0..cfg.n_envs as u64)
            .map(|e| DrivingTask::new(&cfg, rail.clone(), (cfg.seed ^ STREAM_ATTACK).wrapping_add(e)))
            .collect::<Result<Vec<_>, _>>()?;
        let agent = cfg.build_learner()?;
        Ok(Self { cfg, agent, envs })
    }

    /// The validated config.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// Train for the config's `steps`; `on_rollout` sees the learner, each update's
    /// statistics and where the run stands.
    pub fn run(&mut self, on_rollout: impl FnMut(&A, &A::Stats, &RolloutDone<'_, DrivingTask>)) -> OnPolicyReport {
        train_vec(&mut self.envs, &mut self.agent, &self.cfg.on_policy_config(), on_rollout)
    }
}
