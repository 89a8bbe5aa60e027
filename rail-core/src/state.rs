//! The controller's mutable state, kept apart from its validated configuration.

use crate::authority::Ema;
use crate::bandit::{BanditConfig, BanditState};
use heapless::Deque;

/// Default capacity of the pending-decision ring (bounds the feedback horizon).
pub const DEFAULT_RING: usize = 64;

/// One engaged decision waiting for its delayed feedback.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pending {
    /// Tick the decision was taken at.
    pub tick: u32,
    /// The arm chosen.
    pub arm: u8,
    /// The context `c_t` it was chosen in.
    pub context: [f32; 3],
    /// Effort `|a~_t - a_t|`.
    pub effort: f32,
}

/// The controller's mutable state, separate from its validated configuration.
#[derive(Clone, Debug)]
pub struct RailState<const K: usize = 9, const D: usize = DEFAULT_RING> {
    pub(crate) tick: u32,
    pub(crate) ema: Ema,
    pub(crate) alpha: f32,
    pub(crate) bandit: BanditState<K>,
    pub(crate) pending: Deque<Pending, D>,
    pub(crate) takeover: bool,
}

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
    /// A human took over since the last [`Rail::feedback`](crate::Rail::feedback): the
    /// next call fails every pending decision.
    pub fn takeover_latched(&self) -> bool {
        self.takeover
    }
}
