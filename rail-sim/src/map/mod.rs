//! Road network: lanes, roads, blocks, the lane graph, the route and lane look-up.
//!
//! A *lane* owns its exact reference line (its centre line); a *road* is a group of
//! parallel lanes built as offsets of one left-edge line, lane 0 leftmost. Lanes link to
//! successors (lane graph) and to left/right neighbours (lane changes). Junction interiors
//! are additionally covered by paved [`Area`]s so that cutting a corner inside a junction
//! is not "out of road". Generation lives in [`generate`].

mod generate;

pub use generate::{generate, BlockKind, MapConfig, BLOCK_KINDS, METADRIVE_BLOCK_WEIGHTS};

use crate::geometry::Reference;
use crate::math::{Pose, V2};

/// Index of a lane in [`Map::lanes`].
pub type LaneId = u32;
/// Index of a road in [`Map::roads`].
pub type RoadId = u32;

/// What a lane is for; it changes how traffic treats its end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LaneKind {
    /// An ordinary lane.
    Normal,
    /// A connector inside a junction's paved area.
    Junction,
    /// A lane of a roundabout ring.
    Ring,
    /// An acceleration lane of an in-ramp: it ends, traffic must merge left before its end.
    Merge,
    /// A road leaving the map (a junction exit off the route, an out-ramp): traffic that
    /// reaches its end leaves the simulation.
    Stub,
}

/// One lane.
#[derive(Clone, Debug)]
pub struct Lane {
    /// Its own index.
    pub id: LaneId,
    /// Centre line.
    pub geom: Reference,
    /// Width, metres.
    pub width: f64,
    /// The road it belongs to.
    pub road: RoadId,
    /// Position within the road, 0 = leftmost.
    pub index: u8,
    /// The block it belongs to (0 = the first straight).
    pub block: u16,
    /// What the lane is for.
    pub kind: LaneKind,
    /// Left neighbour (a lane change to the left lands here).
    pub left: Option<LaneId>,
    /// Right neighbour.
    pub right: Option<LaneId>,
    /// Lanes that continue this one.
    pub successors: Vec<LaneId>,
    /// Lanes this one continues.
    pub predecessors: Vec<LaneId>,
    /// Lanes whose surface lies within a few metres of this one (look-up candidates).
    pub nearby: Vec<LaneId>,
    /// Unrelated lanes (not a successor, predecessor or neighbour) whose surface this
    /// lane's centre line crosses: junction connectors, roundabout entries over the ring.
    /// A vehicle here is also indexed on those lanes, so their traffic sees it.
    pub overlaps: Vec<LaneId>,
    /// Where this lane joins a stream with right of way (a roundabout entry joining the
    /// ring): the lanes of that stream whose surface this lane touches, each with the
    /// stretch `[s0, s1]` of it where it does (the conflict zone). Empty elsewhere.
    pub yields: Vec<(LaneId, f64, f64)>,
    /// The `s` on this lane where it first touches a lane of [`Self::yields`]: a
    /// vehicle waiting for a gap stops with its front here.
    pub stop_line: f64,
    /// Bounding box of the lane surface.
    pub bbox: (V2, V2),
    /// Index of the junction area it lies in, if any.
    pub area: Option<u16>,
}

impl Lane {
    /// Length of the centre line, metres.
    #[inline]
    pub fn length(&self) -> f64 {
        self.geom.length()
    }
    /// `(s, l)` lies on the lane surface.
    #[inline]
    pub fn contains_sl(&self, s: f64, l: f64) -> bool {
        s >= 0.0 && s <= self.geom.length() && l.abs() <= 0.5 * self.width
    }
    /// The world point lies on the lane surface.
    #[inline]
    pub fn contains(&self, p: V2) -> bool {
        let (lo, hi) = self.bbox;
        if p.x < lo.x || p.y < lo.y || p.x > hi.x || p.y > hi.y {
            return false;
        }
        let (s, l) = self.geom.frenet(p);
        self.contains_sl(s, l)
    }
}

/// A group of parallel lanes.
#[derive(Clone, Debug)]
pub struct Road {
    /// Lanes, leftmost first.
    pub lanes: Vec<LaneId>,
    /// Block index.
    pub block: u16,
    /// The left edge line the lanes are offsets of.
    pub edge: Reference,
}

/// A paved oriented rectangle (a junction interior).
#[derive(Clone, Copy, Debug)]
pub struct Area {
    /// Centre and orientation.
    pub pose: Pose,
    /// Half length (along the heading) and half width.
    pub half: V2,
}

impl Area {
    /// The point lies inside.
    #[inline]
    pub fn contains(&self, p: V2) -> bool {
        let q = self.pose.to_local(p);
        q.x.abs() <= self.half.x && q.y.abs() <= self.half.y
    }
}

/// A generated block.
#[derive(Clone, Debug)]
pub struct Block {
    /// Its type.
    pub kind: BlockKind,
    /// All its roads.
    pub roads: Vec<RoadId>,
}

/// The ego's route: consecutive roads from the spawn road to the destination road.
#[derive(Clone, Debug, Default)]
pub struct Route {
    /// Roads in driving order.
    pub roads: Vec<RoadId>,
    /// Route coordinate (m) at the start of each road, measured along each road's lane 0.
    pub offset: Vec<f64>,
    /// Total route length, metres.
    pub length: f64,
}

/// Result of locating a point on the lane graph.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Located {
    /// Best lane.
    pub lane: LaneId,
    /// Longitudinal coordinate on it.
    pub s: f64,
    /// Lateral coordinate on it (left positive).
    pub l: f64,
    /// The point lies on that lane's surface.
    pub on_lane: bool,
}

/// The whole road network of one scene. Immutable after generation (shared by `Arc`).
#[derive(Clone, Debug)]
pub struct Map {
    /// All lanes.
    pub lanes: Vec<Lane>,
    /// All roads.
    pub roads: Vec<Road>,
    /// Blocks in generation order; block 0 is the first straight.
    pub blocks: Vec<Block>,
    /// Paved junction areas.
    pub areas: Vec<Area>,
    /// The ego's route.
    pub route: Route,
    /// Route index of each road (`u32::MAX` when off the route).
    pub route_index: Vec<u32>,
    /// Lane width, metres.
    pub lane_width: f64,
    /// Lanes per road on the main roads.
    pub lanes_per_road: u8,
}

impl Map {
    /// The lane with this id.
    #[inline]
    pub fn lane(&self, id: LaneId) -> &Lane {
        &self.lanes[id as usize]
    }

    /// Route position of road `r`, if it is on the route.
    #[inline]
    pub fn route_pos(&self, r: RoadId) -> Option<usize> {
        let i = self.route_index[r as usize];
        (i != u32::MAX).then_some(i as usize)
    }

    /// The lane of route road `k+1` that lane `id` (on route road `k`) leads to, if any.
    pub fn route_successor(&self, id: LaneId) -> Option<LaneId> {
        let lane = self.lane(id);
        let k = self.route_pos(lane.road)?;
        let next = *self.route.roads.get(k + 1)?;
        lane.successors.iter().copied().find(|&s| self.lane(s).road == next)
    }

    /// Locate `p` starting from the lane it was on last step (`hint`): the hint, its
    /// neighbours, successors and predecessors are tried first, then the nearby lanes,
    /// and only a point off every candidate triggers a scan of all lanes.
    pub fn locate(&self, p: V2, hint: LaneId) -> Located {
        self.locate_preferring(p, hint, |_| true)
    }

    /// [`Map::locate`] for the ego: where lanes overlap (the connectors of a junction,
    /// which all start at the same point), a lane of route road `k`, `k + 1` or `k + 2`
    /// wins over any other lane that contains `p`, as MetaDrive's navigation prefers its
    /// reference lanes. Without it the ego entering a junction is placed on whichever
    /// connector is most central, and its lane-relative observation (heading error,
    /// lateral offset, curvature) describes a turn it is not taking.
    pub fn locate_on_route(&self, p: V2, hint: LaneId, k: usize) -> Located {
        self.locate_preferring(p, hint, |lane| self.route_pos(lane.road).is_some_and(|r| (k..=k + 2).contains(&r)))
    }

    fn locate_preferring(&self, p: V2, hint: LaneId, prefer: impl Fn(&Lane) -> bool) -> Located {
        // (location, score, preferred)
        let mut best = (Located { lane: hint, s: 0.0, l: 0.0, on_lane: false }, f64::INFINITY, false);
        let try_lane = |id: LaneId, best: &mut (Located, f64, bool)| {
            let lane = self.lane(id);
            let (s, l) = lane.geom.frenet(p);
            let len = lane.length();
            let out = (-s).max(s - len).max(0.0) + (l.abs() - 0.5 * lane.width).max(0.0);
            let preferred = out == 0.0 && prefer(lane);
            // Inside lanes compete by |l| (the most central lane wins), preferred ones
            // ahead of the rest; outside ones by how far outside they are, always worse
            // than any inside lane.
            let score = if out == 0.0 { l.abs() + if preferred { 0.0 } else { 500.0 } } else { 1e3 + out };
            if score < best.1 {
                *best = (Located { lane: id, s, l, on_lane: out == 0.0 }, score, preferred);
            }
        };
        let h = self.lane(hint);
        try_lane(hint, &mut best);
        if best.2 && best.0.l.abs() < 0.25 * h.width {
            return best.0;
        }
        for id in h.left.iter().chain(h.right.iter()).chain(h.successors.iter()).chain(h.predecessors.iter()) {
            try_lane(*id, &mut best);
        }
        if best.2 {
            return best.0;
        }
        for &id in &h.nearby {
            try_lane(id, &mut best);
        }
        if best.0.on_lane {
            return best.0;
        }
        for id in 0..self.lanes.len() as LaneId {
            try_lane(id, &mut best);
        }
        best.0
    }

    /// How far the route can be followed from `s` on lane `id` without changing lanes,
    /// up to `cap` metres (`cap` when the lane leads to the destination).
    pub fn route_run(&self, id: LaneId, s: f64, cap: f64) -> f64 {
        let mut d = self.lane(id).length() - s;
        let mut cur = id;
        let last = *self.route.roads.last().expect("route is never empty");
        while d < cap {
            if self.lane(cur).road == last {
                return cap;
            }
            match self.route_successor(cur) {
                Some(n) => {
                    cur = n;
                    d += self.lane(n).length();
                }
                None => return d,
            }
        }
        cap
    }

    /// `p` lies on the drivable surface (a lane or a junction area), searching near `hint`.
    pub fn on_road(&self, p: V2, hint: LaneId) -> bool {
        let h = self.lane(hint);
        if h.contains(p) {
            return true;
        }
        if let Some(a) = h.area {
            if self.areas[a as usize].contains(p) {
                return true;
            }
        }
        for id in h.left.iter().chain(h.right.iter()).chain(h.successors.iter()).chain(h.predecessors.iter()) {
            if self.lane(*id).contains(p) {
                return true;
            }
        }
        for &id in &h.nearby {
            let lane = self.lane(id);
            if lane.contains(p) {
                return true;
            }
            if let Some(a) = lane.area {
                if self.areas[a as usize].contains(p) {
                    return true;
                }
            }
        }
        false
    }

    /// Route coordinate of a point located on `loc` (progress along the route, metres),
    /// or `None` when that lane is off the route.
    pub fn route_coord(&self, p: V2, lane: LaneId) -> Option<f64> {
        let road = self.lane(lane).road;
        let k = self.route_pos(road)?;
        let l0 = self.lane(self.roads[road as usize].lanes[0]);
        let (s, _) = l0.geom.frenet(p);
        Some(self.route.offset[k] + s.clamp(0.0, l0.length()))
    }

    /// The spawn lanes of the ego (lanes of the first route road).
    pub fn spawn_lanes(&self) -> &[LaneId] {
        &self.roads[self.route.roads[0] as usize].lanes
    }

    /// Total bounding box of the map.
    pub fn bounds(&self) -> (V2, V2) {
        let mut lo = V2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = V2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for lane in &self.lanes {
            lo = V2::new(lo.x.min(lane.bbox.0.x), lo.y.min(lane.bbox.0.y));
            hi = V2::new(hi.x.max(lane.bbox.1.x), hi.y.max(lane.bbox.1.y));
        }
        (lo, hi)
    }
}
