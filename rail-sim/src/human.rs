//! The human in the loop: a simulated operator built on the privileged [`Expert`], and
//! the port ([`HumanInput`]) through which a real operator (keyboard, wheel, browser)
//! replaces it without any change to the training loop.
//!
//! # Model
//!
//! Each control tick the operator sees the state and the action about to be executed
//! (in RAIL, `u_t` after the safety layer) and decides whether to drive itself. Two
//! rules are available ([`TakeoverRule`]).
//!
//! ## The density rule (the default, as the peers' simulated humans)
//!
//! The expert is a stochastic policy ([`ExpertPolicy`]: its action as the mean, a
//! per-channel standard deviation, [`HumanConfig::expert_policy`]). Every tick the human
//! takes over when the first of these fires, checked in this order:
//! - **density**: the expert's density at the judged action is below
//!   `1 - free_level` ([`HumanConfig::free_level`], 0.95: threshold 0.05, PVP's test).
//!   The judged action is the proposed one or the policy's mean ([`JudgedAction`]);
//! - **motion**: the vehicle's actual motion deviates from the expert's plan beyond
//!   [`MotionConfig`]'s thresholds (lane offset, heading error, yaw rate against the
//!   plan's), whatever was commanded: an actuator fault the command does not show is
//!   caught;
//! - **danger**: the look-ahead of the legacy rule (below) on the *proposed* action (the
//!   one that would execute, whichever action the density judges: judging the intent
//!   must not let a dangerous sample through); it runs only when the other two pass, and
//!   never for an action within [`HumanConfig::trust_radius`] of the expert's (the
//!   expert would be as dangerous).
//!
//! The switch is immediate (`reaction_delay_steps` 0), there is no minimum hold
//! (`min_takeover_steps` 1), and control returns the first tick on which none of the
//! three fires ([`Handback::WhenSafe`]). While the human drives, its action is the
//! expert's mean (the expert's plan, not a sample of it).
//!
//! ## The legacy rule ([`HumanConfig::legacy`])
//!
//! The [`SimulatedHuman`] triggers a takeover when
//! - **danger**: continuing the executed action for [`HumanConfig::danger_horizon_steps`]
//!   on a copy of the world (true traffic, no sensing) ends in a collision or road
//!   departure; how it is continued is the [`DangerModel`] (default: the expert plus the
//!   agent's current offset from it, closed loop), or
//! - **deviation**: `||a - a_expert||` (Euclidean, both saturated) exceeds
//!   [`HumanConfig::deviation_threshold`] for [`HumanConfig::deviation_patience_steps`]
//!   consecutive ticks.
//!
//! An action within [`HumanConfig::trust_radius`] of the expert's never triggers: the
//! human could not do better than the expert, so intervening would only add a takeover.
//!
//! ## Timing (both rules)
//!
//! A trigger at tick `t` is *committed*: control passes to the human at
//! `t + reaction_delay_steps` even if the trigger has vanished by then (a human who has
//! noticed something reacts). The human then drives with the expert's action for at
//! least [`HumanConfig::min_takeover_steps`] ticks and hands back according to
//! [`Handback`]. Each takeover keeps the reason it started with ([`TakeoverReason`]);
//! [`TakeoverStats`] counts takeovers and ticks per reason.
//!
//! # Motion against the plan
//!
//! The expert's plan is its pure-pursuit path to its target lane
//! ([`Expert::target_lane`]). Four measurements, each against its threshold:
//! - **lane offset**: the ego's distance from the target lane's centre line; during a
//!   lane change (target lane not the current one) an ego between the two centre lines
//!   has offset 0, otherwise the nearer centre line counts; the same holds on the way
//!   back when the expert gives a change up half way (its target returns to the lane
//!   the ego is still on), until the ego is back on that lane's centre line;
//! - **heading error**: the ego's heading against the direction the plan wants, the
//!   target lane's tangent at the ego turned toward its centre line at the expert's
//!   look-ahead distance (`atan(-l / ld)`), so a planned lane change is no error; only
//!   checked above [`MotionConfig::min_speed`], as a standing car's heading says nothing;
//! - **yaw rate error**: the ego's yaw rate over the last tick against the plan's,
//!   `kappa * v` with `kappa` the curvature of the arc the expert's last steering
//!   command describes (the kinematic bicycle's `cos(beta) tan(delta) / L`), smoothed
//!   by an exponential average ([`MotionConfig::yaw_rate_smoothing`]) so exploration
//!   noise, which is white, averages out while a bias or a fault, which persists, does
//!   not.
//! - **acceleration error** ([`MotionConfig::accel_error`], 2 m/s^2): the ego's
//!   longitudinal acceleration over the last tick against what the plan's pedal would
//!   have achieved from the same speed (within standstill and the speed cap), smoothed
//!   the same way ([`MotionConfig::accel_smoothing`]). Only *faster than the plan*
//!   counts: a co-driver takes over from a car that does not slow for the queue or the
//!   ring traffic ahead when the plan would, long before a short look-ahead sees the
//!   crash; a car more cautious than the plan is a matter for the route's time limit,
//!   not a hazard.
//!
//! # Takeover cost (HACO)
//!
//! At the first tick of each takeover the cost `1 - cos(a_agent, a_human)` is charged,
//! with both actions saturated to `[-1, 1]^2`. When either vector has (near) zero length
//! (`|a| |b| < 1e-6`), the angle is undefined and the cosine is taken as `1` (cost `0`),
//! as in HACO's implementation. The cost lies in `[0, 2]`. See [`takeover_cost`].
//!
//! # Using it in a loop
//!
//! ```
//! use rail_sim::human::{HumanConfig, Operator, SimulatedHuman};
//! use rail_sim::{DrivingEnv, SimConfig};
//!
//! let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
//! let mut human = Operator::new(SimulatedHuman::new(HumanConfig::default()).unwrap());
//! for _ in 0..5 {
//!     let agent = env.expert_action();                 // stand-in for the policy / RAIL's u_t
//!     let d = human.observe(&env, agent);
//!     let executed = d.action.unwrap_or(agent);        // the human always wins
//!     env.step_action(executed, None);
//! }
//! assert_eq!(human.stats().takeovers, 0);
//! ```
//!
//! A real operator implements [`HumanInput`] (return `Some(action)` while the operator
//! drives) and goes into the same [`Operator`]; the bookkeeping (first step, cost,
//! counters) is shared. [`ChannelInput`] is a ready port for a source running on its
//! own thread (keyboard, wheel, browser socket); [`FnInput`] wraps a closure (scripted
//! operators, replayed logs); [`NoHuman`] never intervenes.

use crate::driving::{Danger, DrivingEnv};
#[cfg(doc)]
use crate::expert::Expert;
use crate::expert::LaneIntent;
use crate::expert_policy::{ExpertPolicy, ExpertPolicyConfig};
use rail_core::Action;

/// Which takeover rule the simulated human follows (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "snake_case"))]
pub enum TakeoverRule {
    /// The expert's density at the agent's action, the vehicle's motion against the
    /// expert's plan, and the danger look-ahead. The default.
    Density,
    /// Danger look-ahead and a persistent Euclidean deviation from the expert, with the
    /// timing of [`HumanConfig::legacy`].
    Legacy,
}

/// Which action of the agent the density rule judges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "snake_case"))]
pub enum JudgedAction {
    /// The action about to be executed ([`HumanView::action`]): what the agent sampled,
    /// exploration noise included, as PVP's fake human judges it. The default.
    Proposed,
    /// The policy's mean action ([`HumanView::mean`]), the agent's intent without its
    /// exploration noise; where the caller gives no mean, the proposed action. The
    /// danger look-ahead still continues the proposed action.
    Mean,
}

/// How the danger predictor continues the agent's behaviour over the horizon.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "snake_case"))]
pub enum DangerModel {
    /// The executed action is held constant ([`DrivingEnv::predict_danger`]). Simple, but
    /// at a bend's entry even the expert's held (straight) action leaves the road, so it
    /// flags calm situations; use a short horizon with it.
    HeldAction,
    /// The agent is modelled as the expert plus the constant offset it shows now,
    /// `a_k = sat(expert(s_k) + (a - expert(s_0)))`, rolled out closed loop: a biased
    /// driver (e.g. the expert under CAN injection) is predicted faithfully, and an agent
    /// close to the expert is not blamed for bends. The default.
    ExpertOffset,
}

/// When a takeover ends once its minimum length is reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "snake_case"))]
pub enum Handback {
    /// Exactly after [`HumanConfig::min_takeover_steps`] ticks.
    AfterMinimum,
    /// After the minimum, at the first tick whose agent action would trigger nothing
    /// (under the density rule: density, motion and danger all pass; under the legacy
    /// rule: neither danger nor a deviation beyond the threshold).
    WhenSafe,
}

/// Thresholds of the density rule's motion trigger (module docs, "Motion against the
/// plan"). Validated with the [`HumanConfig`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct MotionConfig {
    /// The motion trigger is on.
    pub enabled: bool,
    /// Distance from the plan's centre line beyond which the human takes over, metres
    /// (`> 0`). 1.0 m leaves a 1.852 m wide car on a 3.5 m lane a few centimetres inside
    /// its lane markings.
    pub lane_offset: f32,
    /// Heading error beyond which the human takes over, radians (`> 0`).
    pub heading_error: f32,
    /// Smoothed yaw-rate error beyond which the human takes over, rad/s (`> 0`).
    pub yaw_rate_error: f32,
    /// Weight of the newest tick in the yaw-rate error's exponential average, in
    /// `(0, 1]` (1: no smoothing; 0.25: a time constant of about 4 ticks).
    pub yaw_rate_smoothing: f32,
    /// Speed below which heading and yaw rate are not judged, m/s (`>= 0`).
    pub min_speed: f32,
    /// Smoothed longitudinal acceleration above the plan's beyond which the human takes
    /// over, m/s^2 (`> 0`; 2.0, half the full brake, by default); `None` does not judge
    /// it. A serialised motion block without this key (every run config written before
    /// the channel existed) reads as `None`, so those runs keep the human they were
    /// trained with; a config without a motion block gets the default.
    #[cfg_attr(feature = "serde", serde(default))]
    pub accel_error: Option<f32>,
    /// Weight of the newest tick in the acceleration error's exponential average, in
    /// `(0, 1]`.
    pub accel_smoothing: f32,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            lane_offset: 1.2,
            heading_error: 0.5,
            yaw_rate_error: 0.25,
            yaw_rate_smoothing: 0.25,
            min_speed: 2.0,
            accel_error: Some(2.0),
            accel_smoothing: 0.25,
        }
    }
}

/// Parameters of the simulated human. Validated by [`HumanConfig::validate`].
///
/// With the feature `serde` it (de)serialises as itself; missing keys take the
/// [`Default`] values (the density rule) and unknown keys are errors.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct HumanConfig {
    /// The takeover rule.
    pub rule: TakeoverRule,
    /// Density rule: the human takes over when the expert's density at the judged action
    /// is below `1 - free_level` (in `[0, 1]`; 0.95 as PVP).
    pub free_level: f32,
    /// Density rule: which action is judged.
    pub judge: JudgedAction,
    /// Density rule: the expert as a stochastic policy.
    pub expert_policy: ExpertPolicyConfig,
    /// Density rule: the motion trigger.
    pub motion: MotionConfig,
    /// Look-ahead of the danger predictor, ticks (15 = 1.5 s at 10 Hz). `0` disables it.
    pub danger_horizon_steps: u32,
    /// How the predictor continues the agent's behaviour.
    pub danger_model: DangerModel,
    /// Legacy rule: Euclidean distance `||a - a_expert||` above which the action counts
    /// as deviating. `f32::INFINITY` disables the deviation trigger.
    pub deviation_threshold: f32,
    /// Legacy rule: consecutive deviating ticks needed to trigger (`>= 1`).
    pub deviation_patience_steps: u32,
    /// Actions this close to the expert's never trigger the danger look-ahead (legacy
    /// rule: nothing at all) (`0 <= trust_radius`).
    pub trust_radius: f32,
    /// Ticks from the trigger to the first tick of human control.
    pub reaction_delay_steps: u32,
    /// Minimum length of a takeover, ticks (`>= 1`).
    pub min_takeover_steps: u32,
    /// How control is handed back.
    pub handback: Handback,
}

impl Default for HumanConfig {
    /// The density rule: immediate switch, no minimum hold, hand-back when safe.
    fn default() -> Self {
        Self {
            rule: TakeoverRule::Density,
            free_level: 0.95,
            judge: JudgedAction::Proposed,
            expert_policy: ExpertPolicyConfig::default(),
            motion: MotionConfig::default(),
            danger_horizon_steps: 15,
            danger_model: DangerModel::ExpertOffset,
            deviation_threshold: 0.4,
            deviation_patience_steps: 3,
            trust_radius: 0.05,
            reaction_delay_steps: 0,
            min_takeover_steps: 1,
            handback: Handback::WhenSafe,
        }
    }
}

impl HumanConfig {
    /// The rule that was the default before the density rule: danger look-ahead and a
    /// deviation of 0.4 for 3 ticks, a 2-tick reaction delay, at least 20 ticks of
    /// human control, hand-back when safe.
    pub fn legacy() -> Self {
        Self { rule: TakeoverRule::Legacy, reaction_delay_steps: 2, min_takeover_steps: 20, ..Self::default() }
    }
}

/// A human-model parameter that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid human config: `{field}` = {value}: {reason}")]
pub struct HumanConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value, printed.
    pub value: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl HumanConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), HumanConfigError> {
        let err = |field, value: String, reason| Err(HumanConfigError { field, value, reason });
        if !(0.0..=1.0).contains(&self.free_level) {
            return err("free_level", self.free_level.to_string(), "must be in [0, 1]");
        }
        if let Err(e) = self.expert_policy.validate() {
            let field = match e.field {
                "steer_std" => "expert_policy.steer_std",
                _ => "expert_policy.accel_std",
            };
            return err(field, e.value, e.reason);
        }
        let m = &self.motion;
        for (field, v) in [
            ("motion.lane_offset", m.lane_offset),
            ("motion.heading_error", m.heading_error),
            ("motion.yaw_rate_error", m.yaw_rate_error),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return err(field, v.to_string(), "must be finite and > 0");
            }
        }
        if !(m.yaw_rate_smoothing > 0.0 && m.yaw_rate_smoothing <= 1.0) {
            return err("motion.yaw_rate_smoothing", m.yaw_rate_smoothing.to_string(), "must be in (0, 1]");
        }
        if !m.min_speed.is_finite() || m.min_speed < 0.0 {
            return err("motion.min_speed", m.min_speed.to_string(), "must be finite and >= 0");
        }
        if let Some(a) = m.accel_error {
            if !a.is_finite() || a <= 0.0 {
                return err("motion.accel_error", a.to_string(), "must be finite and > 0");
            }
        }
        if !(m.accel_smoothing > 0.0 && m.accel_smoothing <= 1.0) {
            return err("motion.accel_smoothing", m.accel_smoothing.to_string(), "must be in (0, 1]");
        }
        if self.danger_horizon_steps > 1000 {
            return err("danger_horizon_steps", self.danger_horizon_steps.to_string(), "must be at most 1000 ticks");
        }
        if self.deviation_threshold.is_nan() || self.deviation_threshold < 0.0 {
            return err(
                "deviation_threshold",
                self.deviation_threshold.to_string(),
                "must be >= 0 (or +inf to disable)",
            );
        }
        if self.deviation_patience_steps == 0 {
            return err("deviation_patience_steps", "0".into(), "must be at least 1 tick");
        }
        if !self.trust_radius.is_finite() || self.trust_radius < 0.0 {
            return err("trust_radius", self.trust_radius.to_string(), "must be finite and >= 0");
        }
        if self.reaction_delay_steps > 100 {
            return err("reaction_delay_steps", self.reaction_delay_steps.to_string(), "must be at most 100 ticks");
        }
        if self.min_takeover_steps == 0 {
            return err("min_takeover_steps", "0".into(), "must be at least 1 tick");
        }
        Ok(())
    }
}

/// HACO's takeover cost `1 - cos(agent, human)` of the saturated actions, in `[0, 2]`;
/// `0` when either action has (near) zero length (`|a| |h| < 1e-6`), as in HACO.
pub fn takeover_cost(agent: Action, human: Action) -> f32 {
    let (a, h) = (agent.saturate(), human.saturate());
    let dot = a.steer * h.steer + a.accel * h.accel;
    let div = libm::hypotf(a.steer, a.accel) * libm::hypotf(h.steer, h.accel);
    if div < 1e-6 {
        return 0.0;
    }
    let cos = (dot / div).clamp(-1.0, 1.0);
    1.0 - cos
}

/// Which motion measurement left its threshold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotionChannel {
    /// Distance from the plan's centre line.
    LaneOffset,
    /// Heading against the plan's.
    Heading,
    /// Smoothed yaw rate against the plan's.
    YawRate,
    /// Smoothed longitudinal acceleration above the plan's.
    Accel,
}

/// Why the simulated human took over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TakeoverReason {
    /// Density rule: the expert's density at the judged action is below `1 - free_level`.
    Density,
    /// Density rule: the vehicle's motion left the expert's plan.
    Motion(MotionChannel),
    /// The executed action, continued, leads to this event within the danger horizon.
    Danger(Danger),
    /// Legacy rule: the executed action stayed too far from the expert's for the
    /// patience window.
    Deviation,
    /// A real operator (or any [`HumanInput`] that does not say why).
    Operator,
}

/// The motion measurements of one tick (module docs, "Motion against the plan").
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotionError {
    /// Distance from the plan's centre line, metres (`>= 0`).
    pub lane_offset: f64,
    /// Heading against the plan's, radians (signed, left positive).
    pub heading: f64,
    /// Smoothed yaw rate minus the plan's, rad/s (signed).
    pub yaw_rate: f64,
    /// Smoothed longitudinal acceleration minus the plan's, m/s^2 (signed, positive:
    /// faster than the plan).
    pub accel: f64,
    /// The ego's speed, m/s.
    pub speed: f64,
}

impl MotionError {
    /// The first measurement beyond its threshold, if any.
    pub fn exceeds(&self, m: &MotionConfig) -> Option<MotionChannel> {
        if self.lane_offset > m.lane_offset as f64 {
            return Some(MotionChannel::LaneOffset);
        }
        if self.speed >= m.min_speed as f64 {
            if self.heading.abs() > m.heading_error as f64 {
                return Some(MotionChannel::Heading);
            }
            if self.yaw_rate.abs() > m.yaw_rate_error as f64 {
                return Some(MotionChannel::YawRate);
            }
        }
        if m.accel_error.is_some_and(|a| self.accel > a as f64) {
            return Some(MotionChannel::Accel);
        }
        None
    }
}

/// What an operator sees at one tick.
#[derive(Clone, Copy, Debug)]
pub struct HumanView<'a> {
    /// The world, as the operator sees it (the simulated human reads the truth).
    pub env: &'a DrivingEnv,
    /// The action about to be executed if the operator does nothing.
    pub action: Action,
    /// The policy's mean action carried to the same point as `action`, if the caller
    /// knows it ([`JudgedAction::Mean`] judges it).
    pub mean: Option<Action>,
    /// Control tick (steps taken in the episode).
    pub tick: u32,
}

/// The real-human port: any source of operator actions.
///
/// `poll` is called once per control tick; it returns `Some(action)` while the operator
/// drives and `None` otherwise. A keyboard, wheel or browser source implements this and
/// replaces [`SimulatedHuman`] inside an [`Operator`] with no change to the loop.
pub trait HumanInput {
    /// The operator's action for this tick, if the operator is driving.
    fn poll(&mut self, view: &HumanView<'_>) -> Option<Action>;
    /// A new episode starts.
    fn reset(&mut self) {}
    /// Why the current takeover happened, if the source knows.
    fn reason(&self) -> Option<TakeoverReason> {
        None
    }
    /// The lane intent behind the action of the last `poll`, if the source says (a real
    /// operator's turn indicator; the simulated human's expert decision).
    fn intent(&self) -> Option<LaneIntent> {
        None
    }
}

impl<H: HumanInput + ?Sized> HumanInput for Box<H> {
    fn poll(&mut self, view: &HumanView<'_>) -> Option<Action> {
        (**self).poll(view)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn reason(&self) -> Option<TakeoverReason> {
        (**self).reason()
    }
    fn intent(&self) -> Option<LaneIntent> {
        (**self).intent()
    }
}

impl<H: HumanInput + ?Sized> HumanInput for &mut H {
    fn poll(&mut self, view: &HumanView<'_>) -> Option<Action> {
        (**self).poll(view)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn reason(&self) -> Option<TakeoverReason> {
        (**self).reason()
    }
    fn intent(&self) -> Option<LaneIntent> {
        (**self).intent()
    }
}

/// An operator who never intervenes.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoHuman;

impl HumanInput for NoHuman {
    fn poll(&mut self, _: &HumanView<'_>) -> Option<Action> {
        None
    }
}

/// A [`HumanInput`] from a closure (scripted operators in tests, replayed logs).
pub struct FnInput<F>(pub F);

impl<F: FnMut(&HumanView<'_>) -> Option<Action>> HumanInput for FnInput<F> {
    fn poll(&mut self, view: &HumanView<'_>) -> Option<Action> {
        (self.0)(view)
    }
}

/// A real-time source fed from another thread (a keyboard or wheel reader, a browser
/// socket): it sends `Some(action)` while the operator drives and `None` on release;
/// `poll` drains the channel and returns the latest state, so a slow or bursty source
/// never blocks the control loop. A closed channel means "not driving".
#[derive(Debug)]
pub struct ChannelInput {
    rx: std::sync::mpsc::Receiver<Option<Action>>,
    latest: Option<Action>,
}

impl ChannelInput {
    /// A source and the sender to hand to the input thread.
    pub fn new() -> (Self, std::sync::mpsc::Sender<Option<Action>>) {
        let (tx, rx) = std::sync::mpsc::channel();
        (Self { rx, latest: None }, tx)
    }
}

impl HumanInput for ChannelInput {
    fn poll(&mut self, _: &HumanView<'_>) -> Option<Action> {
        loop {
            match self.rx.try_recv() {
                Ok(msg) => self.latest = msg,
                Err(std::sync::mpsc::TryRecvError::Empty) => break,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                    self.latest = None;
                    break;
                }
            }
        }
        self.latest
    }
    fn reset(&mut self) {
        while self.rx.try_recv().is_ok() {}
        self.latest = None;
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Watching,
    /// Trigger seen; control passes at tick `at`.
    Reacting {
        at: u32,
    },
    /// Human drives since `since`.
    Driving {
        since: u32,
    },
}

/// What the motion trigger carries from one tick to the next.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct MotionMemory {
    /// The tick of the last `poll`.
    last_tick: Option<u32>,
    /// The expert's command at that tick (its plan for the step since).
    plan: Action,
    /// The ego's speed at that tick.
    speed: f64,
    /// The smoothed yaw-rate error.
    yaw_error: f64,
    /// The smoothed longitudinal acceleration error.
    accel_error: f64,
    /// The lane a lane change of the plan started from, until the ego reaches the
    /// target's centre line.
    change_from: Option<crate::map::LaneId>,
    /// The plan's target lane at the last `poll`.
    last_target: Option<crate::map::LaneId>,
    /// This tick's measurements.
    now: MotionError,
}

/// The simulated operator (see the module docs for the model).
#[derive(Clone, Debug)]
pub struct SimulatedHuman {
    cfg: HumanConfig,
    policy: ExpertPolicy,
    phase: Phase,
    deviating_for: u32,
    reason: Option<TakeoverReason>,
    intent: Option<LaneIntent>,
    motion: MotionMemory,
}

impl SimulatedHuman {
    /// A simulated human with `cfg`; fails on an invalid config.
    pub fn new(cfg: HumanConfig) -> Result<Self, HumanConfigError> {
        cfg.validate()?;
        let policy = ExpertPolicy::new(cfg.expert_policy).expect("validated with the human config");
        Ok(Self {
            cfg,
            policy,
            phase: Phase::Watching,
            deviating_for: 0,
            reason: None,
            intent: None,
            motion: MotionMemory::default(),
        })
    }

    /// The config.
    pub fn config(&self) -> &HumanConfig {
        &self.cfg
    }

    /// The expert as a stochastic policy, as the density rule uses it.
    pub fn expert_policy(&self) -> &ExpertPolicy {
        &self.policy
    }

    /// The human is driving now (after the last `poll`).
    pub fn in_control(&self) -> bool {
        matches!(self.phase, Phase::Driving { .. })
    }

    /// The motion measurements of the last `poll` (zero before the first).
    pub fn motion_error(&self) -> MotionError {
        self.motion.now
    }

    /// Would `action` trigger a takeover in this state (ignoring the legacy rule's
    /// patience)? Returns the reason and updates nothing. `expert` is the expert's action
    /// for the state; `action` is both judged and continued by the look-ahead. Under
    /// the density rule the motion trigger reads the measurements of the last `poll`
    /// (none before the first).
    pub fn trigger(&self, env: &DrivingEnv, action: Action, expert: Action) -> Option<TakeoverReason> {
        match self.cfg.rule {
            TakeoverRule::Legacy => self.legacy_trigger(env, action, expert),
            TakeoverRule::Density => self.density_trigger(env, action, action, expert),
        }
    }

    fn legacy_trigger(&self, env: &DrivingEnv, action: Action, expert: Action) -> Option<TakeoverReason> {
        let a = action.saturate();
        let dist = a.distance(&expert);
        if dist <= self.cfg.trust_radius {
            return None;
        }
        if self.cfg.danger_horizon_steps > 0 {
            if let Some((_, d)) = self.predict(env, a, expert) {
                return Some(TakeoverReason::Danger(d));
            }
        }
        if dist > self.cfg.deviation_threshold {
            return Some(TakeoverReason::Deviation);
        }
        None
    }

    /// The density rule on the judged action `judged`; the danger look-ahead always
    /// continues the action that would execute, `proposed`: judging the intent must not
    /// let a dangerous sample through.
    fn density_trigger(
        &self,
        env: &DrivingEnv,
        judged: Action,
        proposed: Action,
        expert: Action,
    ) -> Option<TakeoverReason> {
        // `density < 1 - free_level`, compared in logs so tiny densities stay ordered.
        let threshold = 1.0 - self.cfg.free_level as f64;
        if threshold > 0.0 && self.policy.log_prob(expert, judged) < libm::log(threshold) {
            return Some(TakeoverReason::Density);
        }
        if self.cfg.motion.enabled {
            if let Some(c) = self.motion.now.exceeds(&self.cfg.motion) {
                return Some(TakeoverReason::Motion(c));
            }
        }
        let a = proposed.saturate();
        if self.cfg.danger_horizon_steps > 0 && a.distance(&expert) > self.cfg.trust_radius {
            if let Some((_, d)) = self.predict(env, a, expert) {
                return Some(TakeoverReason::Danger(d));
            }
        }
        None
    }

    /// Measure the motion against the plan for tick `tick` and remember the expert's
    /// command `expert` as the plan of the coming step.
    fn update_motion(&mut self, env: &DrivingEnv, tick: u32, expert: Action) {
        let p = env.params();
        let ego = env.ego();
        let map = env.map();
        let m = &mut self.motion;
        // The yaw rate since the last tick is compared with the plan made at that tick;
        // after a gap (reset, or a tick the human was not asked) there is no such plan.
        let consecutive = m.last_tick.is_some_and(|t| t + 1 == tick);
        if consecutive {
            let plan = m.plan.saturate();
            let delta = plan.steer as f64 * p.max_steer;
            let l = p.wheelbase();
            let tan = libm::tan(delta);
            let beta = libm::atan(p.lr * tan / l);
            let planned = ego.speed * libm::cos(beta) * tan / l;
            let w = self.cfg.motion.yaw_rate_smoothing as f64;
            m.yaw_error += w * ((ego.yaw_rate - planned) - m.yaw_error);
            // The plan's acceleration is what its pedal would have achieved from the last
            // tick's speed: a car cannot brake below standstill or speed past its cap, so
            // a standing ego under a braking plan is no error.
            let dt = env.config().dt;
            let v_max = env.config().ego_max_speed_kmh / 3.6;
            let planned = ((m.speed + p.accel_of(plan.accel) * dt).clamp(0.0, v_max) - m.speed) / dt;
            let w = self.cfg.motion.accel_smoothing as f64;
            m.accel_error += w * ((ego.accel_long - planned) - m.accel_error);
        } else {
            m.yaw_error = 0.0;
            m.accel_error = 0.0;
        }
        m.last_tick = Some(tick);
        m.plan = expert;
        m.speed = ego.speed;

        let (target, _) = env.expert().target_lane(env, env.expert().cruise_in(env));
        let loc = env.ego_location();
        // The expert's pure-pursuit look-ahead distance.
        let ld = (4.0 + 0.5 * ego.speed).clamp(5.0, 18.0);
        // The heading the plan wants toward a lane's centre line at the look-ahead.
        let want = |lane: crate::map::LaneId| {
            let g = &map.lane(lane).geom;
            let (s, l) = g.frenet(ego.pose.pos);
            (crate::math::wrap(ego.pose.heading - g.heading(s.clamp(0.0, g.length())) - libm::atan2(-l, ld)), l)
        };
        let (err_t, l_t) = want(target);
        // On plan: between the target's centre line and that of the lane the ego is on
        // or the one the change started from (whichever fits better, so a reversed or
        // chained change is no error), turned anywhere between their wanted headings.
        let band = |from: crate::map::LaneId| {
            if from == target {
                return (l_t.abs(), err_t);
            }
            let (err_f, l_f) = want(from);
            let offset = if l_f * l_t < 0.0 { 0.0 } else { l_f.abs().min(l_t.abs()) };
            let heading = if err_f * err_t <= 0.0 {
                0.0
            } else if err_t.abs() < err_f.abs() {
                err_t
            } else {
                err_f
            };
            (offset, heading)
        };
        // A lane change runs from the lane it started on to the target lane; the ego is
        // located on the target lane from about half way, so the start lane is kept
        // until the target's centre line is reached. A chained change (two lanes over)
        // keeps the first start lane; a reversed or a new change starts from here.
        if target == loc.lane {
            if l_t.abs() < 0.25 {
                m.change_from = None;
            } else if let Some(prev) =
                m.last_target.filter(|&p| p != target && consecutive && map.lane(p).road == map.lane(target).road)
            {
                // A change given up half way: the ego may come back from the lane it was
                // heading to (or still from where a chained change started).
                if m.change_from.is_none_or(|f| band(prev).0 < band(f).0) {
                    m.change_from = Some(prev);
                }
            }
        } else {
            m.change_from = match m.change_from {
                Some(f) if f != target && band(f).0 < band(loc.lane).0 => Some(f),
                _ => Some(loc.lane),
            };
        }
        m.last_target = Some(target);
        let (mut lane_offset, mut heading) = band(loc.lane);
        if let Some(f) = m.change_from {
            let (o, h) = band(f);
            lane_offset = lane_offset.min(o);
            if h.abs() < heading.abs() {
                heading = h;
            }
        }
        m.now = MotionError { lane_offset, heading, yaw_rate: m.yaw_error, accel: m.accel_error, speed: ego.speed };
    }

    /// The action the density rule judges this tick.
    fn judged(&self, view: &HumanView<'_>) -> Action {
        match (self.cfg.rule, self.cfg.judge) {
            (TakeoverRule::Density, JudgedAction::Mean) => view.mean.unwrap_or(view.action),
            _ => view.action,
        }
    }
}

impl SimulatedHuman {
    /// The first predicted safety event (tick from 1, event) when the agent continues
    /// from `action` (the expert's being `expert`) under the configured [`DangerModel`].
    pub fn predict(&self, env: &DrivingEnv, action: Action, expert: Action) -> Option<(u32, Danger)> {
        let h = self.cfg.danger_horizon_steps;
        match self.cfg.danger_model {
            DangerModel::HeldAction => env.predict_danger(action, h),
            DangerModel::ExpertOffset => {
                let off = (action.steer - expert.steer, action.accel - expert.accel);
                let mut sim = env.clone();
                sim.set_sensing(false);
                let mut a = action;
                for k in 1..=h {
                    let i = sim.step_action(a, None).info;
                    if i.crash_vehicle {
                        return Some((k, Danger::CrashVehicle));
                    }
                    if i.crash_object {
                        return Some((k, Danger::CrashObject));
                    }
                    if i.out_of_road {
                        return Some((k, Danger::OutOfRoad));
                    }
                    if i.success || i.timeout {
                        return None;
                    }
                    let e = sim.expert().act(&sim);
                    a = Action::new(e.steer + off.0, e.accel + off.1).saturate();
                }
                None
            }
        }
    }
}

impl HumanInput for SimulatedHuman {
    fn poll(&mut self, view: &HumanView<'_>) -> Option<Action> {
        let action = self.poll_action(view);
        self.intent = action.map(|_| view.env.expert().intent(view.env));
        action
    }

    fn reset(&mut self) {
        self.phase = Phase::Watching;
        self.deviating_for = 0;
        self.reason = None;
        self.intent = None;
        self.motion = MotionMemory::default();
    }

    fn reason(&self) -> Option<TakeoverReason> {
        self.reason
    }

    /// The expert's [`LaneIntent`] on the ticks it drives.
    fn intent(&self) -> Option<LaneIntent> {
        self.intent
    }
}

impl SimulatedHuman {
    /// The takeover rule of one tick: the expert's action while the human drives.
    fn poll_action(&mut self, view: &HumanView<'_>) -> Option<Action> {
        let env = view.env;
        let t = view.tick;
        let expert = env.expert().act(env);
        if self.cfg.rule == TakeoverRule::Density && self.cfg.motion.enabled {
            self.update_motion(env, t, expert);
        }
        let judged = self.judged(view);
        let check = |me: &Self| match me.cfg.rule {
            TakeoverRule::Legacy => me.legacy_trigger(env, view.action, expert),
            TakeoverRule::Density => me.density_trigger(env, judged, view.action, expert),
        };
        match self.phase {
            Phase::Watching => {
                let trig = check(self);
                // Danger triggers at once; a legacy deviation must persist for the
                // patience window.
                let fire = match trig {
                    Some(TakeoverReason::Deviation) => {
                        self.deviating_for += 1;
                        self.deviating_for >= self.cfg.deviation_patience_steps
                    }
                    Some(_) => true,
                    None => {
                        self.deviating_for = 0;
                        false
                    }
                };
                if !fire {
                    return None;
                }
                self.reason = trig;
                self.deviating_for = 0;
                if self.cfg.reaction_delay_steps == 0 {
                    self.phase = Phase::Driving { since: t };
                    return Some(expert);
                }
                self.phase = Phase::Reacting { at: t + self.cfg.reaction_delay_steps };
                None
            }
            Phase::Reacting { at } => {
                if t >= at {
                    self.phase = Phase::Driving { since: t };
                    Some(expert)
                } else {
                    None
                }
            }
            Phase::Driving { since } => {
                let held = t.saturating_sub(since);
                // `held` counts the ticks driven before this one.
                if held < self.cfg.min_takeover_steps {
                    return Some(expert);
                }
                let release = match self.cfg.handback {
                    Handback::AfterMinimum => true,
                    Handback::WhenSafe => check(self).is_none(),
                };
                if release {
                    self.phase = Phase::Watching;
                    self.reason = None;
                    None
                } else {
                    Some(expert)
                }
            }
        }
    }
}

/// One tick's decision of an [`Operator`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanDecision {
    /// The human drives this tick.
    pub takeover: bool,
    /// The human's action (`Some` exactly when `takeover`), as the source gave it; it
    /// replaces the agent's (pass it to rail-core as `StepInput::human`, which flags and
    /// saturates a bad one).
    pub action: Option<Action>,
    /// This is the first tick of a takeover.
    pub first_step: bool,
    /// Takeover cost charged this tick (non-zero only on a first step).
    pub cost: f32,
    /// Why, when the source says.
    pub reason: Option<TakeoverReason>,
    /// The human's lane intent while it drives, when the source says
    /// ([`HumanInput::intent`]); `None` when it does not drive.
    pub intent: Option<LaneIntent>,
}

impl HumanDecision {
    /// No intervention.
    pub const NONE: HumanDecision =
        HumanDecision { takeover: false, action: None, first_step: false, cost: 0.0, reason: None, intent: None };
}

/// Counts per takeover reason ([`TakeoverReason`]; the three danger events together).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PerReason {
    /// [`TakeoverReason::Density`].
    pub density: u32,
    /// [`TakeoverReason::Motion`], any channel.
    pub motion: u32,
    /// [`TakeoverReason::Danger`], any event.
    pub danger: u32,
    /// [`TakeoverReason::Deviation`].
    pub deviation: u32,
    /// [`TakeoverReason::Operator`].
    pub operator: u32,
}

impl PerReason {
    /// The counter of `reason`.
    pub fn get_mut(&mut self, reason: TakeoverReason) -> &mut u32 {
        match reason {
            TakeoverReason::Density => &mut self.density,
            TakeoverReason::Motion(_) => &mut self.motion,
            TakeoverReason::Danger(_) => &mut self.danger,
            TakeoverReason::Deviation => &mut self.deviation,
            TakeoverReason::Operator => &mut self.operator,
        }
    }

    /// The sum over all reasons.
    pub fn total(&self) -> u32 {
        self.density + self.motion + self.danger + self.deviation + self.operator
    }
}

/// Takeover counters of one or more episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TakeoverStats {
    /// Number of takeovers (rising edges of human control).
    pub takeovers: u32,
    /// Ticks under human control.
    pub takeover_steps: u32,
    /// Sum of the takeover costs.
    pub total_cost: f64,
    /// Takeovers by the reason each started with (sums to `takeovers`).
    pub takeovers_by_reason: PerReason,
    /// Ticks under human control by the reason the source gave for the tick (sums to
    /// `takeover_steps`).
    pub steps_by_reason: PerReason,
}

/// Bookkeeping shared by every operator source: detects the first tick of a takeover,
/// charges its cost and keeps the counters.
#[derive(Clone, Debug, Default)]
pub struct TakeoverLog {
    driving: bool,
    stats: TakeoverStats,
}

impl TakeoverLog {
    /// Record one tick: the agent's (to-be-executed) action and the human's, if any.
    pub fn record(&mut self, agent: Action, human: Option<Action>, reason: Option<TakeoverReason>) -> HumanDecision {
        let Some(h) = human else {
            self.driving = false;
            return HumanDecision::NONE;
        };
        // Passed on as given: rail-core flags a non-finite or out-of-range human action
        // (and the cost below saturates its own copy).
        let first = !self.driving;
        self.driving = true;
        let reason = reason.unwrap_or(TakeoverReason::Operator);
        self.stats.takeover_steps += 1;
        *self.stats.steps_by_reason.get_mut(reason) += 1;
        let cost = if first {
            self.stats.takeovers += 1;
            *self.stats.takeovers_by_reason.get_mut(reason) += 1;
            let c = takeover_cost(agent, h);
            self.stats.total_cost += c as f64;
            c
        } else {
            0.0
        };
        HumanDecision { takeover: true, action: Some(h), first_step: first, cost, reason: Some(reason), intent: None }
    }

    /// Counters so far.
    pub fn stats(&self) -> TakeoverStats {
        self.stats
    }

    /// Forget the current takeover (episode boundary); counters are kept.
    pub fn end_episode(&mut self) {
        self.driving = false;
    }

    /// Zero the counters.
    pub fn clear(&mut self) {
        *self = Self::default();
    }
}

/// An operator: a [`HumanInput`] source plus the takeover bookkeeping. This is what the
/// training loop talks to; swap the source to go from simulated to real.
#[derive(Clone, Debug)]
pub struct Operator<H> {
    input: H,
    log: TakeoverLog,
}

impl<H: HumanInput> Operator<H> {
    /// Wrap a source.
    pub fn new(input: H) -> Self {
        Self { input, log: TakeoverLog::default() }
    }

    /// One tick: show the state and the action about to be executed; the decision says
    /// whether the human replaces it.
    pub fn observe(&mut self, env: &DrivingEnv, action: Action) -> HumanDecision {
        self.observe_with_mean(env, action, None)
    }

    /// [`Self::observe`], with the policy's mean action carried to the same point as
    /// `action` when the caller knows it ([`JudgedAction::Mean`] judges it).
    pub fn observe_with_mean(&mut self, env: &DrivingEnv, action: Action, mean: Option<Action>) -> HumanDecision {
        let view = HumanView { env, action, mean, tick: env.steps() };
        let human = self.input.poll(&view);
        let reason = self.input.reason();
        let mut decision = self.log.record(action, human, reason);
        if decision.takeover {
            decision.intent = self.input.intent();
        }
        decision
    }

    /// A new episode: the source resets and any takeover in progress ends (counters are
    /// kept; see [`Self::clear_stats`]).
    pub fn reset(&mut self) {
        self.input.reset();
        self.log.end_episode();
    }

    /// Counters since construction or the last [`Self::clear_stats`].
    pub fn stats(&self) -> TakeoverStats {
        self.log.stats()
    }

    /// Zero the counters.
    pub fn clear_stats(&mut self) {
        self.log.clear();
    }

    /// The source.
    pub fn input(&self) -> &H {
        &self.input
    }

    /// The source, mutably.
    pub fn input_mut(&mut self) -> &mut H {
        &mut self.input
    }
}

/// The simulated operator with its bookkeeping.
pub type SimulatedOperator = Operator<SimulatedHuman>;

impl SimulatedOperator {
    /// A simulated operator with `cfg`.
    pub fn simulated(cfg: HumanConfig) -> Result<Self, HumanConfigError> {
        Ok(Operator::new(SimulatedHuman::new(cfg)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_matches_hand_values() {
        // Same direction: 0; opposite: 2; orthogonal: 1.
        assert_eq!(takeover_cost(Action::new(0.5, 0.5), Action::new(0.2, 0.2)), 0.0);
        assert!((takeover_cost(Action::new(1.0, 0.0), Action::new(-0.3, 0.0)) - 2.0).abs() < 1e-6);
        assert!((takeover_cost(Action::new(1.0, 0.0), Action::new(0.0, 0.7)) - 1.0).abs() < 1e-6);
        // 60 degrees apart: 1 - 0.5.
        let h = Action::new(libm::cosf(core::f32::consts::FRAC_PI_3), libm::sinf(core::f32::consts::FRAC_PI_3));
        assert!((takeover_cost(Action::new(1.0, 0.0), h) - 0.5).abs() < 1e-6);
        // Zero vector: defined as 0.
        assert_eq!(takeover_cost(Action::ZERO, Action::new(1.0, -1.0)), 0.0);
        assert_eq!(takeover_cost(Action::new(1.0, -1.0), Action::ZERO), 0.0);
        // Saturated first: (3, 0) acts as (1, 0); NaN channels become 0.
        assert!((takeover_cost(Action::new(3.0, 0.0), Action::new(0.0, 1.0)) - 1.0).abs() < 1e-6);
        assert_eq!(takeover_cost(Action::new(f32::NAN, f32::NAN), Action::new(0.0, 1.0)), 0.0);
    }

    #[test]
    fn bad_config_is_named() {
        assert!(HumanConfig::default().validate().is_ok());
        let e = HumanConfig { min_takeover_steps: 0, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "min_takeover_steps");
        let e = HumanConfig { deviation_threshold: f32::NAN, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "deviation_threshold");
        assert!(HumanConfig { deviation_threshold: f32::INFINITY, ..Default::default() }.validate().is_ok());
    }

    #[test]
    fn log_charges_only_first_steps() {
        let mut log = TakeoverLog::default();
        let a = Action::new(1.0, 0.0);
        assert_eq!(log.record(a, None, None), HumanDecision::NONE);
        let d = log.record(a, Some(Action::new(0.0, 1.0)), None);
        assert!(d.takeover && d.first_step && (d.cost - 1.0).abs() < 1e-6);
        let d = log.record(a, Some(Action::new(-1.0, 0.0)), None);
        assert!(d.takeover && !d.first_step && d.cost == 0.0);
        log.record(a, None, None);
        let d = log.record(a, Some(Action::new(-1.0, 0.0)), None);
        assert!(d.first_step && (d.cost - 2.0).abs() < 1e-6);
        let s = log.stats();
        assert_eq!((s.takeovers, s.takeover_steps), (2, 3));
        assert!((s.total_cost - 3.0).abs() < 1e-6);
    }
}
