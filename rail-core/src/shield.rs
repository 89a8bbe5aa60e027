//! Shields: interpretable safety transforms `a~ = S_k(a, state, gain)`.
//!
//! Each shield is about one actuator channel and may change only that channel
//! (*locality*). The controller enforces it: whatever a shield returns, only its
//! [`Shield::channel`] is taken from the result, the other channel is the policy's.
//! A shield's output is saturated to `[-1, 1]` by the controller as well, so a user
//! shield cannot push the actuator out of range.

use crate::action::{sat1, Action, Channel};
use crate::config::{ConfigError, ConfigErrorKind, ConfigField};
use crate::cue::Cue;
use crate::inputs::{CueInputs, Threat};

/// The vehicle state a shield may look at, taken from the tick's cue inputs with
/// untrustworthy values replaced by their fail-safe ends (see [`ShieldContext::from_inputs`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShieldContext {
    /// Forward speed, m/s.
    pub speed: f32,
    /// Planned path curvature, 1/m.
    pub kappa_plan: f32,
    /// Measured yaw rate, rad/s.
    pub yaw_rate: f32,
    /// The most threatening object, if any.
    pub threat: Option<Threat>,
}

impl ShieldContext {
    /// Sanitised context: a non-finite or negative speed reads as `speed_fail` (fast, so
    /// speed-based shields brake), a non-finite curvature or yaw rate as 0 (straight), a
    /// non-finite threat as an object at contact closing fast.
    pub fn from_inputs<const N: usize>(inputs: &CueInputs<N>, speed_fail: f32) -> Self {
        let speed = if inputs.speed.is_finite() && inputs.speed >= 0.0 { inputs.speed } else { speed_fail };
        let fin = |x: f32| if x.is_finite() { x } else { 0.0 };
        let threat = inputs.threat.map(|t| {
            if t.gap.is_finite() && t.closing_speed.is_finite() {
                t
            } else {
                Threat { gap: 0.0, closing_speed: speed }
            }
        });
        Self { speed, kappa_plan: fin(inputs.kappa_plan), yaw_rate: fin(inputs.yaw_rate), threat }
    }
}

/// One safety transform. `gain` in `[0, 1]` sets how hard it acts.
pub trait Shield {
    /// The channel this shield is about; it may change only this one.
    fn channel(&self) -> Channel;
    /// The cue this shield answers (used to seed the bandit's prior).
    fn cue(&self) -> Cue;
    /// The safeguarded action for policy action `a` (finite, inside `[-1, 1]^2`).
    fn apply(&self, a: Action, ctx: &ShieldContext, gain: f32) -> Action;
}

/// A fixed library of shields addressed by index, the arms' first coordinate.
pub trait ShieldSet {
    /// Number of shields.
    fn len(&self) -> usize;
    /// No shields at all (a config with arms needs at least one).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The channel of shield `index`, `None` if there is no such shield.
    fn channel(&self, index: usize) -> Option<Channel>;
    /// The cue of shield `index`, `None` if there is no such shield.
    fn cue(&self, index: usize) -> Option<Cue>;
    /// Apply shield `index`; an unknown index returns `a` unchanged.
    fn apply(&self, index: usize, a: Action, ctx: &ShieldContext, gain: f32) -> Action;
}

/// Steering guard (curvature cue): pulls the steering command toward the feed-forward
/// steering of the planned curvature, `steer_ff = atan(kappa_plan * L) / delta_max`;
/// `gain = 1` steers exactly along the plan. Only touches steering.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct SteeringGuard {
    /// Wheelbase `L`, m.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub wheelbase: f32,
    /// Steering angle at full command, rad.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub max_steer: f32,
}

impl Default for SteeringGuard {
    fn default() -> Self {
        Self { wheelbase: 2.5, max_steer: 0.35 }
    }
}

impl Shield for SteeringGuard {
    fn channel(&self) -> Channel {
        Channel::Steer
    }
    fn cue(&self) -> Cue {
        Cue::Curvature
    }
    #[inline]
    fn apply(&self, a: Action, ctx: &ShieldContext, gain: f32) -> Action {
        let ff = sat1(libm::atanf(ctx.kappa_plan * self.wheelbase) / self.max_steer);
        let g = crate::math::unit(gain, 1.0);
        a.with(Channel::Steer, sat1(a.steer + g * (ff - a.steer)))
    }
}

/// Brake bias (TTC cue): commands at least `gain` of full braking,
/// `accel~ = min(accel, -gain)`. Only touches the longitudinal channel.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BrakeBias;

impl Shield for BrakeBias {
    fn channel(&self) -> Channel {
        Channel::Accel
    }
    fn cue(&self) -> Cue {
        Cue::Ttc
    }
    #[inline]
    fn apply(&self, a: Action, _ctx: &ShieldContext, gain: f32) -> Action {
        let g = crate::math::unit(gain, 1.0);
        let acc = if a.accel < -g { a.accel } else { -g };
        a.with(Channel::Accel, sat1(acc))
    }
}

/// Speed cap (OOD cue): when perception is doubtful, drive no faster than
/// `v_cap = v_high - gain (v_high - v_low)`, with a proportional speed controller
/// `accel~ = min(accel, k_p (v_cap - v))`. Only touches the longitudinal channel.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C)]
pub struct SpeedCap {
    /// Cap at gain 0, m/s.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub v_high: f32,
    /// Cap at gain 1, m/s.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub v_low: f32,
    /// Proportional gain, command per m/s of excess speed.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serde_fixed::float"))]
    pub k_p: f32,
}

impl Default for SpeedCap {
    fn default() -> Self {
        Self { v_high: 15.0, v_low: 3.0, k_p: 0.25 }
    }
}

impl Shield for SpeedCap {
    fn channel(&self) -> Channel {
        Channel::Accel
    }
    fn cue(&self) -> Cue {
        Cue::Ood
    }
    #[inline]
    fn apply(&self, a: Action, ctx: &ShieldContext, gain: f32) -> Action {
        let g = crate::math::unit(gain, 1.0);
        let v_cap = self.v_high - g * (self.v_high - self.v_low);
        let cmd = sat1(self.k_p * (v_cap - ctx.speed));
        let acc = if a.accel < cmd { a.accel } else { cmd };
        a.with(Channel::Accel, sat1(acc))
    }
}

/// The paper's shield library: index 0 steering guard, 1 brake bias, 2 speed cap.
/// Serialised without the brake bias, which has no parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StandardShields {
    /// Shield 0.
    pub steering_guard: SteeringGuard,
    /// Shield 1.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub brake_bias: BrakeBias,
    /// Shield 2.
    pub speed_cap: SpeedCap,
}

impl StandardShields {
    /// Index of the steering guard.
    pub const STEERING_GUARD: u8 = 0;
    /// Index of the brake bias.
    pub const BRAKE_BIAS: u8 = 1;
    /// Index of the speed cap.
    pub const SPEED_CAP: u8 = 2;
    /// The shields' names, by index (a configuration may name an arm's shield by them).
    pub const NAMES: [&'static str; 3] = ["steering_guard", "brake_bias", "speed_cap"];

    /// Check the parameters: positive, finite geometry and speeds, `v_low <= v_high`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        use crate::config::positive;
        use ConfigField as F;
        positive(self.steering_guard.wheelbase, F::ShieldsSteeringGuardWheelbase)?;
        positive(self.steering_guard.max_steer, F::ShieldsSteeringGuardMaxSteer)?;
        let sc = &self.speed_cap;
        if !(sc.v_low.is_finite() && sc.v_low >= 0.0) {
            return Err(ConfigError::new(F::ShieldsSpeedCapVLow, ConfigErrorKind::OutOfRange));
        }
        if !(sc.v_high.is_finite() && sc.v_high >= sc.v_low) {
            return Err(ConfigError::new(F::ShieldsSpeedCapVHigh, ConfigErrorKind::Inconsistent));
        }
        positive(sc.k_p, F::ShieldsSpeedCapKP)
    }
}

impl ShieldSet for StandardShields {
    fn len(&self) -> usize {
        3
    }
    fn channel(&self, index: usize) -> Option<Channel> {
        match index {
            0 => Some(self.steering_guard.channel()),
            1 => Some(self.brake_bias.channel()),
            2 => Some(self.speed_cap.channel()),
            _ => None,
        }
    }
    fn cue(&self, index: usize) -> Option<Cue> {
        match index {
            0 => Some(self.steering_guard.cue()),
            1 => Some(self.brake_bias.cue()),
            2 => Some(self.speed_cap.cue()),
            _ => None,
        }
    }
    #[inline]
    fn apply(&self, index: usize, a: Action, ctx: &ShieldContext, gain: f32) -> Action {
        match index {
            0 => self.steering_guard.apply(a, ctx, gain),
            1 => self.brake_bias.apply(a, ctx, gain),
            2 => self.speed_cap.apply(a, ctx, gain),
            _ => a,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx(speed: f32, kappa: f32) -> ShieldContext {
        ShieldContext { speed, kappa_plan: kappa, yaw_rate: 0.0, threat: None }
    }

    #[test]
    fn steering_guard_hand_computed() {
        let s = SteeringGuard::default();
        let a = Action::new(0.8, 0.3);
        // kappa = 0.04: atan(0.1) = 0.0996687 rad, / 0.35 = 0.284768
        let full = s.apply(a, &ctx(10.0, 0.04), 1.0);
        assert!((full.steer - 0.284_767_7).abs() < 1e-5, "{}", full.steer);
        assert_eq!(full.accel, 0.3);
        let half = s.apply(a, &ctx(10.0, 0.04), 0.5);
        assert!((half.steer - (0.8 + 0.5 * (0.284_767_7 - 0.8))).abs() < 1e-5);
        assert_eq!(s.apply(a, &ctx(10.0, 0.04), 0.0), a);
    }

    #[test]
    fn brake_bias_hand_computed() {
        let b = BrakeBias;
        assert_eq!(b.apply(Action::new(0.1, 0.5), &ctx(5.0, 0.0), 0.6), Action::new(0.1, -0.6));
        // already braking harder: unchanged
        assert_eq!(b.apply(Action::new(0.1, -0.9), &ctx(5.0, 0.0), 0.6), Action::new(0.1, -0.9));
    }

    #[test]
    fn speed_cap_hand_computed() {
        let s = SpeedCap { v_high: 15.0, v_low: 3.0, k_p: 0.25 };
        // gain 0.5: v_cap = 9; at 13 m/s: cmd = 0.25 * -4 = -1
        assert_eq!(s.apply(Action::new(0.0, 0.7), &ctx(13.0, 0.0), 0.5).accel, -1.0);
        // at 8 m/s: cmd = 0.25, accel 0.7 -> 0.25; accel 0.1 stays
        assert_eq!(s.apply(Action::new(0.0, 0.7), &ctx(8.0, 0.0), 0.5).accel, 0.25);
        assert_eq!(s.apply(Action::new(0.0, 0.1), &ctx(8.0, 0.0), 0.5).accel, 0.1);
    }

    #[test]
    fn context_sanitises() {
        let mut inp = CueInputs::<4>::clear(f32::NAN);
        inp.kappa_plan = f32::INFINITY;
        inp.threat = Some(Threat { gap: f32::NAN, closing_speed: 1.0 });
        let c = ShieldContext::from_inputs(&inp, 70.0);
        assert_eq!(c.speed, 70.0);
        assert_eq!(c.kappa_plan, 0.0);
        assert_eq!(c.threat, Some(Threat { gap: 0.0, closing_speed: 70.0 }));
    }

    #[test]
    fn standard_set_validates() {
        assert!(StandardShields::default().validate().is_ok());
        let mut s = StandardShields::default();
        s.speed_cap.v_high = 1.0;
        assert!(s.validate().is_err());
    }
}
