//! The closed loop: one control tick of policy, attack, safety layer, human and
//! simulator, the one implementation training, evaluation, the attack matrix and the
//! examples run.
//!
//! One [`ClosedLoop::tick`], in this order:
//! 1. the policy's action `a` (the caller's) is tampered by a CAN injection placed
//!    *before the safety layer*: `a' = sat(a + eta)` during a burst;
//! 2. the safety layer proposes what it would execute for `a'` from this tick's cue
//!    inputs (a LiDAR attack has already tampered the sensors at the end of the previous
//!    step): `u` ([`SafetyLayer::propose`]);
//! 3. the human sees the state and `u` and may take over with `u_h`;
//! 4. the layer commits the tick with the human's decision ([`SafetyLayer::commit`]):
//!    RAIL's controller advances exactly once per tick, and its audit record carries the
//!    override;
//! 5. a CAN injection *at the actuator* biases the executed action;
//! 6. the simulator steps; the attack tampers the new sensors and the observation is
//!    rewritten from them;
//! 7. the layer gets this tick's takeover flag ([`SafetyLayer::feedback`], RAIL's delayed
//!    bandit reward).
//!
//! # Episode starts
//!
//! A safety layer is built once per run (a training run, an evaluation setting, a row
//! of the attack matrix) and kept across its episodes: RAIL's bandit is an online shield
//! selector and keeps learning over the whole run. [`ClosedLoop::begin_episode`] calls
//! [`SafetyLayer::begin_episode`] at every episode start, which for RAIL's controller is
//! [`Rail::begin_episode`]: the episode's transients (smoothed IRS, authority, takeover
//! latch) are cleared and the decisions still waiting for feedback are dropped unscored
//! (their horizon reaches into an episode that has ended); the bandit's parameters,
//! temperature and generator are kept. Every caller of the loop gets this one policy.

use crate::attack::{AttackModel, InjectionPoint};
use crate::driving::{DrivingEnv, StepInfo};
use crate::env::{Env, StepOutcome};
use crate::human::{HumanDecision, HumanInput, Operator};
use crate::lidar::LIDAR_BEAMS;
use rail_core::{Action, AuditRecord, CueInputs, Proposal, Rail, ShieldSet, StepInput};

/// A safety layer between the (possibly attacked) proposal and the human: RAIL's
/// controller ([`rail_core::Rail`] implements it), [`NoLayer`], or any filter (a closure
/// `FnMut(&DrivingEnv, Action) -> Action` is one).
///
/// A tick is two-phase so the human can see what would execute before deciding, while
/// the layer advances exactly once: [`propose`](Self::propose), then
/// [`commit`](Self::commit) with the human's action, then
/// [`feedback`](Self::feedback).
pub trait SafetyLayer {
    /// What the layer records about one tick (RAIL: its audit record).
    type Audit: Clone + core::fmt::Debug;
    /// A tick in progress, between `propose` and `commit`.
    type Proposal;

    /// The action the layer would execute for `action` in the state of `env` (whose
    /// sensors and cue inputs carry this tick's tampering) if no human intervenes.
    fn propose(&mut self, env: &DrivingEnv, action: Action) -> (Action, Self::Proposal);
    /// Finish the tick of `proposal` with the human's action (`Some` on a takeover):
    /// the executed action and the tick's record.
    fn commit(&mut self, proposal: Self::Proposal, human: Option<Action>) -> (Action, Self::Audit);
    /// After the tick, with its takeover flag.
    fn feedback(&mut self, _takeover: bool) {}
    /// A new episode starts (see the module docs for what a layer keeps).
    fn begin_episode(&mut self) {}
}

/// No safety layer: the proposal is executed (or the human's action, on a takeover).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NoLayer;

impl SafetyLayer for NoLayer {
    type Audit = ();
    type Proposal = Action;
    fn propose(&mut self, _: &DrivingEnv, action: Action) -> (Action, Action) {
        (action, action)
    }
    fn commit(&mut self, proposal: Action, human: Option<Action>) -> (Action, ()) {
        (human.unwrap_or(proposal), ())
    }
}

impl<F: FnMut(&DrivingEnv, Action) -> Action> SafetyLayer for F {
    type Audit = ();
    type Proposal = Action;
    fn propose(&mut self, env: &DrivingEnv, action: Action) -> (Action, Action) {
        let u = self(env, action);
        (u, u)
    }
    fn commit(&mut self, proposal: Action, human: Option<Action>) -> (Action, ()) {
        (human.unwrap_or(proposal), ())
    }
}

/// A RAIL tick between [`SafetyLayer::propose`] and [`SafetyLayer::commit`]: rail-core's
/// [`Proposal`] and the inputs it was worked out from.
#[derive(Clone, Copy, Debug)]
pub struct RailProposal<const K: usize> {
    proposal: Proposal<K>,
    cues: CueInputs<LIDAR_BEAMS>,
    action: Action,
}

impl<const K: usize, S: ShieldSet, const D: usize> SafetyLayer for Rail<LIDAR_BEAMS, K, S, D> {
    type Audit = AuditRecord<K>;
    type Proposal = RailProposal<K>;

    fn propose(&mut self, env: &DrivingEnv, action: Action) -> (Action, RailProposal<K>) {
        let cues = env.cue_inputs();
        let proposal = Rail::propose(self, &cues, action);
        (proposal.executed(), RailProposal { proposal, cues, action })
    }

    /// Commits the proposal; one that has gone stale (the controller changed after it was
    /// made, which [`ClosedLoop::tick`] never does) is worked out again from its inputs,
    /// so the controller still advances exactly once.
    fn commit(&mut self, p: RailProposal<K>, human: Option<Action>) -> (Action, AuditRecord<K>) {
        let out = match Rail::commit(self, p.proposal, human) {
            Ok(out) => out,
            Err(_) => self.step(&StepInput { cues: p.cues, action: p.action, human }),
        };
        (out.executed, out.audit)
    }

    fn feedback(&mut self, takeover: bool) {
        Rail::feedback(self, takeover);
    }

    fn begin_episode(&mut self) {
        Rail::begin_episode(self);
    }
}

/// What one [`ClosedLoop::tick`] did: enough for a learner's transition, the metrics and
/// an audit trail.
#[derive(Clone, Debug)]
pub struct Tick<A> {
    /// Control tick within the episode (the simulator's step count before the tick).
    pub t: u32,
    /// The policy's action, as the caller gave it.
    pub policy: Action,
    /// The proposal as the safety layer received it (after a CAN injection placed before
    /// it).
    pub proposed: Action,
    /// What the layer would have executed without the human (what the human saw).
    pub guarded: Action,
    /// The layer's record of the tick (RAIL: its audit record, with the override).
    pub audit: A,
    /// The human's decision.
    pub human: HumanDecision,
    /// The action the simulator executed (after a CAN injection at the actuator).
    pub executed: Action,
    /// The simulator's step.
    pub outcome: StepOutcome<StepInfo>,
    /// An attack burst was active.
    pub burst: bool,
}

impl<A> Tick<A> {
    /// A crash or an out-of-road event on this tick.
    pub fn safety_event(&self) -> bool {
        self.outcome.info.crash() || self.outcome.info.out_of_road
    }
}

/// The closed loop without learning: the simulator, a safety layer `L`, an optional
/// human operator over source `H` and an optional attack.
#[derive(Clone, Debug)]
pub struct ClosedLoop<L, H> {
    /// The simulator.
    pub env: DrivingEnv,
    /// The safety layer.
    pub layer: L,
    /// The human supervisor, if any.
    pub human: Option<Operator<H>>,
    /// The attack, if any.
    pub attack: Option<AttackModel>,
}

impl<L: SafetyLayer, H: HumanInput> ClosedLoop<L, H> {
    /// A loop of these parts.
    pub fn new(env: DrivingEnv, layer: L, human: Option<Operator<H>>, attack: Option<AttackModel>) -> Self {
        Self { env, layer, human, attack }
    }

    /// Start episode `seed`: the simulator, the human and the attack reset, the layer
    /// begins an episode (module docs), and the first observation (sensors tampered)
    /// goes into `obs`.
    pub fn begin_episode(&mut self, seed: u64, obs: &mut [f32]) {
        self.env.reset(seed, obs);
        if let Some(h) = self.human.as_mut() {
            h.reset();
        }
        self.layer.begin_episode();
        if let Some(a) = self.attack.as_mut() {
            a.reset(seed);
            if a.apply_sensors(&mut self.env) {
                self.env.write_observation(obs);
            }
        }
    }

    /// One control tick with the policy's action `policy` (module docs for the order);
    /// the next observation goes into `next_obs` if given.
    pub fn tick(&mut self, policy: Action, next_obs: Option<&mut [f32]>) -> Tick<L::Audit> {
        self.tick_with_mean(policy, None, next_obs)
    }

    /// [`Self::tick`] where the caller also knows the policy's mean action `mean` (its
    /// action without exploration noise), for a human that judges the mean
    /// ([`crate::human::JudgedAction::Mean`]). The mean goes through the same CAN
    /// injection before the layer; where the layer replaced the proposal, the human
    /// judges the replacement (a deliberate override, not noise), else the mean.
    pub fn tick_with_mean(
        &mut self,
        policy: Action,
        mean: Option<Action>,
        mut next_obs: Option<&mut [f32]>,
    ) -> Tick<L::Audit> {
        let t = self.env.steps();
        let tamper = |a: Action| match self.attack.as_ref() {
            Some(x) => x.tamper_action(a, InjectionPoint::BeforeSafetyLayer, t),
            None => a,
        };
        let proposed = tamper(policy);
        let mean = mean.map(tamper);
        let (guarded, proposal) = self.layer.propose(&self.env, proposed);
        let judged_mean = mean.map(|m| if guarded == proposed { m } else { guarded });
        let human = match self.human.as_mut() {
            Some(h) => h.observe_with_mean(&self.env, guarded, judged_mean),
            None => HumanDecision::NONE,
        };
        let (committed, audit) = self.layer.commit(proposal, human.action);
        let executed = match self.attack.as_ref() {
            Some(x) => x.tamper_action(committed, InjectionPoint::AtActuator, t),
            None => committed,
        };
        let outcome = self.env.step_action(executed, next_obs.as_deref_mut());
        let burst = match self.attack.as_mut() {
            Some(x) => {
                if x.apply_sensors(&mut self.env) {
                    if let Some(o) = next_obs {
                        self.env.write_observation(o);
                    }
                }
                x.is_active(t)
            }
            None => false,
        };
        self.layer.feedback(human.takeover);
        Tick { t, policy, proposed, guarded, audit, human, executed, outcome, burst }
    }

    /// Run episode `seed` to its end: `policy` gets the simulator and the current
    /// observation, `on_tick` every tick; returns the last tick's outcome.
    pub fn run_episode(
        &mut self,
        seed: u64,
        mut policy: impl FnMut(&DrivingEnv, &[f32]) -> Action,
        mut on_tick: impl FnMut(&Tick<L::Audit>),
    ) -> StepOutcome<StepInfo> {
        let mut obs = vec![0.0f32; self.env.config().obs_dim()];
        let mut next = obs.clone();
        self.begin_episode(seed, &mut obs);
        loop {
            let a = policy(&self.env, &obs);
            let tick = self.tick(a, Some(&mut next));
            on_tick(&tick);
            core::mem::swap(&mut obs, &mut next);
            if tick.outcome.done() {
                return tick.outcome;
            }
        }
    }
}
