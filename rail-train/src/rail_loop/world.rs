//! The closed loop without learning: [`World`] and its [`World::tick`].

use super::{make_attack, LoopConfig, LoopError};
use crate::metrics::TickRecord;
use rail_core::{Action, AuditRecord, Rail};
use rail_sim::attack::AttackKind;
use rail_sim::closed_loop::{ClosedLoop, RailProposal, SafetyLayer};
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

/// RAIL's controller as the loop's safety layer, acting or only observing.
///
/// Observing ([`LoopConfig::layer_acts`] off, for methods that have no such layer, e.g.
/// HACO): the controller still runs every tick on the same inputs (its cues and IRS are
/// recorded, its bandit and state advance), but the vehicle gets the policy's action, or
/// the human's on a takeover, and the tick's record says no shield acted (`alpha` 0, no
/// arm, `executed` the action executed).
#[derive(Clone, Debug)]
pub struct RunLayer {
    /// The controller.
    pub rail: Rail,
    /// Its shield blends into the executed action.
    pub acts: bool,
}

impl SafetyLayer for RunLayer {
    type Audit = AuditRecord<9>;
    type Proposal = (RailProposal<9>, Action);

    fn propose(&mut self, env: &rail_sim::DrivingEnv, action: Action) -> (Action, Self::Proposal) {
        let (blended, p) = SafetyLayer::propose(&mut self.rail, env, action);
        (if self.acts { blended } else { action.saturate() }, (p, action))
    }

    fn commit(&mut self, (p, action): Self::Proposal, human: Option<Action>) -> (Action, AuditRecord<9>) {
        let (executed, mut audit) = SafetyLayer::commit(&mut self.rail, p, human);
        if self.acts {
            return (executed, audit);
        }
        let executed = human.unwrap_or(action).saturate();
        audit.alpha = 0.0;
        audit.arm = None;
        audit.executed = executed;
        (executed, audit)
    }

    fn feedback(&mut self, takeover: bool) {
        SafetyLayer::feedback(&mut self.rail, takeover);
    }

    fn begin_episode(&mut self) {
        SafetyLayer::begin_episode(&mut self.rail);
    }
}

/// The closed loop of a run ([`ClosedLoop`] over RAIL's controller and the simulated
/// human). Training ([`RailTrainer`]) and evaluation both drive it.
///
/// [`RailTrainer`]: super::RailTrainer
#[derive(Debug)]
pub struct World {
    /// Simulator, controller, human and attack.
    pub lp: ClosedLoop<RunLayer, SimulatedHuman>,
}

impl World {
    /// The RAIL controller.
    pub fn rail(&self) -> &Rail {
        &self.lp.layer.rail
    }

    /// The RAIL controller, mutably.
    pub fn rail_mut(&mut self) -> &mut Rail {
        &mut self.lp.layer.rail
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
    let layer = RunLayer { rail, acts: cfg.layer_acts };
    Ok(World { lp: build_loop(cfg, layer, human, attack, attack_seed)? })
}

/// The closed loop of `cfg` around any safety `layer` (RAIL's in [`build_world`], none
/// for a method without one): the simulator, the human if `human`, the attack `attack`
/// seeded from `attack_seed`.
pub fn build_loop<L: SafetyLayer>(
    cfg: &LoopConfig,
    layer: L,
    human: bool,
    attack: AttackKind,
    attack_seed: u64,
) -> Result<ClosedLoop<L, SimulatedHuman>, LoopError> {
    let attack = make_attack(attack, cfg.can_at_actuator, attack_seed)?;
    let env = DrivingEnv::new(cfg.sim.clone())?;
    let human = if human {
        Some(Operator::new(SimulatedHuman::new(cfg.human).map_err(|e| LoopError::Human(e.to_string()))?))
    } else {
        None
    };
    Ok(ClosedLoop::new(env, layer, human, attack))
}
