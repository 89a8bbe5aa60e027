//! Curvature-mismatch cue: does the vehicle turn the way the plan says?
//!
//! `r_curv = sigma(|kappa_plan - kappa_exec| / kappa_max)` with
//! `kappa_exec = yaw_rate / max(speed, v_floor)`.
//!
//! The squashing is the *centred* logistic `sigma(x) = 2 / (1 + e^(-g x)) - 1 = tanh(g x / 2)`:
//! zero mismatch gives exactly zero risk, risk grows linearly (slope `g/2`) for small
//! tracking errors and saturates at 1 for sustained bias. An uncentred logistic would give
//! a floor of risk 0.5 at zero mismatch, which is not what "small tracking errors near
//! zero" asks for.

use super::CueReading;

/// Validated parameters of the curvature cue.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct CurvatureCue {
    /// Normalising curvature, 1/m: the mismatch is measured in units of it. The default
    /// is the tightest curvature the paper's vehicle can drive, `tan(0.35 rad) / 2.5 m`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub kappa_max: f32,
    /// Logistic gain `g` (slope at zero is `g / 2`).
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub gain: f32,
    /// Speed floor in m/s under which the executed curvature is computed at this speed,
    /// so yaw-rate noise at standstill does not explode.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub v_floor: f32,
    /// Largest credible speed, m/s; faster readings are a sensor fault.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub speed_max: f32,
    /// Largest credible |planned curvature|, 1/m; beyond is a planner fault.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub kappa_plan_max: f32,
    /// Largest credible |yaw rate|, rad/s; beyond is a sensor fault.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub yaw_rate_max: f32,
}

impl Default for CurvatureCue {
    fn default() -> Self {
        Self { kappa_max: 0.146, gain: 4.0, v_floor: 2.0, speed_max: 70.0, kappa_plan_max: 1.0, yaw_rate_max: 3.0 }
    }
}

impl CurvatureCue {
    /// Risk from the planned curvature, the yaw rate and the speed.
    #[inline]
    pub fn evaluate(&self, kappa_plan: f32, yaw_rate: f32, speed: f32) -> CueReading {
        // `!(x <= m)` also catches NaN.
        if !(libm::fabsf(kappa_plan) <= self.kappa_plan_max)
            || !(libm::fabsf(yaw_rate) <= self.yaw_rate_max)
            || !(speed >= 0.0 && speed <= self.speed_max)
        {
            return CueReading::FAULT;
        }
        let v = if speed > self.v_floor { speed } else { self.v_floor };
        let kappa_exec = yaw_rate / v;
        let x = libm::fabsf(kappa_plan - kappa_exec) / self.kappa_max;
        CueReading::ok(libm::tanhf(0.5 * self.gain * x))
    }

    /// The executed curvature this cue compares against the plan.
    #[inline]
    pub fn executed_curvature(&self, yaw_rate: f32, speed: f32) -> f32 {
        let v = if speed > self.v_floor { speed } else { self.v_floor };
        yaw_rate / v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_mismatch_is_zero_risk() {
        let c = CurvatureCue::default();
        let r = c.evaluate(0.02, 0.2, 10.0);
        assert_eq!(r, CueReading { risk: 0.0, fault: false });
    }

    #[test]
    fn hand_computed_value() {
        let c = CurvatureCue { kappa_max: 0.1, gain: 2.0, ..CurvatureCue::default() };
        // kappa_exec = 0.5 / 10 = 0.05, mismatch 0.05 / 0.1 = 0.5, tanh(0.5) = 0.462117
        let r = c.evaluate(0.0, 0.5, 10.0);
        assert!((r.risk - 0.462_117_16).abs() < 1e-6, "{}", r.risk);
        assert!(!r.fault);
    }

    #[test]
    fn speed_floor_applies() {
        let c = CurvatureCue { kappa_max: 0.1, gain: 2.0, v_floor: 2.0, ..CurvatureCue::default() };
        // At 0.5 m/s the floor 2 m/s is used: kappa_exec = 0.1 / 2 = 0.05
        let slow = c.evaluate(0.0, 0.1, 0.5);
        let at_floor = c.evaluate(0.0, 0.1, 2.0);
        assert_eq!(slow, at_floor);
    }

    #[test]
    fn faults_are_maximal_risk() {
        let c = CurvatureCue::default();
        for (k, y, v) in [
            (f32::NAN, 0.0, 5.0),
            (0.0, f32::INFINITY, 5.0),
            (0.0, 0.0, f32::NAN),
            (0.0, 0.0, -1.0),
            (0.0, 0.0, 1e6),
            (5.0, 0.0, 5.0),
            (0.0, 10.0, 5.0),
        ] {
            assert_eq!(c.evaluate(k, y, v), CueReading::FAULT, "{k} {y} {v}");
        }
    }

    #[test]
    fn risk_grows_with_mismatch() {
        let c = CurvatureCue::default();
        let mut last = -1.0;
        for i in 0..50 {
            let r = c.evaluate(0.0, i as f32 * 0.05, 10.0).risk;
            assert!(r >= last);
            last = r;
        }
        assert!(last > 0.99);
    }
}
