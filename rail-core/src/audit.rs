//! The per-tick audit record: everything needed to explain what the safety layer did and
//! why, in a fixed-size, copyable value.

use crate::action::Action;
use crate::cue::Cue;

bitflags::bitflags! {
    /// Reason codes of a tick, as a bit set.
    ///
    /// Input faults name the cue whose inputs were bad (that cue was then evaluated as
    /// maximal risk); action faults say what was replaced; the rest describe what the
    /// controller did.
    ///
    /// With the `serde` feature it serialises as the plain `u32` bit pattern (the audit
    /// logs' format), and a pattern with bits no flag names yet is kept as it is.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
    pub struct Flags: u32 {
        /// Curvature-cue inputs (planned curvature, yaw rate or speed) non-finite or out of range.
        const CURV_INPUT_FAULT = 1 << 0;
        /// TTC-cue inputs (gap or closing speed) non-finite or out of range.
        const TTC_INPUT_FAULT = 1 << 1;
        /// A LiDAR range non-finite or outside `[0, 1]`.
        const OOD_INPUT_FAULT = 1 << 2;
        /// The policy action had a non-finite channel; the shield's action was executed.
        const ACTION_NON_FINITE = 1 << 3;
        /// The policy action was finite but outside `[-1, 1]^2`; it was saturated.
        const ACTION_OUT_OF_RANGE = 1 << 4;
        /// The smoothed IRS exceeded the threshold `tau`.
        const ABOVE_THRESHOLD = 1 << 5;
        /// A shield was engaged (an arm was chosen and blended in).
        const SHIELD_ACTIVE = 1 << 6;
        /// The rate limiter held `alpha` back from the authority map's value.
        const RATE_LIMITED = 1 << 7;
        /// A human action overrode the controller.
        const HUMAN_OVERRIDE = 1 << 8;
        /// The human action had a non-finite channel; that channel kept the controller's value.
        const HUMAN_NON_FINITE = 1 << 9;
        /// The human action was outside `[-1, 1]^2`; it was saturated.
        const HUMAN_OUT_OF_RANGE = 1 << 10;
        /// The pending-decision ring was full: the oldest decision was dropped unscored
        /// (call `feedback` every tick to avoid it).
        const FEEDBACK_OVERFLOW = 1 << 11;
    }
}

impl Flags {
    /// Names of the flags as the audit logs write them, in bit order.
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
    pub const EMPTY: Flags = Flags::empty();

    /// The three cues' input-fault bits.
    pub const INPUT_FAULTS: Flags = Flags::CURV_INPUT_FAULT.union(Flags::TTC_INPUT_FAULT).union(Flags::OOD_INPUT_FAULT);

    /// Set `other`'s bits when `cond` holds (unlike [`Flags::set`], never clears them).
    #[inline]
    pub fn set_if(&mut self, other: Flags, cond: bool) {
        if cond {
            self.insert(other);
        }
    }

    /// Any input-fault bit is set.
    #[inline]
    pub const fn any_input_fault(self) -> bool {
        self.intersects(Self::INPUT_FAULTS)
    }

    /// The names of the set flags, as in [`Flags::NAMES`].
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES.into_iter().filter(move |(f, _)| self.contains(*f)).map(|(_, n)| n)
    }
}

// By hand rather than through bitflags' own `serde` feature, which writes human-readable
// formats as text (`"A | B"`): the audit logs keep the number.
#[cfg(feature = "serde")]
impl serde::Serialize for Flags {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u32(self.bits())
    }
}

#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for Flags {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        <u32 as serde::Deserialize>::deserialize(d).map(Flags::from_bits_retain)
    }
}

#[cfg(feature = "defmt")]
impl defmt::Format for Flags {
    fn format(&self, f: defmt::Formatter) {
        defmt::write!(f, "Flags({=u32:#x})", self.bits())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_are_the_audit_logs_bits() {
        // The log format is the number: bit i is the i-th name, twelve flags in all.
        for (i, (flag, _)) in Flags::NAMES.iter().enumerate() {
            assert_eq!(flag.bits(), 1 << i, "{flag:?}");
        }
        assert_eq!(Flags::all().bits(), 0xfff);
        assert_eq!(Flags::HUMAN_OVERRIDE.bits(), 256);
        assert_eq!(Flags::FEEDBACK_OVERFLOW.bits(), 2048);
        assert_eq!(Flags::INPUT_FAULTS.bits(), 0b111);
        assert_eq!(Flags::EMPTY, Flags::default());
    }

    #[test]
    fn set_if_sets_and_never_clears() {
        let mut f = Flags::SHIELD_ACTIVE;
        f.set_if(Flags::SHIELD_ACTIVE, false);
        f.set_if(Flags::RATE_LIMITED, false);
        assert_eq!(f, Flags::SHIELD_ACTIVE);
        f.set_if(Flags::RATE_LIMITED, true);
        assert_eq!(f, Flags::SHIELD_ACTIVE | Flags::RATE_LIMITED);
        assert!(!f.any_input_fault());
        assert!((f | Flags::TTC_INPUT_FAULT).any_input_fault());
    }

    #[test]
    fn names_in_bit_order_and_unnamed_bits_kept() {
        let f = Flags::from_bits_retain(Flags::HUMAN_OVERRIDE.bits() | Flags::CURV_INPUT_FAULT.bits() | 1 << 20);
        assert_eq!(f.names().collect::<std::vec::Vec<_>>(), ["curv_input_fault", "human_override"]);
        assert_eq!(f.bits(), 0x10_0101, "a bit from a newer log survives");
    }

    #[cfg(feature = "serde")]
    #[test]
    fn serialises_as_the_plain_bit_pattern() {
        let f = Flags::SHIELD_ACTIVE | Flags::HUMAN_OVERRIDE;
        assert_eq!(serde_json::to_string(&f).unwrap(), "320");
        assert_eq!(serde_json::from_str::<Flags>("320").unwrap(), f);
        assert_eq!(serde_json::from_str::<Flags>("4294967295").unwrap().bits(), u32::MAX);
        assert!(serde_json::from_str::<Flags>("\"SHIELD_ACTIVE\"").is_err());
    }
}
