//! The RAIL trainer, the human-in-the-loop runner: a [`World`] plus any off-policy
//! learner ([`OffPolicy`], SAC by default), the annotated replay and the dual reward.
//!
//! The learner's config is the algorithm's [`Algorithm::base_config`] for the run's
//! shared settings ([`LoopConfig::learner_context`]) with the run's
//! [`LoopConfig::algo_settings`] laid over it; behaviour cloning on takeover rows
//! ([`LoopConfig::bc_weight`]) is attached as an auxiliary actor loss, by the run, so a
//! resumed learner gets it again.

use super::world::{build_world, Tick, World};
use super::{parse_attack, train_scene, LoopConfig, LoopError, STREAM_ATTACK, STREAM_POLICY, STREAM_REPLAY};
use crate::algo::{Algorithm, BehaviourCloning, OffPolicy, Sac, UpdateStats};
use crate::buffer::{Batch, RailAnnotation, Replay, Transition, TransitionFlags};
use crate::metrics::{EpisodeAccumulator, EpisodeStats, TickRecord, TrainWindow, TrainingCounters, WindowReport};
use crate::rewards::{DualReward, RewardInput, RewardTerms};
use crate::rng::{rng_for, RngState, TrainRng};
use rail_core::state::RailState;
use rail_core::{Action, Rail};
use rand::Rng;
use serde::{Deserialize, Serialize};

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
    /// The learner's last update statistics by name ([`UpdateStats::scalars`]; for SAC
    /// `critic_loss`, `actor_loss`, `alpha`, ...).
    pub learner: std::collections::BTreeMap<String, f32>,
}

/// The loop's own resumable state (everything except networks, replay and controller,
/// whose [`RailState`] a checkpoint keeps beside it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// Counters.
    pub counters: TrainingCounters,
    /// Exploration RNG.
    pub policy_rng: RngState,
    /// Replay-sampling RNG.
    pub replay_rng: RngState,
    /// The diagnostics window in progress.
    #[serde(default)]
    pub window: TrainWindow,
}

impl LoopState {
    /// The state a checkpoint of a run that is not resumed stores (on-policy and offline
    /// runs): `counters`, and the run's streams at their starting positions.
    pub fn fresh(cfg: &LoopConfig, counters: TrainingCounters) -> Self {
        Self {
            counters,
            policy_rng: RngState::of(&rng_for(cfg.seed, STREAM_POLICY)),
            replay_rng: RngState::of(&rng_for(cfg.seed, STREAM_REPLAY)),
            window: TrainWindow::default(),
        }
    }
}

/// The RAIL trainer: a [`World`] plus an off-policy learner `A`, replay and the dual
/// reward.
#[derive(Debug)]
pub struct RailTrainer<A: OffPolicy = Sac> {
    cfg: LoopConfig,
    /// The closed loop.
    pub world: World,
    /// The learner.
    pub agent: A,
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
    last_stats: Vec<(&'static str, f32)>,
    window: TrainWindow,
    last_window: Option<WindowReport>,
}

impl RailTrainer {
    /// A fresh trainer with SAC ([`RailTrainer::build`] for another learner).
    pub fn new(cfg: LoopConfig) -> Result<Self, LoopError> {
        Self::build(cfg)
    }
}

impl<A: OffPolicy> RailTrainer<A> {
    /// A fresh trainer: validates `cfg`, calibrates the OOD cue, builds everything; `A`
    /// must be the learner `cfg.algo` names.
    pub fn build(cfg: LoopConfig) -> Result<Self, LoopError> {
        cfg.validate()?;
        let rail_cfg = cfg.rail_config()?;
        let rail = Rail::new(rail_cfg).map_err(LoopError::Core)?;
        let world =
            build_world(&cfg, rail, cfg.human_in_training, parse_attack(&cfg.attack)?, cfg.seed ^ STREAM_ATTACK)?;
        cfg.expect_learner(A::NAME)?;
        let mut agent: A = cfg.build_learner()?;
        attach_run_losses(&cfg, &mut agent)?;
        let replay = Replay::new(cfg.replay_config())?;
        let reward = DualReward::new(cfg.reward.clone())?;
        Ok(Self {
            batch: Batch::with_capacity(cfg.batch, cfg.sim.obs_dim(), 2),
            policy_rng: rng_for(cfg.seed, STREAM_POLICY),
            replay_rng: rng_for(cfg.seed, STREAM_REPLAY),
            counters: TrainingCounters::default(),
            obs: vec![0.0; cfg.sim.obs_dim()],
            next_obs: vec![0.0; cfg.sim.obs_dim()],
            need_reset: true,
            ep: EpisodeAccumulator::new(&cfg.metrics, 0),
            ep_dual: 0.0,
            last_stats: Vec::new(),
            window: TrainWindow::default(),
            last_window: None,
            world,
            agent,
            replay,
            reward,
            cfg,
        })
    }

    /// Rebuild a trainer from saved parts: the controller built for `cfg` takes back
    /// `rail` ([`Rail::restore_state`], which refuses a state this configuration could
    /// not produce); the run's auxiliary actor losses are attached to `agent` again.
    pub fn restore(
        cfg: LoopConfig,
        agent: A,
        replay: Replay,
        rail: RailState,
        state: &LoopState,
    ) -> Result<Self, LoopError> {
        let mut t = Self::build(cfg)?;
        t.world.rail_mut().restore_state(rail).map_err(LoopError::RailState)?;
        let mut agent = agent;
        attach_run_losses(&t.cfg, &mut agent)?;
        t.agent = agent;
        t.replay = replay;
        t.counters = state.counters;
        t.policy_rng = state.policy_rng.restore();
        t.replay_rng = state.replay_rng.restore();
        t.window = state.window.clone();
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
            window: self.window.clone(),
        }
    }

    /// The diagnostics window that closed on the last step, if one did.
    pub fn closed_window(&self) -> Option<&WindowReport> {
        self.last_window.as_ref()
    }

    /// No episode is in progress (a checkpoint taken now resumes exactly).
    pub fn at_episode_boundary(&self) -> bool {
        self.need_reset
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
        self.last_window = None;
        let mut a = [0.0f32; 2];
        let mut policy_stats = None;
        if self.counters.env_steps < self.cfg.learning_starts {
            a = [self.policy_rng.random_range(-1.0..=1.0), self.policy_rng.random_range(-1.0..=1.0)];
        } else {
            let (mut mean, mut std) = ([0.0f32; 2], [0.0f32; 2]);
            if self.agent.act_with_stats(&self.obs, &mut self.policy_rng, &mut a, &mut mean, &mut std) {
                let e = self.world.lp.env.expert_action();
                policy_stats = Some((std, [(mean[0] - e.steer).abs(), (mean[1] - e.accel).abs()]));
            }
        }
        let tick = self.world.tick(Action::new(a[0], a[1]), &mut self.next_obs);
        let event = tick.safety_event();
        let terms = self.reward.terms(&RewardInput {
            env_reward: tick.outcome.reward,
            takeover_start: tick.human.first_step,
            safety_event: event,
            irs: tick.audit.irs,
            alpha: tick.audit.alpha,
            action: [tick.executed.steer, tick.executed.accel],
        });
        self.store(&a, &tick, &terms)?;
        let c = &mut self.counters;
        c.env_steps += 1;
        c.safety_violations += u64::from(event);
        c.takeover_ticks += u64::from(tick.human.takeover);
        c.takeovers += u64::from(tick.human.first_step);
        c.shield_ticks += u64::from(tick.audit.alpha > 0.0);
        self.ep.push(&TickRecord::from(&tick));
        let disturbance = self.cfg.metrics.disturbs(tick.outcome.info.accel_long);
        self.window.push_tick(
            tick.human.takeover,
            tick.human.first_step,
            tick.human.reason,
            event,
            disturbance,
            policy_stats,
        );
        self.ep_dual += f64::from(terms.total());
        let due = c.env_steps.is_multiple_of(self.cfg.train_every);
        if due && c.env_steps > self.cfg.learning_starts && !self.replay.is_empty() {
            for _ in 0..self.cfg.updates_per_step {
                let size = self.cfg.batch.min(self.replay.len());
                let balanced = self.agent.human_fraction();
                match balanced {
                    Some(f) => {
                        let max_human = (f * size as f32).round() as usize;
                        self.replay.sample_balanced(size, max_human, &mut self.batch, &mut self.replay_rng)?
                    }
                    None => self.replay.sample(size, &mut self.batch, &mut self.replay_rng)?,
                }
                let stats = self.agent.update(&self.batch);
                if balanced.is_none() || self.replay.config().balanced_priority {
                    self.replay.update_priorities(&self.batch.indices, stats.td_abs());
                }
                self.last_stats = stats.scalars();
                self.counters.updates += 1;
            }
        }
        core::mem::swap(&mut self.obs, &mut self.next_obs);
        let done = tick.outcome.done();
        if done {
            self.window.push_episode(self.ep.stats());
        }
        if self.window.steps >= self.cfg.window_steps {
            let stat = |k: &str| self.last_stats.iter().find(|(n, _)| *n == k).map_or(0.0, |p| p.1);
            (self.window.alpha, self.window.entropy) = (stat("alpha"), stat("entropy"));
            self.last_window = Some(self.window.report(self.counters.env_steps));
            self.window = TrainWindow::default();
        }
        if done {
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
                learner: self.last_stats.iter().map(|&(k, v)| (k.to_string(), v)).collect(),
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
            input_flagged: au.flags.bits()
                & (rail_core::Flags::CURV_INPUT_FAULT.bits()
                    | rail_core::Flags::TTC_INPUT_FAULT.bits()
                    | rail_core::Flags::OOD_INPUT_FAULT.bits()
                    | rail_core::Flags::ACTION_NON_FINITE.bits())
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
                takeover_cost: tick.human.cost,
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

/// Attach the auxiliary actor losses the run configures (behaviour cloning on takeover
/// rows when `bc_weight > 0`).
fn attach_run_losses<A: Algorithm>(cfg: &LoopConfig, agent: &mut A) -> Result<(), LoopError> {
    let bc = BehaviourCloning::new(cfg.bc_weight).map_err(|_| LoopError::Config {
        field: "bc_weight",
        value: cfg.bc_weight.to_string(),
        why: "must be finite and >= 0",
    })?;
    if bc.weight() > 0.0 {
        agent.add_actor_loss(Box::new(bc.with_loss(cfg.bc_loss))).map_err(LoopError::Algo)?;
    }
    Ok(())
}
