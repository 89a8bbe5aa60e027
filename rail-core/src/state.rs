//! The controller's mutable state, kept apart from its validated configuration: data
//! that a checkpoint stores (feature `serde`) and [`Rail::restore_state`] takes back,
//! checked.
//!
//! [`Rail::restore_state`]: crate::Rail::restore_state

use crate::authority::Ema;
use crate::bandit::{BanditConfig, BanditState};
use core::fmt;
use heapless::Deque;

/// Default capacity of the pending-decision ring (bounds the feedback horizon).
pub const DEFAULT_RING: usize = 64;

/// One engaged decision waiting for its delayed feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pending {
    /// Tick the decision was taken at.
    pub tick: u32,
    /// The arm chosen.
    pub arm: u8,
    /// The context `c_t` it was chosen in.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::floats"))]
    pub context: [f32; 3],
    /// Effort `|a~_t - a_t|`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub effort: f32,
}

/// The controller's mutable state, separate from its validated configuration.
///
/// With the feature `serde` it (de)serialises as itself, every float bit for bit
/// (through a JSON reader too), the pending decisions as a sequence of at most `D`.
/// A deserialised state goes back into a controller through [`Rail::restore_state`],
/// which checks it against the controller's configuration.
///
/// [`Rail::restore_state`]: crate::Rail::restore_state
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
pub struct RailState<const K: usize = 9, const D: usize = DEFAULT_RING> {
    pub(crate) tick: u32,
    pub(crate) ema: Ema,
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub(crate) alpha: f32,
    pub(crate) bandit: BanditState<K>,
    pub(crate) pending: Deque<Pending, D>,
    pub(crate) takeover: bool,
}

/// The parts of a [`RailState`] that [`Rail::restore_state`] checks, each with what it
/// must be.
///
/// [`Rail::restore_state`]: crate::Rail::restore_state
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum StateField {
    /// The smoothed IRS, `ema`.
    Ema,
    /// The authority, `alpha`.
    Alpha,
    /// The bandit's parameters, `bandit.theta`.
    BanditTheta,
    /// The bandit's temperature, `bandit.temperature`.
    BanditTemperature,
    /// The bandit's generator, `bandit.rng`.
    BanditRng,
    /// A pending decision's arm, `pending.arm`.
    PendingArm,
    /// A pending decision's context, `pending.context`.
    PendingContext,
    /// A pending decision's effort, `pending.effort`.
    PendingEffort,
    /// A pending decision's tick, `pending.tick`.
    PendingTick,
}

impl StateField {
    /// The field's dotted name in the serialised state.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Ema => "ema",
            Self::Alpha => "alpha",
            Self::BanditTheta => "bandit.theta",
            Self::BanditTemperature => "bandit.temperature",
            Self::BanditRng => "bandit.rng",
            Self::PendingArm => "pending.arm",
            Self::PendingContext => "pending.context",
            Self::PendingEffort => "pending.effort",
            Self::PendingTick => "pending.tick",
        }
    }

    /// What the field must be.
    pub const fn allowed(self) -> &'static str {
        match self {
            Self::Ema => "a value in [0, 1], and 0 while no sample was taken",
            Self::Alpha => "in [0, 1]",
            Self::BanditTheta => "finite, each |theta| at most the configuration's bandit.theta_max",
            Self::BanditTemperature => "between the configuration's bandit.temperature_min and bandit.temperature",
            Self::BanditRng => "a PCG32 state with an odd increment",
            Self::PendingArm => "an arm index below K",
            Self::PendingContext => "three cue risks in [0, 1]",
            Self::PendingEffort => "in [0, 2 sqrt 2], the largest distance between two actions",
            Self::PendingTick => "oldest first, each at or before the state's tick",
        }
    }
}

/// A state [`Rail::restore_state`] refused: which field, and (for a pending decision)
/// which one, oldest first. The controller was left as it was.
///
/// [`Rail::restore_state`]: crate::Rail::restore_state
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StateError {
    /// The offending field.
    pub field: StateField,
    /// The pending decision it belongs to, oldest first.
    pub index: Option<u16>,
}

impl StateError {
    /// An error in a field outside the pending decisions.
    pub const fn new(field: StateField) -> Self {
        Self { field, index: None }
    }

    /// An error in pending decision `index` (oldest first).
    pub const fn at(field: StateField, index: usize) -> Self {
        let index = if index > u16::MAX as usize { u16::MAX } else { index as u16 };
        Self { field, index: Some(index) }
    }
}

impl fmt::Display for StateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid controller state: `{}`", self.field.name())?;
        if let Some(i) = self.index {
            write!(f, " of pending decision {i}")?;
        }
        write!(f, " must be {}", self.field.allowed())
    }
}

impl core::error::Error for StateError {}

/// The largest distance between two actions of `[-1, 1]^2`, `2 sqrt 2`: the bound on a
/// decision's effort (`sqrt(8)` rounds to the same `f32`).
const EFFORT_MAX: f32 = 2.0 * core::f32::consts::SQRT_2;

impl<const K: usize, const D: usize> RailState<K, D> {
    /// The state right after construction: no ticks, no authority, the bandit's prior.
    pub(crate) fn fresh(bandit: &BanditConfig<K>) -> Self {
        Self {
            tick: 0,
            ema: Ema::new(),
            alpha: 0.0,
            bandit: BanditState::new(bandit),
            pending: Deque::new(),
            takeover: false,
        }
    }

    /// Ticks run so far.
    pub fn tick(&self) -> u32 {
        self.tick
    }
    /// Current smoothed IRS.
    pub fn irs_ema(&self) -> f32 {
        self.ema.value()
    }
    /// Authority of the last tick.
    pub fn alpha(&self) -> f32 {
        self.alpha
    }
    /// The bandit.
    pub fn bandit(&self) -> &BanditState<K> {
        &self.bandit
    }
    /// Decisions still waiting for feedback, oldest first.
    pub fn pending(&self) -> impl Iterator<Item = &Pending> {
        self.pending.iter()
    }
    /// Whether this state is one a controller with bandit configuration `cfg` and `K`
    /// arms can be in (see [`StateField::allowed`]); the first violation found.
    pub(crate) fn check(&self, cfg: &BanditConfig<K>) -> Result<(), StateError> {
        let unit = |x: f32| (0.0..=1.0).contains(&x);
        let ema = self.ema.value();
        if !unit(ema) || (!self.ema.primed() && ema != 0.0) {
            return Err(StateError::new(StateField::Ema));
        }
        if !unit(self.alpha) {
            return Err(StateError::new(StateField::Alpha));
        }
        self.bandit.check(cfg)?;
        // Ages (ticks since the decision) strictly fall from the oldest to the newest: the
        // ring holds at most one decision per tick, in the order they were taken.
        let mut older_age: Option<u32> = None;
        for (i, p) in self.pending.iter().enumerate() {
            if usize::from(p.arm) >= K {
                return Err(StateError::at(StateField::PendingArm, i));
            }
            if !p.context.iter().all(|c| unit(*c)) {
                return Err(StateError::at(StateField::PendingContext, i));
            }
            if !(p.effort >= 0.0 && p.effort <= EFFORT_MAX) {
                return Err(StateError::at(StateField::PendingEffort, i));
            }
            let age = self.tick.wrapping_sub(p.tick);
            if older_age.is_some_and(|older| age >= older) {
                return Err(StateError::at(StateField::PendingTick, i));
            }
            older_age = Some(age);
        }
        Ok(())
    }

    /// A human took over since the last [`Rail::feedback`](crate::Rail::feedback): the
    /// next call fails every pending decision.
    pub fn takeover_latched(&self) -> bool {
        self.takeover
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Action, CueInputs, Rail, RailConfig, StepInput, Threat};

    /// A controller some way into a risky drive: engaged decisions pending, EMA and
    /// authority up, the bandit moved.
    fn driven() -> Rail {
        let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
        let cues = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..CueInputs::clear(10.0) };
        for _ in 0..40 {
            rail.step(&StepInput { cues, action: Action::new(0.2, 0.8), human: None });
            rail.feedback(false);
        }
        assert!(rail.state().pending().count() > 3 && rail.state().bandit().updates() > 0);
        rail
    }

    fn refused(state: RailState, field: StateField, index: Option<u16>) {
        let mut rail = driven();
        let before = rail.state().clone();
        let err = rail.restore_state(state).unwrap_err();
        assert_eq!((err.field, err.index), (field, index));
        // Left as it was.
        assert_eq!(rail.state().tick(), before.tick());
        assert_eq!(rail.state().bandit(), before.bandit());
        assert!(rail.state().pending().eq(before.pending()));
    }

    #[test]
    fn a_reachable_state_is_accepted() {
        let rail = driven();
        let mut fresh: Rail = Rail::new(RailConfig::default()).unwrap();
        fresh.restore_state(rail.state().clone()).unwrap();
        let empty: Rail = Rail::new(RailConfig::default()).unwrap();
        fresh.restore_state(empty.state().clone()).unwrap();
    }

    #[test]
    fn ema_and_alpha_out_of_range_are_refused() {
        let good = driven().state().clone();
        let mut s = good.clone();
        s.alpha = 1.5;
        refused(s, StateField::Alpha, None);
        let mut s = good.clone();
        s.alpha = f32::NAN;
        refused(s, StateField::Alpha, None);
        let mut s = good.clone();
        s.ema.update(-0.25, 1.0);
        refused(s, StateField::Ema, None);
        let mut s = good.clone();
        s.ema = Ema::new();
        assert!(s.check(&BanditConfig::standard()).is_ok(), "a fresh EMA is fine");
    }

    #[test]
    fn bad_pending_decisions_are_refused_with_their_index() {
        let good = driven().state().clone();
        let edit = |i: usize, f: &dyn Fn(&mut Pending)| {
            let mut s = good.clone();
            if let Some(p) = s.pending.iter_mut().nth(i) {
                f(p);
            }
            s
        };
        refused(edit(1, &|p| p.arm = 9), StateField::PendingArm, Some(1));
        refused(edit(2, &|p| p.context[1] = 1.25), StateField::PendingContext, Some(2));
        refused(edit(0, &|p| p.context[0] = f32::NAN), StateField::PendingContext, Some(0));
        refused(edit(0, &|p| p.effort = -0.5), StateField::PendingEffort, Some(0));
        refused(edit(0, &|p| p.effort = 3.0), StateField::PendingEffort, Some(0));
        assert!(edit(0, &|p| p.effort = EFFORT_MAX).check(&BanditConfig::standard()).is_ok());
        // The newest decision is taken after the state's tick: its age wraps around to
        // the oldest, out of order.
        let last = good.pending.len() - 1;
        refused(edit(last, &|p| p.tick = good.tick + 1), StateField::PendingTick, Some(last as u16));
        // Two decisions in one tick.
        refused(edit(1, &|p| p.tick -= 1), StateField::PendingTick, Some(1));
    }

    #[test]
    fn the_bandit_is_checked_against_the_configuration() {
        let good = driven().state().clone();
        // A configuration whose bound the learned parameters exceed, and whose initial
        // temperature the state's is above.
        let mut cfg = BanditConfig::standard();
        cfg.theta_max = 1.0;
        cfg.theta0 = [[0.0; 3]; 9];
        assert_eq!(good.check(&cfg).unwrap_err(), StateError::new(StateField::BanditTheta));
        let mut cfg = BanditConfig::standard();
        cfg.temperature = 0.5;
        assert_eq!(good.check(&cfg).unwrap_err(), StateError::new(StateField::BanditTemperature));
        let mut cfg = BanditConfig::standard();
        cfg.temperature_min = 0.9999;
        assert_eq!(good.check(&cfg).unwrap_err(), StateError::new(StateField::BanditTemperature));
        assert!(good.check(&BanditConfig::standard()).is_ok());
    }

    #[test]
    fn the_message_names_field_index_and_rule() {
        let e = StateError::at(StateField::PendingArm, 3);
        assert_eq!(
            std::format!("{e}"),
            "invalid controller state: `pending.arm` of pending decision 3 must be an arm index below K"
        );
        let e = StateError::new(StateField::Alpha);
        assert_eq!(std::format!("{e}"), "invalid controller state: `alpha` must be in [0, 1]");
    }
}
