//! The LiDAR: analytic ray-box casting with angular culling, any beam count, and the
//! 72-beam cue scan rail-core reads.
//!
//! Beam `k` of `B` points `k * 360 / B` degrees counter-clockwise from the ego's heading
//! (beam 0 straight ahead), from the ego's centre, and hits vehicles and objects (not the
//! road edges, like MetaDrive's default LiDAR mask). Ranges are normalised to `[0, 1]` by
//! the maximum range. Each box is only tested against the beams inside its angular span,
//! bounded by the tighter of its bounding circle and its extent across and along the line
//! of sight, so a scan costs a few slab tests per nearby object; the result is exactly
//! that of testing every beam ([`Lidar::cast_brute`], the test oracle).
//!
//! rail-core's cues read [`LIDAR_BEAMS`] = 72 beams. [`downsample`] makes them from a
//! `B`-beam scan: cue beam `j` (at `5 j` degrees) is the minimum range of the beams in its
//! 5-degree sector `[5 j - 2.5, 5 j + 2.5)` degrees, so a small object any beam sees is
//! also in the cue scan; with 72 beams it is the scan itself.

use std::sync::Arc;

use crate::collision::Obb;
use crate::math::{Pose, V2};
use core::f64::consts::PI;

/// Number of beams of the cue scan (and of the v1 LiDAR).
pub const LIDAR_BEAMS: usize = 72;

/// The 72-beam cue scan, normalised ranges.
pub type Scan = [f32; LIDAR_BEAMS];

/// Cue sector of beam `k` of `beams`: `j` with `(2j - 1) B <= 144 k < (2j + 1) B`, i.e. the
/// beam's angle in `[5 j - 2.5, 5 j + 2.5)` degrees (exact in integers).
#[inline]
pub fn sector_of(k: usize, beams: usize) -> usize {
    ((2 * LIDAR_BEAMS * k + beams) / (2 * beams)) % LIDAR_BEAMS
}

/// The cue scan of a `full.len()`-beam scan (at least 72 beams): each 5-degree sector's
/// minimum range. With 72 beams it copies the scan.
pub fn downsample(full: &[f32], out: &mut Scan) {
    let b = full.len();
    debug_assert!(b >= LIDAR_BEAMS);
    if b == LIDAR_BEAMS {
        out.copy_from_slice(full);
        return;
    }
    out.fill(f32::INFINITY);
    for (k, &r) in full.iter().enumerate() {
        let j = sector_of(k, b);
        if r < out[j] {
            out[j] = r;
        }
    }
}

/// Beam directions in the body frame and the range.
#[derive(Clone, Debug)]
pub struct Lidar {
    /// Maximum range, metres.
    pub range: f64,
    step: f64,
    dirs: Arc<[V2]>,
    sectors: Arc<[u8]>,
}

impl Lidar {
    /// A 72-beam LiDAR with `range` metres.
    pub fn new(range: f64) -> Self {
        Self::with_beams(LIDAR_BEAMS, range)
    }

    /// A LiDAR of `beams` beams over 360 degrees with `range` metres.
    pub fn with_beams(beams: usize, range: f64) -> Self {
        assert!(beams >= 1, "a LiDAR needs a beam");
        let dirs: Vec<V2> = (0..beams).map(|k| V2::from_angle(2.0 * PI * k as f64 / beams as f64)).collect();
        let sectors: Vec<u8> = (0..beams).map(|k| sector_of(k, beams) as u8).collect();
        Self { range, step: 2.0 * PI / beams as f64, dirs: dirs.into(), sectors: sectors.into() }
    }

    /// Cue sector of every beam ([`sector_of`]), precomputed.
    #[inline]
    pub fn sectors(&self) -> &[u8] {
        &self.sectors
    }

    /// [`downsample`] through the precomputed sectors.
    pub fn downsample(&self, full: &[f32], out: &mut Scan) {
        if full.len() == LIDAR_BEAMS {
            out.copy_from_slice(full);
            return;
        }
        out.fill(f32::INFINITY);
        for (&r, &j) in full.iter().zip(self.sectors.iter()) {
            let o = &mut out[j as usize];
            if r < *o {
                *o = r;
            }
        }
    }

    /// World directions of every beam for an ego whose heading has cos/sin `cs`, for
    /// [`Self::cast_dirs`] (`out.len() == self.beams()`).
    pub fn world_dirs(&self, cs: (f64, f64), out: &mut [V2]) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.world_dir(k, cs.0, cs.1);
        }
    }

    /// Angle between the beams of the 72-beam cue scan, radians.
    pub const STEP: f64 = 2.0 * PI / LIDAR_BEAMS as f64;

    /// Number of beams.
    pub fn beams(&self) -> usize {
        self.dirs.len()
    }

    /// Angle between beams, radians.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// Fill `scan` with every beam at full range.
    pub fn clear(scan: &mut [f32]) {
        scan.fill(1.0);
    }

    /// World direction of beam `k` for an ego whose heading has cos/sin `(c, s)`.
    #[inline]
    fn world_dir(&self, k: usize, c: f64, s: f64) -> V2 {
        let d = self.dirs[k];
        V2::new(c * d.x - s * d.y, s * d.x + c * d.y)
    }

    #[inline]
    fn hit(&self, k: usize, pose: &Pose, c: f64, s: f64, obb: &Obb, scan: &mut [f32]) {
        self.hit_dir(k, obb.local(pose.pos), self.world_dir(k, c, s), obb, scan);
    }

    #[inline]
    fn hit_dir(&self, k: usize, o: [f64; 2], dir: V2, obb: &Obb, scan: &mut [f32]) {
        if let Some(t) = obb.ray_from(o, dir) {
            if t < self.range {
                let r = (t * (1.0 / self.range)) as f32;
                if r < scan[k] {
                    scan[k] = r;
                }
            }
        }
    }

    /// Cast the beams that can reach `obb` and lower their ranges in `scan`
    /// (`scan.len() == self.beams()`; `cs`: cos and sin of the ego's heading).
    pub fn cast(&self, pose: &Pose, cs: (f64, f64), obb: &Obb, scan: &mut [f32]) {
        debug_assert_eq!(scan.len(), self.beams());
        let Some((lo, hi)) = self.span(pose, cs, obb) else { return };
        let n = self.beams() as i64;
        let o = obb.local(pose.pos);
        for k in lo..=hi {
            let k = k.rem_euclid(n) as usize;
            self.hit_dir(k, o, self.world_dir(k, cs.0, cs.1), obb, scan);
        }
    }

    /// [`Self::cast`] with the beams' world directions precomputed by
    /// [`Self::world_dirs`] for the same heading: one rotation per beam per scan instead
    /// of per beam per box, same result.
    pub fn cast_dirs(&self, pose: &Pose, cs: (f64, f64), world: &[V2], obb: &Obb, scan: &mut [f32]) {
        debug_assert_eq!((scan.len(), world.len()), (self.beams(), self.beams()));
        let Some((lo, hi)) = self.span(pose, cs, obb) else { return };
        let n = self.beams() as i64;
        let o = obb.local(pose.pos);
        if lo > hi {
            return;
        }
        if lo >= 0 && hi < n {
            for (k, dir) in world.iter().enumerate().take(hi as usize + 1).skip(lo as usize) {
                self.hit_dir(k, o, *dir, obb, scan);
            }
        } else {
            for k in lo..=hi {
                let k = k.rem_euclid(n) as usize;
                self.hit_dir(k, o, world[k], obb, scan);
            }
        }
    }

    /// The beams (indices before wrapping, `lo..=hi`, at most all of them) that can reach
    /// `obb`; `None` when it is out of range.
    #[inline]
    fn span(&self, pose: &Pose, cs: (f64, f64), obb: &Obb) -> Option<(i64, i64)> {
        let rel = obb.center - pose.pos;
        let dist2 = rel.norm2();
        let radius = obb.radius();
        let reach = self.range + radius;
        if dist2 >= reach * reach {
            return None;
        }
        let (c, s) = cs;
        let n = self.beams() as i64;
        let dist = libm::sqrt(dist2);
        if dist <= radius {
            return Some((0, n - 1));
        }
        // Half-angle the box subtends around its centre's bearing, bounded two ways: by its
        // bounding circle (`asin(radius / dist)`), and by the rectangle of its extents along
        // (`par`) and across (`perp`) the line of sight, `atan(perp / (dist - par))`. Below
        // 0.5 the chords `x * asin(0.5) / 0.5` and `x` bound asin and atan from above, so
        // distant boxes need no transcendental call; the pad keeps rounding from dropping a
        // grazing beam (the slab test decides).
        let x = radius / dist;
        let mut half = if x < 0.5 { x * (PI / 3.0) } else { libm::asin(x.min(1.0)) };
        let u = rel * (1.0 / dist);
        let (ax, ay) = (obb.axis.dot(u).abs(), obb.axis.perp().dot(u).abs());
        let par = obb.half.x * ax + obb.half.y * ay;
        if dist > par {
            let perp = obb.half.x * ay + obb.half.y * ax;
            let t = perp / (dist - par);
            let h2 = if t < 0.5 { t } else { libm::atan(t) };
            half = half.min(h2);
        }
        half += 1e-9;
        let local = V2::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y);
        let bearing = local.angle();
        let lo = libm::ceil((bearing - half) / self.step) as i64;
        let hi = libm::floor((bearing + half) / self.step) as i64;
        Some((lo, hi.min(lo + n - 1)))
    }

    /// [`Self::cast`] without culling: every beam is tested (the oracle of its tests).
    pub fn cast_brute(&self, pose: &Pose, cs: (f64, f64), obb: &Obb, scan: &mut [f32]) {
        for k in 0..self.beams() {
            self.hit(k, pose, cs.0, cs.1, obb, scan);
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
