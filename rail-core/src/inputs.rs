//! What the vehicle hands the safety layer each tick.

use crate::action::Action;

/// The most threatening object on the ego's path, as perception reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Threat {
    /// Path-aligned gap from the ego's front bumper to the object, metres (`>= 0`).
    pub gap: f32,
    /// Closing speed along the path, m/s: positive when the gap shrinks,
    /// `<= 0` when it opens.
    pub closing_speed: f32,
}

/// The raw sensor quantities the three cues consume, for an `N`-beam LiDAR.
///
/// Units are SI. `ranges` are LiDAR ranges normalised to `[0, 1]` by the sensor's
/// maximum range (72 beams and 60 m in the paper's setup), beam 0 straight ahead and
/// beams counter-clockwise.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CueInputs<const N: usize = 72> {
    /// Planned path curvature at the ego from the route geometry, 1/m (left positive).
    pub kappa_plan: f32,
    /// Measured yaw rate, rad/s (left positive).
    pub yaw_rate: f32,
    /// Measured forward speed, m/s (`>= 0`).
    pub speed: f32,
    /// The most threatening perceived object, or `None` when the path is clear.
    pub threat: Option<Threat>,
    /// Normalised LiDAR ranges in `[0, 1]`.
    pub ranges: [f32; N],
}

impl<const N: usize> CueInputs<N> {
    /// Inputs of a vehicle at rest on a straight road with a clear path and every beam
    /// at full range.
    pub const fn clear(speed: f32) -> Self {
        Self { kappa_plan: 0.0, yaw_rate: 0.0, speed, threat: None, ranges: [1.0; N] }
    }
}

/// Everything one [`Rail::step`](crate::Rail::step) needs.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StepInput<const N: usize = 72> {
    /// Sensor quantities for the cues.
    pub cues: CueInputs<N>,
    /// The policy's proposed action `a_t`.
    pub action: Action,
    /// The human's action when a human is steering this tick; it always wins.
    pub human: Option<Action>,
}
