//! Lane reference lines (straight segments and circular arcs) and Frenet projection.
//!
//! A reference line is parametrised by arc length `s` in `[0, length]`; the lateral
//! coordinate `l` is positive to the left of the direction of travel. Parallel lanes are
//! exact offsets of each other (an offset arc is an arc with another radius), so the
//! projection is analytic everywhere: no sampling, no search.

use crate::math::{wrap, Pose, V2};
use core::f64::consts::PI;

/// A lane's reference line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reference {
    /// A straight segment.
    Line {
        /// Start point.
        start: V2,
        /// Unit direction.
        dir: V2,
        /// Length, metres.
        length: f64,
    },
    /// A circular arc.
    Arc {
        /// Centre of the circle.
        center: V2,
        /// Radius, metres (> 0).
        radius: f64,
        /// Polar angle of the start point seen from the centre.
        start_angle: f64,
        /// Swept angle, radians (> 0).
        sweep: f64,
        /// +1 counter-clockwise (a left turn), -1 clockwise (a right turn).
        turn: f64,
    },
}

impl Reference {
    /// A straight of `length` metres starting at `pose`.
    pub fn line(pose: Pose, length: f64) -> Self {
        Reference::Line { start: pose.pos, dir: pose.dir(), length }
    }

    /// An arc starting at `pose`, turning left (`left = true`) or right by `angle` radians
    /// with `radius` metres.
    pub fn arc(pose: Pose, radius: f64, angle: f64, left: bool) -> Self {
        let turn = if left { 1.0 } else { -1.0 };
        let center = pose.pos + pose.dir().perp() * (turn * radius);
        let start_angle = (pose.pos - center).angle();
        Reference::Arc { center, radius, start_angle, sweep: angle, turn }
    }

    /// An arc that *ends* at `end` (same radius/angle/direction semantics as [`Reference::arc`]).
    pub fn arc_ending_at(end: Pose, radius: f64, angle: f64, left: bool) -> Self {
        let turn = if left { 1.0 } else { -1.0 };
        let center = end.pos + end.dir().perp() * (turn * radius);
        let end_angle = (end.pos - center).angle();
        let start_angle = end_angle - turn * angle;
        Reference::Arc { center, radius, start_angle, sweep: angle, turn }
    }

    /// Arc length, metres.
    #[inline]
    pub fn length(&self) -> f64 {
        match *self {
            Reference::Line { length, .. } => length,
            Reference::Arc { radius, sweep, .. } => radius * sweep,
        }
    }

    /// Signed curvature, 1/m (left positive); constant along one piece.
    #[inline]
    pub fn curvature(&self) -> f64 {
        match *self {
            Reference::Line { .. } => 0.0,
            Reference::Arc { radius, turn, .. } => turn / radius,
        }
    }

    /// The world point at `(s, l)`.
    #[inline]
    pub fn point(&self, s: f64, l: f64) -> V2 {
        match *self {
            Reference::Line { start, dir, .. } => start + dir * s + dir.perp() * l,
            Reference::Arc { center, radius, start_angle, turn, .. } => {
                let a = start_angle + turn * s / radius;
                center + V2::from_angle(a) * (radius - turn * l)
            }
        }
    }

    /// Heading of the reference line at `s`, radians.
    #[inline]
    pub fn heading(&self, s: f64) -> f64 {
        match *self {
            Reference::Line { dir, .. } => dir.angle(),
            Reference::Arc { radius, start_angle, turn, .. } => wrap(start_angle + turn * s / radius + turn * PI / 2.0),
        }
    }

    /// Point at `(s, l)`, unit direction of travel and heading at `s`, with a single
    /// sine/cosine evaluation (the traffic update calls this for every vehicle).
    #[inline]
    pub fn frame(&self, s: f64, l: f64) -> (V2, V2, f64) {
        match *self {
            Reference::Line { start, dir, .. } => (start + dir * s + dir.perp() * l, dir, dir.angle()),
            Reference::Arc { center, radius, start_angle, turn, .. } => {
                let a = start_angle + turn * s / radius;
                let (sn, c) = (libm::sin(a), libm::cos(a));
                let p = center + V2::new(c, sn) * (radius - turn * l);
                (p, V2::new(-sn * turn, c * turn), wrap(a + turn * PI / 2.0))
            }
        }
    }

    /// Pose (point and heading) at `(s, 0)`.
    pub fn pose(&self, s: f64) -> Pose {
        let p = self.point(s, 0.0);
        Pose { pos: p, heading: self.heading(s) }
    }

    /// Pose at the start.
    pub fn start_pose(&self) -> Pose {
        self.pose(0.0)
    }

    /// Pose at the end.
    pub fn end_pose(&self) -> Pose {
        self.pose(self.length())
    }

    /// Frenet coordinates `(s, l)` of `p`. `s` may fall outside `[0, length]` for points
    /// before the start or past the end; for arcs the angle is unwrapped around the middle
    /// of the arc, so points within `pi - sweep/2` of either end keep a meaningful `s`.
    #[inline]
    pub fn frenet(&self, p: V2) -> (f64, f64) {
        match *self {
            Reference::Line { start, dir, .. } => {
                let r = p - start;
                (r.dot(dir), dir.cross(r))
            }
            Reference::Arc { center, radius, start_angle, sweep, turn } => {
                let v = p - center;
                let phi = v.angle();
                let half = 0.5 * sweep;
                let d = wrap(turn * (phi - start_angle) - half) + half;
                (d * radius, turn * (radius - v.norm()))
            }
        }
    }

    /// The parallel reference line at lateral offset `l` (left positive).
    pub fn offset(&self, l: f64) -> Reference {
        match *self {
            Reference::Line { start, dir, length } => Reference::Line { start: start + dir.perp() * l, dir, length },
            Reference::Arc { center, radius, start_angle, sweep, turn } => {
                Reference::Arc { center, radius: radius - turn * l, start_angle, sweep, turn }
            }
        }
    }

    /// Axis-aligned bounding box `(min, max)` of the strip `|l| <= half_width`.
    pub fn bounds(&self, half_width: f64) -> (V2, V2) {
        let mut lo = V2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = V2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        let n = match self {
            Reference::Line { .. } => 1,
            Reference::Arc { sweep, .. } => 2 + (*sweep / 0.2) as usize,
        };
        let len = self.length();
        for i in 0..=n {
            let s = len * i as f64 / n as f64;
            for l in [-half_width, half_width] {
                let p = self.point(s, l);
                lo = V2::new(lo.x.min(p.x), lo.y.min(p.y));
                hi = V2::new(hi.x.max(p.x), hi.y.max(p.y));
            }
        }
        // Chords of an arc cut inside it by at most r(1 - cos(0.1)) < 0.005 r.
        let pad = match self {
            Reference::Line { .. } => 0.0,
            Reference::Arc { radius, .. } => 0.005 * (radius + half_width),
        };
        (V2::new(lo.x - pad, lo.y - pad), V2::new(hi.x + pad, hi.y + pad))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn line_frenet_round_trip() {
        let r = Reference::line(Pose::new(3.0, -2.0, 0.7), 50.0);
        for &(s, l) in &[(0.0, 0.0), (10.0, 1.5), (49.0, -3.2), (-2.0, 0.3), (55.0, 7.0)] {
            let p = r.point(s, l);
            let (s2, l2) = r.frenet(p);
            assert!(close(s, s2) && close(l, l2), "({s},{l}) -> ({s2},{l2})");
        }
        assert!(close(r.heading(12.0), 0.7));
    }

    #[test]
    fn arc_frenet_round_trip_both_turns() {
        for left in [true, false] {
            let r = Reference::arc(Pose::new(1.0, 2.0, -0.4), 30.0, 2.0, left);
            assert!(close(r.length(), 60.0));
            for &(s, l) in &[(0.0, 0.0), (15.0, 1.75), (59.0, -5.25), (-3.0, 0.5), (62.0, -1.0)] {
                let p = r.point(s, l);
                let (s2, l2) = r.frenet(p);
                assert!(close(s, s2) && close(l, l2), "left={left} ({s},{l}) -> ({s2},{l2})");
            }
            // The start pose is the pose we built from.
            let p0 = r.start_pose();
            assert!(close(p0.pos.x, 1.0) && close(p0.pos.y, 2.0) && close(wrap(p0.heading + 0.4), 0.0));
            // Heading changes by +-angle.
            let dh = wrap(r.end_pose().heading - p0.heading);
            assert!(close(dh, if left { 2.0 } else { -2.0 }));
            // Curvature sign: left turn positive.
            assert_eq!(r.curvature() > 0.0, left);
        }
    }

    #[test]
    fn frame_matches_point_and_heading() {
        for r in [
            Reference::line(Pose::new(1.0, 2.0, 0.3), 20.0),
            Reference::arc(Pose::new(1.0, 2.0, 0.3), 15.0, 1.5, false),
        ] {
            let (p, d, h) = r.frame(7.0, 0.8);
            assert!((p - r.point(7.0, 0.8)).norm() < 1e-12);
            assert!(close(h, r.heading(7.0)));
            assert!((d - V2::from_angle(h)).norm() < 1e-12);
        }
    }

    #[test]
    fn arc_lateral_is_left_positive() {
        // A left turn from the origin heading +x has its centre at (0, R): a point nearer the
        // centre is to the left.
        let r = Reference::arc(Pose::new(0.0, 0.0, 0.0), 10.0, 1.0, true);
        let (_, l) = r.frenet(V2::new(0.0, 1.0));
        assert!(close(l, 1.0));
        let r = Reference::arc(Pose::new(0.0, 0.0, 0.0), 10.0, 1.0, false);
        let (_, l) = r.frenet(V2::new(0.0, 1.0));
        assert!(close(l, 1.0));
    }

    #[test]
    fn offset_arc_matches_lateral_points() {
        let r = Reference::arc(Pose::new(0.0, 0.0, 0.3), 25.0, 1.2, false);
        let o = r.offset(-3.5);
        for i in 0..=10 {
            let t = i as f64 / 10.0;
            let p = o.point(t * o.length(), 0.0);
            let q = r.point(t * r.length(), -3.5);
            assert!((p - q).norm() < 1e-9);
        }
    }

    #[test]
    fn arc_ending_at_ends_there() {
        let end = Pose::new(5.0, 7.0, 1.0);
        for left in [true, false] {
            let r = Reference::arc_ending_at(end, 20.0, 0.6, left);
            let e = r.end_pose();
            assert!((e.pos - end.pos).norm() < 1e-9);
            assert!(close(wrap(e.heading - end.heading), 0.0));
        }
    }

    proptest::proptest! {
        #[test]
        fn frenet_round_trip_random(x in -100.0..100.0f64, y in -100.0..100.0f64, h in -3.1..3.1f64,
                                    radius in 5.0..80.0f64, angle in 0.2..3.0f64, left: bool,
                                    t in 0.0..1.0f64, l in -4.0..4.0f64) {
            let r = Reference::arc(Pose::new(x, y, h), radius, angle, left);
            let s = t * r.length();
            let (s2, l2) = r.frenet(r.point(s, l));
            proptest::prop_assert!((s - s2).abs() < 1e-7 && (l - l2).abs() < 1e-7);
        }
    }
}
