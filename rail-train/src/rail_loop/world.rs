//! The closed loop without learning: [`World`] and its [`World::tick`], and the
//! controller input log [`RailLog`].

use super::{make_attack, LoopConfig, LoopError};
use crate::metrics::TickRecord;
use rail_core::{Action, AuditRecord, CueInputs, Rail, StepInput, Threat};
use rail_sim::attack::AttackKind;
use rail_sim::closed_loop::ClosedLoop;
use rail_sim::human::{Operator, SimulatedHuman};
use rail_sim::{DrivingEnv, LIDAR_BEAMS};

/// One record of a [`RailLog`]: what `Rail::step` got and what `Rail::feedback` got.
const LOG_FLOATS: usize = 3 + 3 + LIDAR_BEAMS + 2 + 3 + 1;
/// Bytes per record.
pub const LOG_RECORD_BYTES: usize = 4 * LOG_FLOATS;
/// The takeover field of a record that marks an episode start (a tick's is 0 or 1).
const EPISODE_START: f32 = 2.0;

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

    fn record(&self, i: usize) -> (StepInput<LIDAR_BEAMS>, f32) {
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
        (input, f(o + 5))
    }

    /// An episode start ([`Rail::begin_episode`]): a record whose takeover field is
    /// [`EPISODE_START`].
    fn push_episode_start(&mut self) {
        let n = self.bytes.len();
        self.bytes.resize(n + LOG_RECORD_BYTES, 0);
        self.bytes[n + LOG_RECORD_BYTES - 4..].copy_from_slice(&EPISODE_START.to_le_bytes());
    }

    /// Control ticks recorded (records that are not episode starts).
    pub fn ticks(&self) -> usize {
        (0..self.len()).filter(|&i| self.record(i).1 != EPISODE_START).count()
    }

    /// Replay every record through `rail` (step then feedback for a tick,
    /// [`Rail::begin_episode`] for an episode start), reproducing the state the
    /// controller had after the last one.
    pub fn replay_into(&self, rail: &mut Rail) {
        for i in 0..self.len() {
            let (input, takeover) = self.record(i);
            if takeover == EPISODE_START {
                rail.begin_episode();
            } else {
                rail.step(&input);
                rail.feedback(takeover != 0.0);
            }
        }
    }
}

/// What one [`World::tick`] did.
pub type Tick = rail_sim::closed_loop::Tick<AuditRecord<9>>;

impl From<&Tick> for TickRecord {
    /// The record the metrics need.
    fn from(tick: &Tick) -> Self {
        let i = &tick.outcome.info;
        TickRecord {
            env_reward: tick.outcome.reward,
            accel_long: i.accel_long,
            speed: i.speed,
            irs: tick.audit.irs,
            takeover: tick.human.takeover,
            burst: tick.burst,
            crash: i.crash(),
            out_of_road: i.out_of_road,
            success: i.success,
        }
    }
}

/// The closed loop of a run ([`ClosedLoop`] over RAIL's controller and the simulated
/// human), plus the controller's input log when recording. Training ([`RailTrainer`])
/// and evaluation both drive it.
///
/// [`RailTrainer`]: super::RailTrainer
#[derive(Debug)]
pub struct World {
    /// Simulator, controller, human and attack.
    pub lp: ClosedLoop<Rail, SimulatedHuman>,
    /// Every controller input, when recording.
    pub log: Option<RailLog>,
}

impl World {
    /// The RAIL controller.
    pub fn rail(&self) -> &Rail {
        &self.lp.layer
    }

    /// The RAIL controller, mutably.
    pub fn rail_mut(&mut self) -> &mut Rail {
        &mut self.lp.layer
    }

    /// Start episode `seed`; the first observation goes into `obs`.
    pub fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.lp.begin_episode(seed, obs);
        if let Some(log) = self.log.as_mut() {
            log.push_episode_start();
        }
    }

    /// One control tick with the policy's action `a` (see [`rail_sim::closed_loop`] for
    /// the order); the next observation goes into `next_obs`.
    pub fn tick(&mut self, a: Action, next_obs: &mut [f32]) -> Tick {
        let cues = self.log.is_some().then(|| self.lp.env.cue_inputs());
        let tick = self.lp.tick(a, Some(next_obs));
        if let (Some(log), Some(cues)) = (self.log.as_mut(), cues) {
            log.push(&StepInput { cues, action: tick.proposed, human: tick.human.action }, tick.human.takeover);
        }
        tick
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
    let env = DrivingEnv::new(cfg.sim.clone())?;
    let human = if human {
        Some(Operator::new(SimulatedHuman::new(cfg.human).map_err(|e| LoopError::Human(e.to_string()))?))
    } else {
        None
    };
    Ok(World { lp: ClosedLoop::new(env, rail, human, attack), log: None })
}
