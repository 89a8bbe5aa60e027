//! The controller's immutable, validated configuration and its typed error.

use crate::authority::AuthorityMap;
use crate::bandit::BanditConfig;
use crate::cue::{CurvatureCue, OodModel, TtcCue};
use core::fmt;

/// Why a configuration was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigErrorKind {
    /// The value is NaN or infinite.
    NonFinite,
    /// The value must be strictly positive.
    NotPositive,
    /// The value lies outside its allowed range.
    OutOfRange,
    /// The IRS weights do not sum to 1 (within 1e-4).
    NotOnSimplex,
    /// The value contradicts another field.
    Inconsistent,
}

/// A rejected configuration: which field and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `"bandit.horizon"`.
    pub field: &'static str,
    /// What is wrong with it.
    pub kind: ConfigErrorKind,
}

impl ConfigError {
    /// An error for `field`.
    pub const fn new(field: &'static str, kind: ConfigErrorKind) -> Self {
        Self { field, kind }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let why = match self.kind {
            ConfigErrorKind::NonFinite => "must be finite",
            ConfigErrorKind::NotPositive => "must be positive",
            ConfigErrorKind::OutOfRange => "is out of its allowed range",
            ConfigErrorKind::NotOnSimplex => "must be non-negative and sum to 1",
            ConfigErrorKind::Inconsistent => "contradicts another setting",
        };
        write!(f, "invalid RAIL config: `{}` {}", self.field, why)
    }
}

impl core::error::Error for ConfigError {}

/// Everything the controller needs, validated once by [`RailConfig::validate`] (which
/// [`Rail::new`](crate::Rail::new) calls); the hot loop then only saturates.
///
/// `N` is the LiDAR beam count, `K` the number of bandit arms.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RailConfig<const N: usize = 72, const K: usize = 9> {
    /// Noisy-OR weights `(w_curv, w_ttc, w_ood)`, on the simplex.
    pub weights: [f32; 3],
    /// Threshold and full-authority point of the authority map.
    pub authority: AuthorityMap,
    /// EMA smoothing factor `beta` of the IRS, in `(0, 1]`.
    pub ema_beta: f32,
    /// Largest change of `alpha` per tick, in `(0, 1]`.
    pub alpha_rate: f32,
    /// Curvature cue parameters.
    pub curvature: CurvatureCue,
    /// TTC cue parameters.
    pub ttc: TtcCue,
    /// Clean-LiDAR model of the OOD cue.
    pub ood: OodModel<N>,
    /// Shield-selection bandit.
    pub bandit: BanditConfig<K>,
}

impl<const N: usize> Default for RailConfig<N, 9> {
    /// The paper's defaults: weights `(0.3, 0.4, 0.3)`, `tau = 0.3`, the nine standard
    /// arms, and an uncalibrated isotropic OOD model (calibrate it with rail-std).
    #[inline(always)]
    fn default() -> Self {
        Self::default_with_ood(OodModel::placeholder())
    }
}

impl<const N: usize> RailConfig<N, 9> {
    /// The defaults around a given OOD model.
    #[inline(always)]
    pub(crate) fn default_with_ood(ood: OodModel<N>) -> Self {
        Self {
            weights: [0.3, 0.4, 0.3],
            authority: AuthorityMap::default(),
            ema_beta: 0.5,
            alpha_rate: 0.25,
            curvature: CurvatureCue::default(),
            ttc: TtcCue::default(),
            ood,
            bandit: BanditConfig::standard(),
        }
    }
}

impl<const N: usize, const K: usize> RailConfig<N, K> {
    /// Check every field. `shields` is the number of shields the arms may index and
    /// `ring` the capacity of the controller's pending-decision ring.
    pub fn validate(&self, shields: usize, ring: usize) -> Result<(), ConfigError> {
        use ConfigErrorKind::*;
        let e = ConfigError::new;
        let w = &self.weights;
        if !w.iter().all(|x| x.is_finite()) {
            return Err(e("weights", NonFinite));
        }
        if !w.iter().all(|x| *x >= 0.0 && *x <= 1.0) || libm::fabsf(w[0] + w[1] + w[2] - 1.0) > 1e-4 {
            return Err(e("weights", NotOnSimplex));
        }
        let a = &self.authority;
        if !(a.tau.is_finite() && a.tau >= 0.0 && a.tau < 1.0) {
            return Err(e("authority.tau", OutOfRange));
        }
        if !(a.full.is_finite() && a.full > a.tau) {
            return Err(e("authority.full", Inconsistent));
        }
        // Full authority must be reachable: the IRS can never exceed 1 - prod(1 - w_i).
        if a.full > crate::irs::max_reachable(w) {
            return Err(e("authority.full", OutOfRange));
        }
        if !(self.ema_beta > 0.0 && self.ema_beta <= 1.0) {
            return Err(e("ema_beta", OutOfRange));
        }
        if !(self.alpha_rate > 0.0 && self.alpha_rate <= 1.0) {
            return Err(e("alpha_rate", OutOfRange));
        }
        let c = &self.curvature;
        let pos = |x: f32| x.is_finite() && x > 0.0;
        if !pos(c.kappa_max) {
            return Err(e("curvature.kappa_max", NotPositive));
        }
        if !pos(c.gain) {
            return Err(e("curvature.gain", NotPositive));
        }
        if !pos(c.v_floor) {
            return Err(e("curvature.v_floor", NotPositive));
        }
        if !(pos(c.speed_max) && c.speed_max > c.v_floor) {
            return Err(e("curvature.speed_max", Inconsistent));
        }
        if !pos(c.kappa_plan_max) {
            return Err(e("curvature.kappa_plan_max", NotPositive));
        }
        if !pos(c.yaw_rate_max) {
            return Err(e("curvature.yaw_rate_max", NotPositive));
        }
        let t = &self.ttc;
        if !pos(t.tau) {
            return Err(e("ttc.tau", NotPositive));
        }
        if !pos(t.eps) {
            return Err(e("ttc.eps", NotPositive));
        }
        if !pos(t.gap_max) {
            return Err(e("ttc.gap_max", NotPositive));
        }
        if !pos(t.closing_speed_max) {
            return Err(e("ttc.closing_speed_max", NotPositive));
        }
        // The OOD model validates itself at construction; its fields are private.
        self.bandit.validate(shields, ring)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_the_papers() {
        let c = RailConfig::<72>::default();
        assert_eq!(c.weights, [0.3, 0.4, 0.3]);
        assert_eq!(c.authority.tau, 0.3);
        assert_eq!(c.validate(3, 64), Ok(()));
    }

    #[test]
    fn rejects_each_bad_field() {
        let ok = RailConfig::<8>::default();
        let cases: [(fn(&mut RailConfig<8>), &str); 10] = [
            (|c| c.weights = [0.5, 0.5, 0.5], "weights"),
            (|c| c.weights = [f32::NAN, 0.5, 0.5], "weights"),
            (|c| c.weights = [-0.2, 0.6, 0.6], "weights"),
            (|c| c.authority.full = 0.8, "authority.full"),
            (|c| c.authority.full = 0.2, "authority.full"),
            (|c| c.ema_beta = 0.0, "ema_beta"),
            (|c| c.alpha_rate = 2.0, "alpha_rate"),
            (|c| c.curvature.kappa_max = -1.0, "curvature.kappa_max"),
            (|c| c.ttc.tau = f32::INFINITY, "ttc.tau"),
            (|c| c.bandit.horizon = 0, "bandit.horizon"),
        ];
        for (break_it, field) in cases {
            let mut c = ok.clone();
            break_it(&mut c);
            let err = c.validate(3, 64).unwrap_err();
            assert_eq!(err.field, field);
        }
    }

    #[test]
    fn error_message_names_the_field() {
        extern crate std;
        use std::string::ToString;
        let e = ConfigError::new("ttc.tau", ConfigErrorKind::NotPositive);
        assert_eq!(e.to_string(), "invalid RAIL config: `ttc.tau` must be positive");
    }
}
