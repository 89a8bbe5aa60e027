//! The closed loop without learning: [`World`] and its [`World::tick`].

use super::{make_attack, LoopConfig, LoopError};
use crate::metrics::TickRecord;
use rail_core::{Action, AuditRecord, Rail};
use rail_sim::attack::AttackKind;
use rail_sim::closed_loop::ClosedLoop;
use rail_sim::human::{Operator, SimulatedHuman};
use rail_sim::DrivingEnv;

/// What one [`World::tick`] did.
pub type Tick = rail_sim::closed_loop::Tick<AuditRecord<9>>;

impl From<&Tick> for TickRecord {
    /// The record the metrics need.
    fn from(tick: &Tick) -> Self {
        TickRecord::of(tick, tick.audit.irs)
    }
}

impl TickRecord {
    /// The record of a tick of any safety layer, with the IRS `irs` the layer saw (0
    /// without RAIL's layer).
    pub fn of<A>(tick: &rail_sim::closed_loop::Tick<A>, irs: f32) -> Self {
        let i = &tick.outcome.info;
        TickRecord {
            env_reward: tick.outcome.reward,
            accel_long: i.accel_long,
            speed: i.speed,
            irs,
            takeover: tick.human.takeover,
            burst: tick.burst,
            crash: i.crash(),
            crash_object: i.crash_object,
            route_completion: i.route_completion,
            out_of_road: i.out_of_road,
            success: i.success,
        }
    }
}

/// The closed loop of a run ([`ClosedLoop`] over RAIL's controller and the simulated
/// human). Training ([`RailTrainer`]) and evaluation both drive it.
///
/// [`RailTrainer`]: super::RailTrainer
#[derive(Debug)]
pub struct World {
    /// Simulator, controller, human and attack.
    pub lp: ClosedLoop<Rail, SimulatedHuman>,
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
    }

    /// One control tick with the policy's action `a` (see [`rail_sim::closed_loop`] for
    /// the order); the next observation goes into `next_obs`.
    pub fn tick(&mut self, a: Action, next_obs: &mut [f32]) -> Tick {
        self.lp.tick(a, Some(next_obs))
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
    Ok(World { lp: ClosedLoop::new(env, rail, human, attack) })
}
