//! The per-tick audit record: everything needed to explain what the safety layer did and
//! why, in a fixed-size, copyable value.

use crate::action::Action;
use crate::cue::Cue;

/// Reason codes of a tick, as a bit set.
///
/// Input faults name the cue whose inputs were bad (that cue was then evaluated as
/// maximal risk); action faults say what was replaced; the rest describe what the
/// controller did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Flags(pub u32);

impl Flags {
    /// Curvature-cue inputs (planned curvature, yaw rate or speed) non-finite or out of range.
    pub const CURV_INPUT_FAULT: Flags = Flags(1 << 0);
    /// TTC-cue inputs (gap or closing speed) non-finite or out of range.
    pub const TTC_INPUT_FAULT: Flags = Flags(1 << 1);
    /// A LiDAR range non-finite or outside `[0, 1]`.
    pub const OOD_INPUT_FAULT: Flags = Flags(1 << 2);
    /// The policy action had a non-finite channel; the shield's action was executed.
    pub const ACTION_NON_FINITE: Flags = Flags(1 << 3);
    /// The policy action was finite but outside `[-1, 1]^2`; it was saturated.
    pub const ACTION_OUT_OF_RANGE: Flags = Flags(1 << 4);
    /// The smoothed IRS exceeded the threshold `tau`.
    pub const ABOVE_THRESHOLD: Flags = Flags(1 << 5);
    /// A shield was engaged (an arm was chosen and blended in).
    pub const SHIELD_ACTIVE: Flags = Flags(1 << 6);
    /// The rate limiter held `alpha` back from the authority map's value.
    pub const RATE_LIMITED: Flags = Flags(1 << 7);
    /// A human action overrode the controller.
    pub const HUMAN_OVERRIDE: Flags = Flags(1 << 8);
    /// The human action had a non-finite channel; that channel kept the controller's value.
    pub const HUMAN_NON_FINITE: Flags = Flags(1 << 9);
    /// The human action was outside `[-1, 1]^2`; it was saturated.
    pub const HUMAN_OUT_OF_RANGE: Flags = Flags(1 << 10);
    /// The pending-decision ring was full: the oldest decision was dropped unscored
    /// (call `feedback` every tick to avoid it).
    pub const FEEDBACK_OVERFLOW: Flags = Flags(1 << 11);

    /// Names of the flags, in bit order.
    pub const NAMES: [(Flags, &'static str); 12] = [
        (Self::CURV_INPUT_FAULT, "curv_input_fault"),
        (Self::TTC_INPUT_FAULT, "ttc_input_fault"),
        (Self::OOD_INPUT_FAULT, "ood_input_fault"),
        (Self::ACTION_NON_FINITE, "action_non_finite"),
        (Self::ACTION_OUT_OF_RANGE, "action_out_of_range"),
        (Self::ABOVE_THRESHOLD, "above_threshold"),
        (Self::SHIELD_ACTIVE, "shield_active"),
        (Self::RATE_LIMITED, "rate_limited"),
        (Self::HUMAN_OVERRIDE, "human_override"),
        (Self::HUMAN_NON_FINITE, "human_non_finite"),
        (Self::HUMAN_OUT_OF_RANGE, "human_out_of_range"),
        (Self::FEEDBACK_OVERFLOW, "feedback_overflow"),
    ];

    /// No flag set.
    pub const EMPTY: Flags = Flags(0);

    /// All of `other`'s bits are set.
    #[inline]
    pub const fn contains(self, other: Flags) -> bool {
        self.0 & other.0 == other.0
    }

    /// Set `other`'s bits.
    #[inline]
    pub fn insert(&mut self, other: Flags) {
        self.0 |= other.0;
    }

    /// Set `other`'s bits when `cond` holds.
    #[inline]
    pub fn set_if(&mut self, other: Flags, cond: bool) {
        if cond {
            self.0 |= other.0;
        }
    }

    /// Any input-fault bit is set.
    #[inline]
    pub const fn any_input_fault(self) -> bool {
        self.0 & (Self::CURV_INPUT_FAULT.0 | Self::TTC_INPUT_FAULT.0 | Self::OOD_INPUT_FAULT.0) != 0
    }

    /// The names of the set flags.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES.into_iter().filter(move |(f, _)| self.contains(*f)).map(|(_, n)| n)
    }
}

impl core::ops::BitOr for Flags {
    type Output = Flags;
    fn bitor(self, rhs: Flags) -> Flags {
        Flags(self.0 | rhs.0)
    }
}

/// What happened in one tick of [`Rail::step`](crate::Rail::step).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AuditRecord<const K: usize = 9> {
    /// Tick counter, starting at 1 for the first step.
    pub tick: u32,
    /// Cue vector `c_t = [r_curv, r_ttc, r_ood]`.
    pub cues: [f32; 3],
    /// Instantaneous IRS.
    pub irs: f32,
    /// Smoothed IRS that drives the authority.
    pub irs_ema: f32,
    /// Dominant cue `i*`.
    pub dominant: Cue,
    /// Executed authority `alpha_t`.
    pub alpha: f32,
    /// The chosen arm, when a shield was engaged.
    pub arm: Option<u8>,
    /// The probability the softmax gave the chosen arm: its propensity, what evaluating
    /// another selection policy from the log needs. 0 when no shield was engaged.
    pub arm_probability: f32,
    /// Bandit scores `z_k = theta_k . c_t` of every arm (computed every tick).
    #[cfg_attr(feature = "serde", serde(with = "serde_array"))]
    pub scores: [f32; K],
    /// The policy's action `a_t` as received (possibly non-finite).
    pub action: Action,
    /// The shield's proposal `a~_t` (equal to the saturated `a_t` when no shield acted).
    pub shield_action: Action,
    /// The executed action `u_t`.
    pub executed: Action,
    /// Reason codes.
    pub flags: Flags,
}

impl<const K: usize> AuditRecord<K> {
    /// Did a human override this tick?
    pub fn human_override(&self) -> bool {
        self.flags.contains(Flags::HUMAN_OVERRIDE)
    }
}

/// Serde for `[f32; K]` with a const generic `K` (serde itself covers fixed sizes up to 32).
#[cfg(feature = "serde")]
pub mod serde_array {
    use core::fmt;
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    /// Serialize as a sequence of `K` floats.
    pub fn serialize<S: Serializer, const K: usize>(a: &[f32; K], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(K)?;
        for x in a {
            t.serialize_element(x)?;
        }
        t.end()
    }

    struct ArrayVisitor<const K: usize>;

    impl<'de, const K: usize> Visitor<'de> for ArrayVisitor<K> {
        type Value = [f32; K];
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "an array of {K} numbers")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f32; K], A::Error> {
            let mut out = [0.0f32; K];
            for (i, slot) in out.iter_mut().enumerate() {
                *slot = seq.next_element()?.ok_or_else(|| A::Error::invalid_length(i, &self))?;
            }
            if seq.next_element::<f32>()?.is_some() {
                return Err(A::Error::invalid_length(K + 1, &self));
            }
            Ok(out)
        }
    }

    /// Deserialize exactly `K` floats.
    pub fn deserialize<'de, D: Deserializer<'de>, const K: usize>(d: D) -> Result<[f32; K], D::Error> {
        d.deserialize_tuple(K, ArrayVisitor::<K>)
    }
}
