//! From a noisy IRS to a smooth, bounded authority `alpha_t`: EMA smoothing, a monotone
//! authority map and a rate limiter.

/// Exponential moving average of the IRS: `m_t = m_{t-1} + beta (x_t - m_{t-1})`.
///
/// The first sample initialises the average, so a controller that boots into a risky
/// situation does not spend several ticks warming up from zero.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Ema {
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    value: f32,
    primed: bool,
}

impl Ema {
    /// A fresh average that takes its first sample as is.
    pub const fn new() -> Self {
        Self { value: 0.0, primed: false }
    }

    /// Feed one sample with smoothing factor `beta` in `(0, 1]`; returns the new average.
    #[inline]
    pub fn update(&mut self, x: f32, beta: f32) -> f32 {
        self.value = if self.primed { self.value + beta * (x - self.value) } else { x };
        self.primed = true;
        self.value
    }

    /// The current average (0 before the first sample).
    pub fn value(&self) -> f32 {
        self.value
    }

    /// Whether a sample has been taken (the next one is then smoothed, not taken as is).
    pub fn primed(&self) -> bool {
        self.primed
    }
}

/// Move `prev` toward `target` by at most `max_step`.
#[inline]
pub fn rate_limit(prev: f32, target: f32, max_step: f32) -> f32 {
    let lo = prev - max_step;
    let hi = prev + max_step;
    if target > hi {
        hi
    } else if target < lo {
        lo
    } else {
        target
    }
}

/// The monotone authority map `alpha(IRS)`.
///
/// Zero up to the threshold `tau`, one from `full` on, and a smoothstep
/// `3 s^2 - 2 s^3` of `s = (IRS - tau) / (full - tau)` in between: continuous,
/// non-decreasing, with zero slope at both ends so authority neither jumps in at the
/// threshold nor slams into saturation. `full` must lie inside the reachable IRS range
/// (checked by the config), so full authority is reachable.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct AuthorityMap {
    /// Threshold `tau`: no authority at or below it.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub tau: f32,
    /// IRS at which authority reaches 1.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub full: f32,
}

impl Default for AuthorityMap {
    fn default() -> Self {
        Self { tau: 0.3, full: 0.6 }
    }
}

impl AuthorityMap {
    /// Authority for a (smoothed) IRS; a NaN IRS gives full authority.
    #[inline]
    pub fn alpha(&self, irs: f32) -> f32 {
        if irs <= self.tau {
            return 0.0;
        }
        if !(irs < self.full) {
            return 1.0;
        }
        let s = (irs - self.tau) / (self.full - self.tau);
        let a = s * s * (3.0 - 2.0 * s);
        crate::math::unit(a, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ema_hand_computed() {
        let mut e = Ema::new();
        assert_eq!(e.update(0.4, 0.5), 0.4);
        assert!((e.update(0.0, 0.5) - 0.2).abs() < 1e-7);
        assert!((e.update(1.0, 0.25) - 0.4).abs() < 1e-7);
    }

    #[test]
    fn rate_limit_hand_computed() {
        assert_eq!(rate_limit(0.0, 1.0, 0.2), 0.2);
        assert_eq!(rate_limit(0.5, 0.0, 0.2), 0.3);
        assert_eq!(rate_limit(0.5, 0.6, 0.2), 0.6);
    }

    #[test]
    fn authority_map_values() {
        let m = AuthorityMap { tau: 0.3, full: 0.6 };
        assert_eq!(m.alpha(0.0), 0.0);
        assert_eq!(m.alpha(0.3), 0.0);
        assert!((m.alpha(0.45) - 0.5).abs() < 1e-6);
        // s = 0.25: 3/16 - 2/64 = 0.15625
        assert!((m.alpha(0.375) - 0.15625).abs() < 1e-6);
        assert_eq!(m.alpha(0.6), 1.0);
        assert_eq!(m.alpha(0.706), 1.0);
        assert_eq!(m.alpha(f32::NAN), 1.0);
    }
}
