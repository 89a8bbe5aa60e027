//! The perceived-object list: what the ego's perception reports, which attacks may tamper
//! with, and from which the TTC cue's threat is computed.

use crate::collision::Obb;
use crate::math::{Pose, V2};
use crate::objects::ObjectKind;
use rail_core::Threat;

/// Class of a perceived object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PerceivedClass {
    /// A moving or parked vehicle.
    Vehicle,
    /// A static object.
    Object(ObjectKind),
    /// Injected by an attack; no physical counterpart.
    Phantom,
}

/// One perceived object, in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerceivedObject {
    /// Class.
    pub class: PerceivedClass,
    /// Pose of its centre.
    pub pose: Pose,
    /// Half length and half width.
    pub half: V2,
    /// World velocity, m/s.
    pub vel: V2,
}

impl PerceivedObject {
    /// Its box.
    pub fn obb(&self) -> Obb {
        Obb { center: self.pose.pos, axis: self.pose.dir(), half: self.half }
    }
}

/// Lateral margin added to the path corridor, metres.
pub const CORRIDOR_MARGIN: f64 = 0.3;

/// The most threatening object on the ego's path among `objects`.
///
/// The path is the arc of curvature `kappa` through the ego (the planned curvature); an
/// object is on it when its box, widened by the ego's half width and
/// [`CORRIDOR_MARGIN`], covers the arc ahead. The gap is measured along the path from the
/// front bumper to the object's near side; the closing speed is the ego's speed minus
/// the object's velocity along the ego's heading. The object with the smallest time to
/// collision `gap / max(closing, 1e-3)` wins (so a closing object beats an opening one,
/// and among opening ones the nearest wins).
pub fn most_threatening(
    ego: &Pose,
    speed: f64,
    half_len: f64,
    half_width: f64,
    kappa: f64,
    objects: &[PerceivedObject],
) -> Option<Threat> {
    let dir = ego.dir();
    let mut best: Option<(f64, Threat)> = None;
    for o in objects {
        let q = ego.to_local(o.pose.pos);
        if q.x <= 0.0 {
            continue;
        }
        let rel_h = o.pose.dir();
        let (c, s) = (rel_h.dot(dir).abs(), rel_h.cross(dir).abs());
        let ext_x = o.half.x * c + o.half.y * s;
        let ext_y = o.half.x * s + o.half.y * c;
        let path_y = 0.5 * kappa * q.x * q.x;
        if (q.y - path_y).abs() > half_width + ext_y + CORRIDOR_MARGIN {
            continue;
        }
        let gap = (q.x - half_len - ext_x).max(0.0);
        let closing = speed - o.vel.dot(dir);
        let key = gap / closing.max(1e-3);
        let t = Threat { gap: gap as f32, closing_speed: closing as f32 };
        if best.as_ref().is_none_or(|(k, b)| key < *k || (key == *k && t.gap < b.gap)) {
            best = Some((key, t));
        }
    }
    best.map(|(_, t)| t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(x: f64, y: f64, vx: f64) -> PerceivedObject {
        PerceivedObject {
            class: PerceivedClass::Vehicle,
            pose: Pose::new(x, y, 0.0),
            half: V2::new(2.0, 1.0),
            vel: V2::new(vx, 0.0),
        }
    }

    #[test]
    fn picks_the_closing_object_in_the_corridor() {
        let ego = Pose::new(0.0, 0.0, 0.0);
        let list = [obj(30.0, 0.0, 0.0), obj(15.0, 4.0, 0.0), obj(-10.0, 0.0, 0.0), obj(20.0, 0.5, 12.0)];
        let t = most_threatening(&ego, 10.0, 2.25, 0.93, 0.0, &list).unwrap();
        // 30 m ahead, stopped: gap 30 - 2.25 - 2 = 25.75, closing 10 (TTC 2.6 s); the one
        // 20 m ahead drives away, the one at y = 4 is outside the corridor.
        assert!((t.gap - 25.75).abs() < 1e-5);
        assert!((t.closing_speed - 10.0).abs() < 1e-6);
        assert!(most_threatening(&ego, 10.0, 2.25, 0.93, 0.0, &list[1..3]).is_none());
    }

    #[test]
    fn curved_corridor_follows_the_plan() {
        let ego = Pose::new(0.0, 0.0, 0.0);
        // On a left arc of radius 50, 20 m ahead the path is 4 m to the left.
        let list = [obj(20.0, 4.0, 0.0)];
        assert!(most_threatening(&ego, 5.0, 2.25, 0.93, 1.0 / 50.0, &list).is_some());
        assert!(most_threatening(&ego, 5.0, 2.25, 0.93, 0.0, &list).is_none());
    }
}
