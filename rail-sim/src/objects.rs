//! Static objects: cone zones, barriers and broken-down cars with a warning triangle.

use crate::collision::Obb;
use crate::map::{BlockKind, LaneId, Map};
use crate::math::Pose;
use crate::rng::Rng;

/// What a static object is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// A traffic cone (0.4 m square footprint).
    Cone,
    /// A warning triangle (0.5 m).
    WarningTriangle,
    /// A barrier across a lane (0.4 m deep, 2.2 m wide).
    Barrier,
    /// A broken-down car (the ego's size).
    BrokenDownCar,
}

impl ObjectKind {
    /// Footprint `(length along the lane, width)`, metres.
    pub fn size(self) -> (f64, f64) {
        match self {
            ObjectKind::Cone => (0.4, 0.4),
            ObjectKind::WarningTriangle => (0.5, 0.5),
            ObjectKind::Barrier => (0.4, 2.2),
            ObjectKind::BrokenDownCar => (4.515, 1.852),
        }
    }
}

/// A static object placed on the road.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StaticObject {
    /// Its type.
    pub kind: ObjectKind,
    /// Pose of its centre.
    pub pose: Pose,
    /// Its box.
    pub obb: Obb,
    /// The lane it was placed on.
    pub lane: LaneId,
}

impl StaticObject {
    /// An object of `kind` at `pose`, placed on `lane`.
    pub fn new(kind: ObjectKind, pose: Pose, lane: LaneId) -> Self {
        let (l, w) = kind.size();
        Self { kind, pose, obb: Obb::new(pose, l, w), lane }
    }
}

/// Place accident scenes: with probability `prob` per block (not the first block, not
/// junctions or roundabouts, like MetaDrive's accident manager which avoids them), one
/// scene on a random lane of the block's longest route road, 30-70 % along it.
pub fn place_objects(map: &Map, prob: f64, rng: &mut Rng) -> Vec<StaticObject> {
    let mut out = Vec::new();
    for block in map.blocks.iter().skip(1) {
        if matches!(block.kind, BlockKind::XIntersection | BlockKind::TIntersection | BlockKind::Roundabout) {
            continue;
        }
        if !rng.chance(prob) {
            continue;
        }
        let road = block
            .roads
            .iter()
            .copied()
            .filter(|&r| map.route_pos(r).is_some() && map.roads[r as usize].lanes.len() == map.lanes_per_road as usize)
            .max_by(|&a, &c| {
                let la = map.lane(map.roads[a as usize].lanes[0]).length();
                let lc = map.lane(map.roads[c as usize].lanes[0]).length();
                la.total_cmp(&lc)
            });
        let Some(road) = road else { continue };
        let lanes = &map.roads[road as usize].lanes;
        let lane_id = lanes[rng.below(lanes.len())];
        let lane = map.lane(lane_id);
        let s0 = lane.length() * rng.uniform(0.3, 0.7);
        // Keep the scene passable: another lane of the road must carry the route well past
        // this road (otherwise the object could block the only lane a junction needs).
        let passable = lanes.iter().any(|&j| j != lane_id && map.route_run(j, 0.0, 1e3) >= map.lane(j).length() + 60.0);
        if !passable {
            continue;
        }
        let at = |s: f64, l: f64| Pose { pos: lane.geom.point(s, l), heading: lane.geom.heading(s) };
        match rng.below(3) {
            0 => {
                out.push(StaticObject::new(ObjectKind::BrokenDownCar, at(s0, 0.0), lane_id));
                out.push(StaticObject::new(ObjectKind::WarningTriangle, at(s0 - 10.0, 0.0), lane_id));
            }
            1 => {
                // A cone taper closing the lane, then cones along both lane lines.
                for k in 0..4 {
                    let l = -1.2 + 0.8 * k as f64;
                    out.push(StaticObject::new(ObjectKind::Cone, at(s0 - 3.0 * (3 - k) as f64, l), lane_id));
                }
                for k in 1..=4 {
                    for l in [-1.2, 1.2] {
                        out.push(StaticObject::new(ObjectKind::Cone, at(s0 + 3.0 * k as f64, l), lane_id));
                    }
                }
            }
            _ => {
                out.push(StaticObject::new(ObjectKind::Barrier, at(s0, 0.0), lane_id));
                for l in [-1.2, 0.0, 1.2] {
                    out.push(StaticObject::new(ObjectKind::Cone, at(s0 - 6.0, l), lane_id));
                }
            }
        }
    }
    out
}
