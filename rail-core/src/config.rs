//! The controller's immutable, validated configuration and its typed error.

use crate::authority::AuthorityMap;
use crate::bandit::BanditConfig;
use crate::cue::{CurvatureCue, OodModel, TtcCue};
use core::ffi::CStr;
use core::fmt;

/// Why a configuration was rejected (the C ABI's `RailConfigErrorKind`).
///
/// cbindgen:prefix-with-name
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigErrorKind {
    /// The value is NaN or infinite.
    NonFinite = 1,
    /// The value must be strictly positive.
    NotPositive = 2,
    /// The value lies outside its allowed range.
    OutOfRange = 3,
    /// The IRS weights do not sum to 1 (within 1e-4).
    NotOnSimplex = 4,
    /// The value contradicts another field.
    Inconsistent = 5,
}

/// Every configuration field rail-core validates, and the one place that says its dotted
/// name and what it allows (used by [`RailConfig::validate`], by [`ConfigError`]'s
/// message, by rail-std's file errors and by the C ABI, whose `RailConfigField` this is).
///
/// cbindgen:prefix-with-name
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigField {
    /// Noisy-OR weights. `weights`.
    Weights = 1,
    /// Authority threshold. `authority.tau`.
    AuthorityTau = 2,
    /// IRS of full authority. `authority.full`.
    AuthorityFull = 3,
    /// EMA factor of the IRS. `ema_beta`.
    EmaBeta = 4,
    /// Largest change of the authority per tick. `alpha_rate`.
    AlphaRate = 5,
    /// Normalising curvature. `curvature.kappa_max`.
    CurvatureKappaMax = 6,
    /// Logistic gain of the curvature cue. `curvature.gain`.
    CurvatureGain = 7,
    /// Speed floor of the curvature cue. `curvature.v_floor`.
    CurvatureVFloor = 8,
    /// Largest credible speed. `curvature.speed_max`.
    CurvatureSpeedMax = 9,
    /// Largest credible planned curvature. `curvature.kappa_plan_max`.
    CurvatureKappaPlanMax = 10,
    /// Largest credible yaw rate. `curvature.yaw_rate_max`.
    CurvatureYawRateMax = 11,
    /// Time scale of the TTC cue. `ttc.tau`.
    TtcTau = 12,
    /// Closing-speed floor of the TTC cue. `ttc.eps`.
    TtcEps = 13,
    /// Largest credible gap. `ttc.gap_max`.
    TtcGapMax = 14,
    /// Largest credible closing speed. `ttc.closing_speed_max`.
    TtcClosingSpeedMax = 15,
    /// Clean-scan mean of the OOD model. `ood.mean`.
    OodMean = 16,
    /// Whitening factor of the OOD model. `ood.whitening`.
    OodWhitening = 17,
    /// Centre of the Mahalanobis distance. `ood.mu_m`.
    OodMuM = 18,
    /// Scale of the Mahalanobis distance. `ood.delta_m`.
    OodDeltaM = 19,
    /// Tolerance around [0, 1] of a range reading. `ood.range_tolerance`.
    OodRangeTolerance = 20,
    /// The bandit's arms. `bandit.arms`.
    BanditArms = 21,
    /// An arm's shield. `bandit.arms.shield`.
    BanditArmsShield = 22,
    /// An arm's gain. `bandit.arms.gain`.
    BanditArmsGain = 23,
    /// The bandit's initial parameters. `bandit.theta0`.
    BanditTheta0 = 24,
    /// Learning rate. `bandit.learning_rate`.
    BanditLearningRate = 25,
    /// Feedback baseline. `bandit.baseline`.
    BanditBaseline = 26,
    /// Bound on the parameters. `bandit.theta_max`.
    BanditThetaMax = 27,
    /// Initial temperature. `bandit.temperature`.
    BanditTemperature = 28,
    /// Temperature floor. `bandit.temperature_min`.
    BanditTemperatureMin = 29,
    /// Temperature factor per update. `bandit.temperature_decay`.
    BanditTemperatureDecay = 30,
    /// Effort penalty. `bandit.effort_penalty`.
    BanditEffortPenalty = 31,
    /// Feedback horizon. `bandit.horizon`.
    BanditHorizon = 32,
    /// Steering guard's wheelbase. `shields.steering_guard.wheelbase`.
    ShieldsSteeringGuardWheelbase = 33,
    /// Steering guard's full-command angle. `shields.steering_guard.max_steer`.
    ShieldsSteeringGuardMaxSteer = 34,
    /// Speed cap at gain 0. `shields.speed_cap.v_high`.
    ShieldsSpeedCapVHigh = 35,
    /// Speed cap at gain 1. `shields.speed_cap.v_low`.
    ShieldsSpeedCapVLow = 36,
    /// Speed cap's proportional gain. `shields.speed_cap.k_p`.
    ShieldsSpeedCapKP = 37,
    /// Beam count of the OOD model. `ood.beams`.
    OodBeams = 38,
    /// Standard deviation of an isotropic OOD model. `ood.std`.
    OodStd = 39,
}

impl ConfigField {
    /// Every field, in code order.
    pub const ALL: [ConfigField; 39] = {
        use ConfigField::*;
        [
            Weights,
            AuthorityTau,
            AuthorityFull,
            EmaBeta,
            AlphaRate,
            CurvatureKappaMax,
            CurvatureGain,
            CurvatureVFloor,
            CurvatureSpeedMax,
            CurvatureKappaPlanMax,
            CurvatureYawRateMax,
            TtcTau,
            TtcEps,
            TtcGapMax,
            TtcClosingSpeedMax,
            OodMean,
            OodWhitening,
            OodMuM,
            OodDeltaM,
            OodRangeTolerance,
            BanditArms,
            BanditArmsShield,
            BanditArmsGain,
            BanditTheta0,
            BanditLearningRate,
            BanditBaseline,
            BanditThetaMax,
            BanditTemperature,
            BanditTemperatureMin,
            BanditTemperatureDecay,
            BanditEffortPenalty,
            BanditHorizon,
            ShieldsSteeringGuardWheelbase,
            ShieldsSteeringGuardMaxSteer,
            ShieldsSpeedCapVHigh,
            ShieldsSpeedCapVLow,
            ShieldsSpeedCapKP,
            OodBeams,
            OodStd,
        ]
    };

    /// `(dotted name, what the value must be)`: the whole table.
    const fn spec(self) -> (&'static CStr, &'static CStr) {
        use ConfigField::*;
        match self {
            Weights => (c"weights", c"finite, each in [0, 1], summing to 1 (within 1e-4)"),
            AuthorityTau => (c"authority.tau", c"in [0, 1)"),
            AuthorityFull => (
                c"authority.full",
                c"greater than `authority.tau` and at most the largest reachable IRS 1 - prod(1 - w_i)",
            ),
            EmaBeta => (c"ema_beta", c"in (0, 1]"),
            AlphaRate => (c"alpha_rate", c"in (0, 1]"),
            CurvatureKappaMax => (c"curvature.kappa_max", c"finite and > 0"),
            CurvatureGain => (c"curvature.gain", c"finite and > 0"),
            CurvatureVFloor => (c"curvature.v_floor", c"finite and > 0"),
            CurvatureSpeedMax => (c"curvature.speed_max", c"finite and greater than `curvature.v_floor`"),
            CurvatureKappaPlanMax => (c"curvature.kappa_plan_max", c"finite and > 0"),
            CurvatureYawRateMax => (c"curvature.yaw_rate_max", c"finite and > 0"),
            TtcTau => (c"ttc.tau", c"finite and > 0"),
            TtcEps => (c"ttc.eps", c"finite and > 0"),
            TtcGapMax => (c"ttc.gap_max", c"finite and > 0"),
            TtcClosingSpeedMax => (c"ttc.closing_speed_max", c"finite and > 0"),
            OodMean => (c"ood.mean", c"finite"),
            OodWhitening => (
                c"ood.whitening",
                c"finite with a positive diagonal (the factor L^-1 of a positive-definite covariance)",
            ),
            OodMuM => (c"ood.mu_m", c"finite"),
            OodDeltaM => (c"ood.delta_m", c"finite and > 0, with 1 / delta_m finite"),
            OodRangeTolerance => (c"ood.range_tolerance", c"in [0, 0.5]"),
            BanditArms => (c"bandit.arms", c"1 to 255 arms"),
            BanditArmsShield => {
                (c"bandit.arms.shield", c"the index of a shield of the set (0..=2 or a name for the standard shields)")
            }
            BanditArmsGain => (c"bandit.arms.gain", c"in [0, 1]"),
            BanditTheta0 => (c"bandit.theta0", c"finite with every |entry| <= `bandit.theta_max`"),
            BanditLearningRate => (c"bandit.learning_rate", c"in [0, 10]"),
            BanditBaseline => (c"bandit.baseline", c"in [-10, 10]"),
            BanditThetaMax => (c"bandit.theta_max", c"finite and > 0"),
            BanditTemperature => (c"bandit.temperature", c"in [`bandit.temperature_min`, 1000]"),
            BanditTemperatureMin => (c"bandit.temperature_min", c"finite and at least 0.001"),
            BanditTemperatureDecay => (c"bandit.temperature_decay", c"in (0, 1]"),
            BanditEffortPenalty => (c"bandit.effort_penalty", c"in [0, 10]"),
            BanditHorizon => (c"bandit.horizon", c"in 1..=D, D the capacity of the pending-decision ring"),
            ShieldsSteeringGuardWheelbase => (c"shields.steering_guard.wheelbase", c"finite and > 0"),
            ShieldsSteeringGuardMaxSteer => (c"shields.steering_guard.max_steer", c"finite and > 0"),
            ShieldsSpeedCapVHigh => (c"shields.speed_cap.v_high", c"finite and at least `shields.speed_cap.v_low`"),
            ShieldsSpeedCapVLow => (c"shields.speed_cap.v_low", c"finite and >= 0"),
            ShieldsSpeedCapKP => (c"shields.speed_cap.k_p", c"finite and > 0"),
            OodBeams => (c"ood.beams", c"at least 1 (the beam count N)"),
            OodStd => (c"ood.std", c"finite and > 0"),
        }
    }

    /// The dotted name, e.g. `"bandit.horizon"`.
    pub const fn name(self) -> &'static str {
        text(self.spec().0)
    }

    /// What the value must be, completing "must be ...", e.g. `"in (0, 1]"`.
    pub const fn allowed(self) -> &'static str {
        text(self.spec().1)
    }

    /// [`ConfigField::name`], NUL-terminated (for the C ABI).
    pub const fn name_c(self) -> &'static CStr {
        self.spec().0
    }

    /// [`ConfigField::allowed`], NUL-terminated (for the C ABI).
    pub const fn allowed_c(self) -> &'static CStr {
        self.spec().1
    }

    /// The field of a dotted name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|f| f.name() == name)
    }

    /// The field of a code (its `i32` value).
    pub fn from_code(code: i32) -> Option<Self> {
        Self::ALL.iter().copied().find(|f| *f as i32 == code)
    }
}

/// The table's texts are ASCII literals, so this never takes the empty fallback.
const fn text(c: &'static CStr) -> &'static str {
    match core::str::from_utf8(c.to_bytes()) {
        Ok(s) => s,
        Err(_) => "",
    }
}

/// A rejected configuration: which field, what it must be, and what is wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ConfigError {
    /// Dotted path of the offending field, e.g. `"bandit.horizon"`.
    pub field: &'static str,
    /// What the value must be ([`ConfigField::allowed`] for rail-core's fields).
    pub allowed: &'static str,
    /// What is wrong with it.
    pub kind: ConfigErrorKind,
    /// The element of an array field (`bandit.arms[4].gain` is `bandit.arms.gain`, 4).
    pub index: Option<u16>,
}

impl ConfigError {
    /// An error for one of rail-core's fields.
    pub const fn new(field: ConfigField, kind: ConfigErrorKind) -> Self {
        Self { field: field.name(), allowed: field.allowed(), kind, index: None }
    }

    /// An error for element `index` of an array field.
    pub const fn at(field: ConfigField, index: usize, kind: ConfigErrorKind) -> Self {
        let index = if index > u16::MAX as usize { u16::MAX } else { index as u16 };
        Self { field: field.name(), allowed: field.allowed(), kind, index: Some(index) }
    }

    /// An error for a field outside rail-core's schema (a caller's own check, e.g. in
    /// [`Rail::reconfigure_with`](crate::Rail::reconfigure_with)).
    pub const fn custom(field: &'static str, allowed: &'static str, kind: ConfigErrorKind) -> Self {
        Self { field, allowed, kind, index: None }
    }

    /// The rail-core field this error is about, `None` for a custom one.
    pub fn config_field(&self) -> Option<ConfigField> {
        ConfigField::from_name(self.field)
    }

    /// The dotted key with the element index where the array is, e.g.
    /// `bandit.arms[4].gain` or `bandit.theta0[2]`.
    pub fn key(&self) -> Key {
        Key { field: self.field, index: self.index }
    }
}

/// The dotted key of a [`ConfigError`], with its element index (see [`ConfigError::key`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Key {
    field: &'static str,
    index: Option<u16>,
}

/// Array fields whose errors carry an element index.
const ARRAYS: [&str; 4] = ["bandit.arms", "bandit.theta0", "ood.mean", "ood.whitening"];

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(i) = self.index else { return f.write_str(self.field) };
        let array = ARRAYS
            .iter()
            .find(|a| self.field.strip_prefix(**a).is_some_and(|rest| rest.is_empty() || rest.starts_with('.')));
        match array {
            Some(a) => write!(f, "{a}[{i}]{}", self.field.get(a.len()..).unwrap_or("")),
            None => write!(f, "{}[{i}]", self.field),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid RAIL config: `{}` must be {}", self.key(), self.allowed)
    }
}

impl core::error::Error for ConfigError {}

/// The paper's Noisy-OR weights `(w_curv, w_ttc, w_ood)`.
pub const DEFAULT_WEIGHTS: [f32; 3] = [0.3, 0.4, 0.3];

/// Everything the controller needs, validated once by [`RailConfig::validate`] (which
/// [`Rail::new`](crate::Rail::new) calls); the hot loop then only saturates.
///
/// `N` is the LiDAR beam count, `K` the number of bandit arms.
///
/// With the feature `serde` it (de)serialises as itself: every key optional (missing
/// keys take the defaults), unknown keys rejected, floats written so they read back bit
/// for bit. The OOD model is not part of that form: it is calibrated data, loaded from
/// its model file (rail-std) or given in place; deserialising gives the placeholder.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(default, deny_unknown_fields, bound(deserialize = "RailConfig<N, K>: Default, BanditConfig<K>: Default"))
)]
pub struct RailConfig<const N: usize = 72, const K: usize = 9> {
    /// Noisy-OR weights `(w_curv, w_ttc, w_ood)`, on the simplex.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_fixed::cue_weights"))]
    pub weights: [f32; 3],
    /// Threshold and full-authority point of the authority map.
    pub authority: AuthorityMap,
    /// EMA smoothing factor `beta` of the IRS, in `(0, 1]`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub ema_beta: f32,
    /// Largest change of `alpha` per tick, in `(0, 1]`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub alpha_rate: f32,
    /// Curvature cue parameters.
    pub curvature: CurvatureCue,
    /// TTC cue parameters.
    pub ttc: TtcCue,
    /// Clean-LiDAR model of the OOD cue.
    #[cfg_attr(feature = "serde", serde(skip))]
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
            weights: DEFAULT_WEIGHTS,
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
    // Never inlined: inlined into `Rail::reconfigure`'s in-place edit, the larger checks
    // made the compiler keep copies of the whole configuration, model included, on the
    // stack (over 40 KB on the Cortex-M4F, where in-place construction must stay small).
    #[inline(never)]
    pub fn validate(&self, shields: usize, ring: usize) -> Result<(), ConfigError> {
        use ConfigErrorKind::*;
        use ConfigField as F;
        let e = ConfigError::new;
        let w = &self.weights;
        if !w.iter().all(|x| x.is_finite()) {
            return Err(e(F::Weights, NonFinite));
        }
        if !w.iter().all(|x| *x >= 0.0 && *x <= 1.0) || libm::fabsf(w[0] + w[1] + w[2] - 1.0) > 1e-4 {
            return Err(e(F::Weights, NotOnSimplex));
        }
        let a = &self.authority;
        if !(a.tau.is_finite() && a.tau >= 0.0 && a.tau < 1.0) {
            return Err(e(F::AuthorityTau, OutOfRange));
        }
        if !(a.full.is_finite() && a.full > a.tau) {
            return Err(e(F::AuthorityFull, Inconsistent));
        }
        // Full authority must be reachable: the IRS can never exceed 1 - prod(1 - w_i).
        if a.full > crate::irs::max_reachable(w) {
            return Err(e(F::AuthorityFull, OutOfRange));
        }
        if !(self.ema_beta > 0.0 && self.ema_beta <= 1.0) {
            return Err(e(F::EmaBeta, OutOfRange));
        }
        if !(self.alpha_rate > 0.0 && self.alpha_rate <= 1.0) {
            return Err(e(F::AlphaRate, OutOfRange));
        }
        let c = &self.curvature;
        for (x, f) in [(c.kappa_max, F::CurvatureKappaMax), (c.gain, F::CurvatureGain), (c.v_floor, F::CurvatureVFloor)]
        {
            positive(x, f)?;
        }
        if !(positive(c.speed_max, F::CurvatureSpeedMax).is_ok() && c.speed_max > c.v_floor) {
            return Err(e(F::CurvatureSpeedMax, Inconsistent));
        }
        let t = &self.ttc;
        for (x, f) in [
            (c.kappa_plan_max, F::CurvatureKappaPlanMax),
            (c.yaw_rate_max, F::CurvatureYawRateMax),
            (t.tau, F::TtcTau),
            (t.eps, F::TtcEps),
            (t.gap_max, F::TtcGapMax),
            (t.closing_speed_max, F::TtcClosingSpeedMax),
        ] {
            positive(x, f)?;
        }
        // The OOD model validates itself at construction; its fields are private.
        self.bandit.validate(shields, ring)
    }
}

/// `x` is finite and `> 0`, else a `NotPositive` error for `field`.
pub(crate) fn positive(x: f32, field: ConfigField) -> Result<(), ConfigError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, ConfigErrorKind::NotPositive))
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
    #[allow(clippy::type_complexity)] // a table of (edit, expected field) cases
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
            assert_eq!(err.config_field().map(ConfigField::allowed), Some(err.allowed));
        }
    }

    #[test]
    fn error_message_names_the_field() {
        extern crate std;
        use std::string::ToString;
        let e = ConfigError::new(ConfigField::TtcTau, ConfigErrorKind::NotPositive);
        assert_eq!(e.to_string(), "invalid RAIL config: `ttc.tau` must be finite and > 0");
        let e = ConfigError::at(ConfigField::BanditArmsGain, 4, ConfigErrorKind::OutOfRange);
        assert_eq!(e.to_string(), "invalid RAIL config: `bandit.arms[4].gain` must be in [0, 1]");
        let e = ConfigError::at(ConfigField::BanditTheta0, 2, ConfigErrorKind::OutOfRange);
        assert_eq!(e.key().to_string(), "bandit.theta0[2]");
    }

    #[test]
    fn ood_params_round_trip_through_the_model() {
        use crate::cue::OodParams;
        let m = OodModel::<8>::isotropic(0.5, 0.2).unwrap().with_range_tolerance(0.01).unwrap();
        let mut p =
            OodParams { mean: [0.0; 8], whitening: [[9.0; 8]; 8], mu_m: 0.0, delta_m: 0.0, range_tolerance: 0.0 };
        m.write_params(&mut p);
        assert_eq!(p.mean, *m.mean());
        assert_eq!((p.whitening[3][3], p.whitening[3][4]), (m.whitening_at(3, 3), 0.0));
        assert_eq!((p.mu_m, p.delta_m, p.range_tolerance), (m.mu_m(), m.delta_m(), 0.01));
        let mut back = OodModel::<8>::placeholder();
        back.load_params(&p).unwrap();
        assert_eq!(back, m);
        p.range_tolerance = 0.9;
        assert_eq!(back.load_params(&p).unwrap_err().field, "ood.range_tolerance");
        p.whitening[5][5] = 0.0;
        let e = back.load_params(&p).unwrap_err();
        assert_eq!((e.field, e.index), ("ood.whitening", Some(5)));
    }

    #[test]
    fn the_field_table_is_one_to_one() {
        for (i, f) in ConfigField::ALL.iter().enumerate() {
            assert_eq!(*f as i32, i as i32 + 1, "codes are dense, from 1");
            assert_eq!(ConfigField::from_name(f.name()), Some(*f));
            assert_eq!(ConfigField::from_code(*f as i32), Some(*f));
            assert!(!f.allowed().is_empty());
        }
        assert_eq!(ConfigField::from_name("nope"), None);
    }

    #[cfg(feature = "serde")]
    #[test]
    #[allow(clippy::field_reassign_with_default)] // nested fields, set one by one
    fn serde_form_round_trips_and_rejects_unknown_keys() {
        extern crate std;
        use std::string::ToString;
        let mut c = RailConfig::<4>::default();
        c.weights = [0.25, 0.5, 0.25];
        c.authority.tau = 0.21;
        c.curvature.gain = f32::from_bits(0x15ae_43fd); // double-rounds via f64 if written short
        c.ttc.closing_speed_max = 80.0;
        c.bandit.arms[4] = crate::Arm { shield: 2, gain: 0.8 };
        c.bandit.theta0[7] = [0.1, -0.2, 1.5];
        c.bandit.seed = u64::MAX;
        let text = serde_json::to_string(&c).unwrap();
        assert!(text.contains(r#"{"shield":"speed_cap","gain":0.8}"#), "{text}");
        assert!(text.contains(r#""weights":{"curvature":0.25,"ttc":0.5,"ood":0.25}"#), "{text}");
        let w: RailConfig<4> = serde_json::from_str(r#"{"weights":{"ood":0.2,"ttc":0.5}}"#).unwrap();
        assert_eq!(w.weights, [0.3, 0.5, 0.2]);
        assert!(!text.contains(r#""ood":{"#), "the model stays out of the serde form: {text}");
        let back: RailConfig<4> = serde_json::from_str(&text).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.curvature.gain.to_bits(), 0x15ae_43fd);
        // Every key optional: the empty object is the default.
        let empty: RailConfig<4> = serde_json::from_str("{}").unwrap();
        assert_eq!(empty, RailConfig::<4>::default());
        // A typo is an error, at any depth, and arrays must have exactly K arms.
        for bad in [
            r#"{"ema_betta":0.5}"#,
            r#"{"weights":{"lidar":0.5}}"#,
            r#"{"bandit":{"horizn":3}}"#,
            r#"{"ttc":{"tau":1,"x":2}}"#,
        ] {
            assert!(serde_json::from_str::<RailConfig<4>>(bad).unwrap_err().to_string().contains("unknown field"));
        }
        let e = serde_json::from_str::<RailConfig<4>>(r#"{"bandit":{"arms":[{"shield":0,"gain":0.5}]}}"#);
        assert!(e.unwrap_err().to_string().contains("expected an array of 9 elements"));
        let e = serde_json::from_str::<RailConfig<4>>(r#"{"bandit":{"arms":[{"shield":"wheel","gain":0.5}]}}"#);
        assert!(e.unwrap_err().to_string().contains("steering_guard"));
    }
}
