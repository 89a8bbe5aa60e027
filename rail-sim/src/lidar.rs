//! The 72-beam LiDAR: analytic ray-box casting with angular culling.
//!
//! Beam `k` points `k * 5` degrees counter-clockwise from the ego's heading (beam 0
//! straight ahead), from the ego's centre, and hits vehicles and objects (not the road
//! edges, like MetaDrive's default LiDAR mask). Ranges are normalised to `[0, 1]` by the
//! maximum range. Each box is only tested against the beams inside its angular span (from
//! its bounding circle), so a scan costs a few slab tests per nearby object.

use crate::collision::Obb;
use crate::math::{Pose, V2};
use core::f64::consts::PI;

/// Number of beams.
pub const LIDAR_BEAMS: usize = 72;

/// One scan, normalised ranges.
pub type Scan = [f32; LIDAR_BEAMS];

/// Unit beam directions in the body frame.
#[derive(Clone, Debug)]
pub struct Lidar {
    /// Maximum range, metres.
    pub range: f64,
    dirs: [V2; LIDAR_BEAMS],
}

impl Lidar {
    /// A LiDAR with `range` metres.
    pub fn new(range: f64) -> Self {
        let mut dirs = [V2::default(); LIDAR_BEAMS];
        for (k, d) in dirs.iter_mut().enumerate() {
            *d = V2::from_angle(2.0 * PI * k as f64 / LIDAR_BEAMS as f64);
        }
        Self { range, dirs }
    }

    /// Angle between beams, radians.
    pub const STEP: f64 = 2.0 * PI / LIDAR_BEAMS as f64;

    /// Fill `scan` with every beam at full range.
    pub fn clear(scan: &mut Scan) {
        scan.fill(1.0);
    }

    /// World direction of beam `k` for an ego at `pose` (given its heading's cos/sin).
    #[inline]
    fn world_dir(&self, k: usize, c: f64, s: f64) -> V2 {
        let d = self.dirs[k];
        V2::new(c * d.x - s * d.y, s * d.x + c * d.y)
    }

    /// Cast the beams that can reach `obb` and lower their ranges in `scan`.
    pub fn cast(&self, pose: &Pose, cs: (f64, f64), obb: &Obb, scan: &mut Scan) {
        let rel = obb.center - pose.pos;
        let dist = rel.norm();
        let radius = obb.radius();
        if dist - radius >= self.range {
            return;
        }
        let (c, s) = cs;
        let (lo, hi) = if dist <= radius {
            (0i64, LIDAR_BEAMS as i64 - 1)
        } else {
            // Bearing in the body frame and the half-angle the bounding circle subtends.
            let local = V2::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y);
            let bearing = local.angle();
            // asin is convex on [0, 1], so below 0.5 the chord x * asin(0.5) / 0.5 bounds
            // it from above: a few extra beams tested, no asin for distant boxes.
            let x = radius / dist;
            let half = if x < 0.5 { x * (PI / 3.0) } else { libm::asin(x.min(1.0)) };
            (libm::ceil((bearing - half) / Self::STEP) as i64, libm::floor((bearing + half) / Self::STEP) as i64)
        };
        let inv = 1.0 / self.range;
        for k in lo..=hi {
            let idx = k.rem_euclid(LIDAR_BEAMS as i64) as usize;
            let dir = self.world_dir(idx, c, s);
            if let Some(t) = obb.ray(pose.pos, dir) {
                if t < self.range {
                    let r = (t * inv) as f32;
                    if r < scan[idx] {
                        scan[idx] = r;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_at_known_bearing_reads_exactly() {
        let lidar = Lidar::new(60.0);
        let mut scan = [1.0f32; LIDAR_BEAMS];
        let ego = Pose::new(5.0, -3.0, 0.4);
        // A 2 m x 2 m box whose near face is 20 m away on beam 9 (45 deg left), square to it.
        let bearing = 0.4 + 9.0 * Lidar::STEP;
        let center = ego.pos + V2::from_angle(bearing) * 21.0;
        let obb = Obb::new(Pose { pos: center, heading: bearing }, 2.0, 2.0);
        let cs = (libm::cos(ego.heading), libm::sin(ego.heading));
        lidar.cast(&ego, cs, &obb, &mut scan);
        assert!((scan[9] as f64 * 60.0 - 20.0).abs() < 1e-4, "beam 9 reads {}", scan[9] * 60.0);
        // The box subtends about +-2.9 deg: the neighbouring beams (5 deg away) miss it.
        assert_eq!(scan[8], 1.0);
        assert_eq!(scan[10], 1.0);
        assert_eq!(scan.iter().filter(|r| **r < 1.0).count(), 1);
        // Out of range: no hit.
        let far = Obb::new(Pose { pos: ego.pos + V2::from_angle(bearing) * 70.0, heading: 0.0 }, 2.0, 2.0);
        let mut scan2 = [1.0f32; LIDAR_BEAMS];
        lidar.cast(&ego, cs, &far, &mut scan2);
        assert!(scan2.iter().all(|r| *r == 1.0));
    }

    #[test]
    fn wide_box_behind_spans_beams_across_the_wrap() {
        let lidar = Lidar::new(60.0);
        let mut scan = [1.0f32; LIDAR_BEAMS];
        let ego = Pose::new(0.0, 0.0, 0.0);
        // A wall 10 m ahead, 30 m wide: beams around 0 (both sides of the wrap) hit it.
        let obb = Obb::new(Pose::new(10.5, 0.0, 0.0), 1.0, 30.0);
        lidar.cast(&ego, (1.0, 0.0), &obb, &mut scan);
        assert!((scan[0] * 60.0 - 10.0).abs() < 1e-4);
        assert!(scan[71] < 1.0 && scan[1] < 1.0);
        // Beam 1 at 5 deg: 10 / cos(5 deg).
        assert!((scan[1] as f64 * 60.0 - 10.0 / libm::cos(Lidar::STEP)).abs() < 1e-4);
        assert_eq!(scan[36], 1.0);
    }
}
