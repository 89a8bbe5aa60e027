//! Weighted Noisy-OR fusion of the cue vector into the Intrusion Risk Score.
//!
//! `IRS = 1 - prod_i (1 - w_i r_i)`: the probability that at least one cue signals
//! danger when cue `i` fires independently with probability `w_i r_i`. One confident cue
//! is enough to raise it; several weak ones compound.

use crate::cue::Cue;

/// The fused score and the cue that contributes most.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Irs {
    /// Intrusion Risk Score in `[0, 1]`.
    pub value: f32,
    /// Dominant cue `i* = argmax_i w_i r_i` (the first one on ties).
    pub dominant: Cue,
}

/// Noisy-OR of risks `r` (each in `[0, 1]`) under weights `w` (each in `[0, 1]`).
///
/// Inputs outside `[0, 1]` (or NaN) are treated as `1`, the fail-safe end: a cue whose
/// reading cannot be trusted counts as firing.
#[inline]
pub fn noisy_or(w: &[f32; 3], r: &[f32; 3]) -> Irs {
    let mut keep = 1.0f32;
    let mut best = -1.0f32;
    let mut dominant = Cue::Curvature;
    for (i, (wi, ri)) in w.iter().zip(r).enumerate() {
        let wi = crate::math::unit(*wi, 1.0);
        let ri = crate::math::unit(*ri, 1.0);
        let p = wi * ri;
        keep *= 1.0 - p;
        if p > best {
            best = p;
            dominant = Cue::from_index(i).unwrap_or(Cue::Curvature);
        }
    }
    // 1 - keep can round a hair below the largest term; the bound IRS >= max_i w_i r_i
    // is part of the contract, so enforce it.
    let mut value = crate::math::unit(1.0 - keep, 1.0);
    if value < best {
        value = best;
    }
    Irs { value, dominant }
}

/// The largest IRS reachable with weights `w`: every cue at 1.
#[inline]
pub fn max_reachable(w: &[f32; 3]) -> f32 {
    noisy_or(w, &[1.0; 3]).value
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: [f32; 3] = [0.3, 0.4, 0.3];

    #[test]
    fn hand_computed() {
        let irs = noisy_or(&W, &[0.5, 0.5, 0.5]);
        // 1 - 0.85 * 0.8 * 0.85 = 0.422
        assert!((irs.value - 0.422).abs() < 1e-6);
        assert_eq!(irs.dominant, Cue::Ttc);
        let irs = noisy_or(&W, &[1.0, 0.2, 0.0]);
        // 1 - 0.7 * 0.92 = 0.356
        assert!((irs.value - 0.356).abs() < 1e-6);
        assert_eq!(irs.dominant, Cue::Curvature);
    }

    #[test]
    fn bounds_of_the_paper_defaults() {
        assert_eq!(noisy_or(&W, &[0.0; 3]).value, 0.0);
        assert!((max_reachable(&W) - 0.706).abs() < 1e-6);
    }

    #[test]
    fn nan_risk_counts_as_firing() {
        let irs = noisy_or(&W, &[0.0, f32::NAN, 0.0]);
        assert!((irs.value - 0.4).abs() < 1e-7);
        assert_eq!(irs.dominant, Cue::Ttc);
    }
}
