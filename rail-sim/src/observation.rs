//! Observation layout (MetaDrive's `LidarStateObservation`, with 72 beams).
//!
//! Every entry lies in `[0, 1]`; signed quantities are mapped by `0.5 + 0.5 * x`.
//!
//! | index | content |
//! |---|---|
//! | 0 | side detector: distance to the left road edge / road width |
//! | 1 | side detector: distance to the right road edge / road width |
//! | 2 | heading error to the lane, `0.5 + 0.5 * err / pi` |
//! | 3 | speed / `max_speed_kmh` |
//! | 4 | steering angle, `0.5 + 0.5 * delta / max_steer` |
//! | 5, 6 | last action (steer, accel), `0.5 + 0.5 * a` |
//! | 7 | yaw rate, `0.5 + 0.5 * clip(r / (pi/2))` |
//! | 8 | lateral offset in the lane, `0.5 + 0.5 * clip(l / lane_width)` |
//! | 9..14, 14..19 | next two route checkpoints: forward and lateral offset in the ego frame (`0.5 + 0.5 * clip(x / 50)`), `clip(5 * |curvature|)` of the road leading there, turn direction (`1` left, `0` right, `0.5` straight), swept angle / pi |
//! | 19 | lane curvature, `0.5 + 0.5 * clip(10 * kappa)` |
//! | 20 | lane index / (lanes - 1), 0 = leftmost |
//! | 21 | 1 when the current lane continues along the route, else 0 |
//! | 22 | distance to the end of the lane / 100, clipped |
//! | 23..95 | LiDAR, 72 normalised ranges, beam 0 ahead, counter-clockwise |

/// First ego-state entry.
pub const EGO: usize = 0;
/// First navigation entry.
pub const NAV: usize = 9;
/// First lane-feature entry.
pub const LANE: usize = 19;
/// First LiDAR entry.
pub const LIDAR: usize = 23;
/// Observation length.
pub const OBS_DIM: usize = LIDAR + crate::lidar::LIDAR_BEAMS;

/// `0.5 + 0.5 * clip(x, -1, 1)`.
#[inline]
pub fn signed01(x: f64) -> f32 {
    (0.5 + 0.5 * crate::math::clampf(x, -1.0, 1.0)) as f32
}

/// `clip(x, 0, 1)`.
#[inline]
pub fn unit01(x: f64) -> f32 {
    crate::math::clampf(x, 0.0, 1.0) as f32
}
