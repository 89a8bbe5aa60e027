//! Time-to-collision cue: how much reaction time is left before contact?
//!
//! `r_ttc = exp(-d / (tau_ttc * max(v_close, eps)))`: 1 at contact, `e^-1` when the
//! time to collision equals `tau_ttc`, decaying smoothly as time grows. An opening gap
//! (`v_close <= 0`) is evaluated at `eps`, which makes the risk vanish unless the
//! object is touching.

use super::CueReading;
use crate::inputs::Threat;

/// Validated parameters of the TTC cue.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct TtcCue {
    /// Time scale `tau_ttc`, seconds.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub tau: f32,
    /// Closing-speed floor `eps`, m/s (`> 0`).
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub eps: f32,
    /// Largest credible gap, m; a reading beyond it is a perception fault (a clear path
    /// is reported as no threat at all).
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub gap_max: f32,
    /// Largest credible |closing speed|, m/s.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub closing_speed_max: f32,
}

impl Default for TtcCue {
    fn default() -> Self {
        Self { tau: 2.0, eps: 0.1, gap_max: 500.0, closing_speed_max: 100.0 }
    }
}

impl TtcCue {
    /// Risk of the most threatening object; a clear path (`None`) is zero risk.
    #[inline]
    pub fn evaluate(&self, threat: Option<&Threat>) -> CueReading {
        let Some(t) = threat else {
            return CueReading { risk: 0.0, fault: false };
        };
        if !(t.gap >= 0.0 && t.gap <= self.gap_max) || !(libm::fabsf(t.closing_speed) <= self.closing_speed_max) {
            return CueReading::FAULT;
        }
        let v = if t.closing_speed > self.eps { t.closing_speed } else { self.eps };
        CueReading::ok(crate::math::exp(-t.gap / (self.tau * v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clear_path_is_zero() {
        assert_eq!(TtcCue::default().evaluate(None), CueReading { risk: 0.0, fault: false });
    }

    #[test]
    fn ttc_equal_to_tau_gives_inverse_e() {
        let c = TtcCue { tau: 2.0, ..TtcCue::default() };
        // gap 20 m closing at 5 m/s: TTC 4 s = 2 tau -> e^-2
        let r = c.evaluate(Some(&Threat { gap: 20.0, closing_speed: 5.0 }));
        assert!((r.risk - libm::expf(-2.0)).abs() < 1e-7);
        let r = c.evaluate(Some(&Threat { gap: 10.0, closing_speed: 5.0 }));
        assert!((r.risk - 0.367_879_45).abs() < 1e-6);
    }

    #[test]
    fn contact_is_one_and_opening_gap_is_small() {
        let c = TtcCue::default();
        assert_eq!(c.evaluate(Some(&Threat { gap: 0.0, closing_speed: 3.0 })).risk, 1.0);
        let r = c.evaluate(Some(&Threat { gap: 10.0, closing_speed: -3.0 })).risk;
        // evaluated at eps = 0.1: exp(-10 / 0.2) ~ 2e-22
        assert!(r < 1e-20);
    }

    #[test]
    fn faults_are_maximal_risk() {
        let c = TtcCue::default();
        for (g, v) in [
            (f32::NAN, 1.0),
            (-1.0, 1.0),
            (f32::INFINITY, 1.0),
            (1e9, 1.0),
            (5.0, f32::NAN),
            (5.0, f32::NEG_INFINITY),
            (5.0, 1e6),
        ] {
            assert_eq!(c.evaluate(Some(&Threat { gap: g, closing_speed: v })), CueReading::FAULT);
        }
    }
}
