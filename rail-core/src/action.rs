//! The two-channel control action shared by the policy, the shields and the actuator.

/// A normalised control action: both channels live in `[-1, 1]`.
///
/// `steer` maps to the steering angle (`+1` = full left, ±0.35 rad in the paper's
/// setup) and `accel` to longitudinal acceleration (`+1` = full throttle, `-1` = full
/// brake, mapped to `[-4.0, 2.5]` m/s² by the vehicle). The mapping to physical units
/// belongs to the vehicle (or simulator), not to the safety layer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Action {
    /// Steering command in `[-1, 1]`.
    pub steer: f32,
    /// Longitudinal command in `[-1, 1]` (negative brakes).
    pub accel: f32,
}

impl Action {
    /// The neutral action: wheels straight, no throttle, no brake.
    pub const ZERO: Action = Action { steer: 0.0, accel: 0.0 };

    /// A new action from its two channels.
    #[inline]
    pub const fn new(steer: f32, accel: f32) -> Self {
        Self { steer, accel }
    }

    /// Both channels are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.steer.is_finite() && self.accel.is_finite()
    }

    /// Both channels are finite and inside `[-1, 1]`.
    #[inline]
    pub fn is_valid(&self) -> bool {
        self.is_finite() && self.steer.abs() <= 1.0 && self.accel.abs() <= 1.0
    }

    /// Each channel saturated to `[-1, 1]`; a NaN channel becomes `0` (neutral).
    ///
    /// Callers that must *flag* bad input check [`Action::is_valid`] first: this is the
    /// last-resort clamp that keeps actuator commands in range.
    #[inline]
    pub fn saturate(self) -> Self {
        Self { steer: sat1(self.steer), accel: sat1(self.accel) }
    }

    /// The value of one channel.
    #[inline]
    pub fn get(&self, channel: Channel) -> f32 {
        match channel {
            Channel::Steer => self.steer,
            Channel::Accel => self.accel,
        }
    }

    /// A copy with one channel replaced.
    #[inline]
    pub fn with(mut self, channel: Channel, value: f32) -> Self {
        match channel {
            Channel::Steer => self.steer = value,
            Channel::Accel => self.accel = value,
        }
        self
    }

    /// Euclidean distance between two actions, `||self - other||`.
    ///
    /// `sqrt(ds^2 + da^2)` rather than `hypot`: actions live in `[-1, 1]^2`, so nothing
    /// can overflow, and a square root is one instruction on the host and the M4F where
    /// libm's `hypotf` works in `f64`. Non-finite channels give a non-finite distance.
    #[inline]
    pub fn distance(&self, other: &Action) -> f32 {
        let (ds, da) = (self.steer - other.steer, self.accel - other.accel);
        libm::sqrtf(ds * ds + da * da)
    }

    /// The channels as an array `[steer, accel]`.
    #[inline]
    pub const fn to_array(self) -> [f32; 2] {
        [self.steer, self.accel]
    }

    /// An action from `[steer, accel]`.
    #[inline]
    pub const fn from_array(a: [f32; 2]) -> Self {
        Self { steer: a[0], accel: a[1] }
    }
}

/// One actuator channel of an [`Action`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Channel {
    /// Steering.
    Steer,
    /// Longitudinal acceleration / braking.
    Accel,
}

/// Saturate to `[-1, 1]`, mapping NaN to 0. `f32::clamp` would propagate NaN.
#[inline]
pub(crate) fn sat1(x: f32) -> f32 {
    if x >= 1.0 {
        1.0
    } else if x <= -1.0 {
        -1.0
    } else if x.is_nan() {
        0.0
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_hand_computed() {
        assert_eq!(Action::new(0.0, 0.0).distance(&Action::new(0.0, -0.75)), 0.75);
        assert_eq!(Action::new(1.0, -1.0).distance(&Action::new(-1.0, -1.0)), 2.0);
        let d = Action::new(0.3, 0.4).distance(&Action::ZERO);
        assert!((d - 0.5).abs() < 1e-7, "{d}");
        assert_eq!(Action::new(-0.2, 0.1).distance(&Action::new(-0.2, 0.1)), 0.0);
        assert!(Action::new(f32::NAN, 0.0).distance(&Action::ZERO).is_nan());
    }
}
