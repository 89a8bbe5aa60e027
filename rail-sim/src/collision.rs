//! Oriented boxes: separating-axis overlap test and analytic ray casting (slab test).

use crate::math::{Pose, V2};

/// An oriented bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    /// Centre.
    pub center: V2,
    /// Unit vector along the length.
    pub axis: V2,
    /// Half length (along `axis`) and half width.
    pub half: V2,
}

impl Obb {
    /// A box of `length` x `width` centred on `pose`.
    pub fn new(pose: Pose, length: f64, width: f64) -> Self {
        Self { center: pose.pos, axis: pose.dir(), half: V2::new(0.5 * length, 0.5 * width) }
    }

    /// Radius of the bounding circle.
    #[inline]
    pub fn radius(&self) -> f64 {
        self.half.norm()
    }

    /// The four corners, counter-clockwise from front-left.
    pub fn corners(&self) -> [V2; 4] {
        let a = self.axis * self.half.x;
        let b = self.axis.perp() * self.half.y;
        let c = self.center;
        [c + a + b, c - a + b, c - a - b, c + a - b]
    }

    /// Half extent of the box projected on unit axis `u`.
    #[inline]
    fn extent_on(&self, u: V2) -> f64 {
        self.half.x * self.axis.dot(u).abs() + self.half.y * self.axis.perp().dot(u).abs()
    }

    /// The boxes overlap (touching counts), by the separating-axis theorem.
    pub fn overlaps(&self, o: &Obb) -> bool {
        let d = o.center - self.center;
        let rr = self.radius() + o.radius();
        if d.norm2() > rr * rr {
            return false;
        }
        for u in [self.axis, self.axis.perp(), o.axis, o.axis.perp()] {
            if d.dot(u).abs() > self.extent_on(u) + o.extent_on(u) {
                return false;
            }
        }
        true
    }

    /// Distance along the ray `origin + t * dir` (`dir` unit) to the box, `0` when the
    /// origin is inside, `None` when the ray misses.
    #[inline]
    pub fn ray(&self, origin: V2, dir: V2) -> Option<f64> {
        self.ray_from(self.local(origin), dir)
    }

    /// `origin` in the box's frame (along its axis, to its left), for [`Self::ray_from`].
    #[inline]
    pub fn local(&self, origin: V2) -> [f64; 2] {
        let r = origin - self.center;
        [r.dot(self.axis), r.dot(self.axis.perp())]
    }

    /// [`Self::ray`] from an origin already in the box's frame ([`Self::local`]), so many
    /// rays from one origin transform it once.
    #[inline]
    pub fn ray_from(&self, o: [f64; 2], dir: V2) -> Option<f64> {
        let n = self.axis.perp();
        let u = [dir.dot(self.axis), dir.dot(n)];
        let h = [self.half.x, self.half.y];
        let mut t0 = f64::NEG_INFINITY;
        let mut t1 = f64::INFINITY;
        for i in 0..2 {
            if u[i].abs() < 1e-12 {
                if o[i].abs() > h[i] {
                    return None;
                }
            } else {
                let inv = 1.0 / u[i];
                let a = (-h[i] - o[i]) * inv;
                let b = (h[i] - o[i]) * inv;
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t1 >= t0.max(0.0) {
            Some(t0.max(0.0))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sat_separates_and_touches() {
        let a = Obb::new(Pose::new(0.0, 0.0, 0.0), 4.0, 2.0);
        assert!(a.overlaps(&Obb::new(Pose::new(3.9, 0.0, 0.0), 4.0, 2.0)));
        assert!(!a.overlaps(&Obb::new(Pose::new(4.1, 0.0, 0.0), 4.0, 2.0)));
        // Rotated 45 deg: its corner reaches sqrt(2) * 1 = 1.414 m from its centre along x.
        let r = Obb::new(Pose::new(3.3, 0.0, core::f64::consts::FRAC_PI_4), 2.0, 2.0);
        assert!(a.overlaps(&r));
        let r = Obb::new(Pose::new(3.5, 0.0, core::f64::consts::FRAC_PI_4), 2.0, 2.0);
        assert!(!a.overlaps(&r));
        // Diagonal miss that only the box axes (not the bounding circles) detect.
        let b = Obb::new(Pose::new(2.6, 1.9, 0.0), 1.0, 1.0);
        assert!(!a.overlaps(&b));
    }

    #[test]
    fn ray_hits_known_distance() {
        let b = Obb::new(Pose::new(10.0, 0.0, 0.3), 4.0, 2.0);
        let t = Obb::new(Pose::new(10.0, 0.0, 0.0), 4.0, 2.0).ray(V2::new(0.0, 0.0), V2::new(1.0, 0.0)).unwrap();
        assert!((t - 8.0).abs() < 1e-12);
        assert!(b.ray(V2::new(0.0, 0.0), V2::new(-1.0, 0.0)).is_none());
        assert!(b.ray(V2::new(0.0, 5.0), V2::new(1.0, 0.0)).is_none());
        assert_eq!(b.ray(V2::new(10.0, 0.0), V2::new(0.0, 1.0)), Some(0.0));
    }
}
