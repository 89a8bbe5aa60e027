//! Procedural map generation from a seed, block by block (MetaDrive's "PG" maps).
//!
//! Parameters and sampling weights follow MetaDrive 0.4 (`BlockParameterSpace`,
//! `PGBlockDistConfig.BLOCK_TYPE_DISTRIBUTION_V2`); the simplifications are listed in the
//! crate docs. Each candidate block is built as a draft, checked against the committed
//! blocks for overlap and, on overlap, re-sampled (up to [`MAX_TRIES`] times).

use super::{Area, Block, Lane, LaneId, LaneKind, Map, Road, RoadId, Route};
use crate::geometry::Reference;
use crate::math::{Pose, V2};
use crate::rng::Rng;
use core::f64::consts::PI;

/// Length of the road leaving a junction or roundabout on the route, metres (MetaDrive's
/// intersection `EXIT_PART_LENGTH`); room to change lanes before the next block.
pub const EXIT_LENGTH: f64 = 35.0;

/// Candidate blocks tried per slot before the map is ended early.
pub const MAX_TRIES: usize = 40;

/// The block types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BlockKind {
    /// The 50 m first straight the ego spawns on.
    First,
    /// Straight, 40-80 m.
    Straight,
    /// Bend (radius 25-60 m, angle 45-135 deg) followed by a 40-80 m straight.
    Curve,
    /// Four-way junction (turn radius 10 m).
    XIntersection,
    /// Three-way junction (one of the three exits missing).
    TIntersection,
    /// Roundabout (exit radius 5-15 m, inner radius 15-45 m, entry angle 60 deg).
    Roundabout,
    /// Straight with an acceleration lane merging from the right (20-40 m).
    InRamp,
    /// Straight with a deceleration lane leaving to the right (20-40 m).
    OutRamp,
    /// The road splits into two roads (Y), the route takes one.
    Fork,
}

/// The sampled block kinds, in the order of [`METADRIVE_BLOCK_WEIGHTS`].
pub const BLOCK_KINDS: [BlockKind; 8] = [
    BlockKind::Straight,
    BlockKind::Curve,
    BlockKind::XIntersection,
    BlockKind::TIntersection,
    BlockKind::Roundabout,
    BlockKind::InRamp,
    BlockKind::OutRamp,
    BlockKind::Fork,
];

/// MetaDrive's default (V2) sampling weights for [`BLOCK_KINDS`]: curve 0.3, straight 0.1,
/// X 0.15, T 0.15, roundabout 0.1, in-ramp 0.1, out-ramp 0.1; MetaDrive gives its fork
/// blocks weight 0, so they appear only when a config asks for them.
pub const METADRIVE_BLOCK_WEIGHTS: [f64; 8] = [0.1, 0.3, 0.15, 0.15, 0.1, 0.1, 0.1, 0.0];

/// What the generator needs (a validated subset of the sim config).
#[derive(Clone, Debug, PartialEq)]
pub struct MapConfig {
    /// Sampled blocks after the first straight.
    pub blocks: usize,
    /// Lanes per road.
    pub lanes: u8,
    /// Lane width, metres.
    pub lane_width: f64,
    /// Sampling weights of [`BLOCK_KINDS`].
    pub block_weights: [f64; 8],
    /// Length of the first straight, metres.
    pub first_length: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self { blocks: 3, lanes: 3, lane_width: 3.5, block_weights: METADRIVE_BLOCK_WEIGHTS, first_length: 50.0 }
    }
}

struct DraftRoad {
    edge: Reference,
    n: u8,
    kind: LaneKind,
    area: Option<u16>,
}

/// A block before it is committed: roads with block-local indices and links.
struct Draft {
    kind: BlockKind,
    roads: Vec<DraftRoad>,
    /// (road a, lane i) -> (road b, lane j) successor links.
    links: Vec<(usize, u8, usize, u8)>,
    /// (road a, lane i) has right neighbour (road b, lane j).
    sides: Vec<(usize, u8, usize, u8)>,
    /// The route's roads within this block, in order; the first is linked from the socket.
    route: Vec<usize>,
    areas: Vec<Area>,
    /// (socket lane, road, lane) links from the previous block; empty = lane-for-lane into
    /// the first route road.
    entry: Vec<(u8, usize, u8)>,
}

impl Draft {
    fn new(kind: BlockKind) -> Self {
        Self {
            kind,
            roads: Vec::new(),
            links: Vec::new(),
            sides: Vec::new(),
            route: Vec::new(),
            areas: Vec::new(),
            entry: Vec::new(),
        }
    }
    fn road(&mut self, edge: Reference, n: u8, kind: LaneKind) -> usize {
        self.roads.push(DraftRoad { edge, n, kind, area: None });
        self.roads.len() - 1
    }
    /// Lane-for-lane links between two roads with the same lane count.
    fn chain(&mut self, a: usize, b: usize) {
        let n = self.roads[a].n.min(self.roads[b].n);
        for i in 0..n {
            self.links.push((a, i, b, i));
        }
    }
    fn end(&self, r: usize) -> Pose {
        self.roads[r].edge.end_pose()
    }
}

/// Centre line of lane `i` of a road whose left edge is `edge`.
fn lane_center(edge: &Reference, i: u8, w: f64) -> Reference {
    edge.offset(-(i as f64 + 0.5) * w)
}

/// The left edge of a one-lane road whose centre line is `c`.
fn edge_of_center(c: Reference, w: f64) -> Reference {
    c.offset(0.5 * w)
}

fn deg(d: f64) -> f64 {
    d * PI / 180.0
}

fn build_straight(p: Pose, n: u8, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::Straight);
    let r = d.road(Reference::line(p, rng.uniform(40.0, 80.0)), n, LaneKind::Normal);
    d.route.push(r);
    d
}

fn build_curve(p: Pose, n: u8, w: f64, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::Curve);
    let length = rng.uniform(40.0, 80.0);
    let radius = rng.uniform(25.0, 60.0);
    let angle = deg(rng.uniform(45.0, 135.0));
    let left = rng.below(2) == 0;
    // MetaDrive's radius is that of lane 0's centre line; the edge sits w/2 to its left.
    let edge_r = if left { radius - 0.5 * w } else { radius + 0.5 * w };
    let bend = d.road(Reference::arc(p, edge_r, angle, left), n, LaneKind::Normal);
    let e = d.end(bend);
    let st = d.road(Reference::line(e, length), n, LaneKind::Normal);
    d.chain(bend, st);
    d.route = vec![bend, st];
    d
}

/// X (`missing = None`) or T junction (`missing` = 0 left, 1 straight, 2 right).
fn build_junction(p: Pose, n: u8, w: f64, missing: Option<u8>, rng: &mut Rng) -> Draft {
    let kind = if missing.is_some() { BlockKind::TIntersection } else { BlockKind::XIntersection };
    let mut d = Draft::new(kind);
    let big_w = n as f64 * w;
    let r_right = 10.0; // MetaDrive's intersection radius, here the right-turn centre line
    let r_left = r_right + big_w;
    let x_c = r_right + big_w - 0.5 * w; // centre line of the crossing road
    let depth = 2.0 * x_c;
    let y_lo = -(n as f64 - 0.5) * w - r_right;
    let y_hi = -0.5 * w + r_left;
    d.areas.push(Area {
        pose: Pose { pos: p.offset(0.5 * depth, 0.5 * (y_lo + y_hi)), heading: p.heading },
        half: V2::new(0.5 * depth, 0.5 * (y_hi - y_lo)),
    });
    let exits_present = [missing != Some(0), missing != Some(1), missing != Some(2)];
    let choices: Vec<usize> = (0..3).filter(|&i| exits_present[i]).collect();
    let chosen = choices[rng.below(choices.len())];
    let mut exit_roads = [usize::MAX; 3];
    let mut conns = [usize::MAX; 3];
    let incoming_edge = Reference::line(p, 0.0);
    // Left turn from lane 0.
    if exits_present[0] {
        let c0 = lane_center(&incoming_edge, 0, w);
        let arc = Reference::arc(c0.start_pose(), r_left, PI / 2.0, true);
        let conn = d.road(edge_of_center(arc, w), 1, LaneKind::Junction);
        let e = arc.end_pose();
        let edge_start = Pose { pos: e.offset(0.0, 0.5 * w), heading: e.heading };
        let len = if chosen == 0 { EXIT_LENGTH } else { 40.0 };
        let kind = if chosen == 0 { LaneKind::Normal } else { LaneKind::Stub };
        let ex = d.road(Reference::line(edge_start, len), n, kind);
        d.links.push((conn, 0, ex, 0));
        d.entry.push((0, conn, 0));
        conns[0] = conn;
        exit_roads[0] = ex;
    }
    if exits_present[1] {
        let conn = d.road(Reference::line(p, depth), n, LaneKind::Junction);
        let e = d.end(conn);
        let len = if chosen == 1 { EXIT_LENGTH } else { 40.0 };
        let kind = if chosen == 1 { LaneKind::Normal } else { LaneKind::Stub };
        let ex = d.road(Reference::line(e, len), n, kind);
        d.chain(conn, ex);
        d.entry.extend((0..n).map(|i| (i, conn, i)));
        conns[1] = conn;
        exit_roads[1] = ex;
    }
    if exits_present[2] {
        let cr = lane_center(&incoming_edge, n - 1, w);
        let arc = Reference::arc(cr.start_pose(), r_right, PI / 2.0, false);
        let conn = d.road(edge_of_center(arc, w), 1, LaneKind::Junction);
        let e = arc.end_pose();
        let edge_start = Pose { pos: e.offset(0.0, (n as f64 - 0.5) * w), heading: e.heading };
        let len = if chosen == 2 { EXIT_LENGTH } else { 40.0 };
        let kind = if chosen == 2 { LaneKind::Normal } else { LaneKind::Stub };
        let ex = d.road(Reference::line(edge_start, len), n, kind);
        d.links.push((conn, 0, ex, n - 1));
        d.entry.push((n - 1, conn, 0));
        conns[2] = conn;
        exit_roads[2] = ex;
    }
    for c in conns.iter().filter(|c| **c != usize::MAX) {
        d.roads[*c].area = Some(0);
    }
    d.route = vec![conns[chosen], exit_roads[chosen]];
    d
}

fn build_roundabout(p: Pose, n: u8, w: f64, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::Roundabout);
    let big_w = n as f64 * w;
    let theta = deg(60.0);
    // The ring is a full circle: it must stay clear of the entry bend's start (and, by
    // symmetry, of the exit's end). The ring centre sits `along` ahead of the bend start
    // and `lat` left of its left edge; re-sample the radii until the ring's outer edge
    // keeps 3 m from that point.
    let (mut r_exit, mut r_inner) = (rng.uniform(5.0, 15.0), rng.uniform(15.0, 45.0));
    for _ in 0..32 {
        let rho = r_exit + big_w;
        let along = (rho + r_inner) * libm::sin(theta);
        let lat = (rho + r_inner) * libm::cos(theta) - rho;
        if libm::hypot(along, lat) >= r_inner + big_w + 3.0 {
            break;
        }
        r_exit = rng.uniform(5.0, 15.0);
        r_inner = rng.uniform(15.0, 45.0);
    }
    // Exit to the right, straight on or to the left: the ring carries the route through
    // 2*theta plus the exit's heading change.
    let exit = rng.below(3) as f64;
    let ring_angle = 2.0 * theta + (exit - 1.0) * PI / 2.0;
    // Right bends: the right edge has radius r_exit, so the left edge has r_exit + W.
    let entry = d.road(Reference::arc(p, r_exit + big_w, theta, false), n, LaneKind::Normal);
    let ring = d.road(Reference::arc(d.end(entry), r_inner, ring_angle, true), n, LaneKind::Ring);
    let rest = d.road(Reference::arc(d.end(ring), r_inner, 2.0 * PI - ring_angle, true), n, LaneKind::Ring);
    let out = d.road(Reference::arc(d.end(ring), r_exit + big_w, theta, false), n, LaneKind::Normal);
    let st = d.road(Reference::line(d.end(out), EXIT_LENGTH), n, LaneKind::Normal);
    d.chain(entry, ring);
    d.chain(ring, out);
    d.chain(ring, rest);
    d.chain(rest, ring);
    d.chain(out, st);
    d.route = vec![entry, ring, out, st];
    d
}

fn build_in_ramp(p: Pose, n: u8, w: f64, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::InRamp);
    let acc = rng.uniform(20.0, 40.0);
    let big_w = n as f64 * w;
    let pre = d.road(Reference::line(p, 20.0), n, LaneKind::Normal);
    let mid = d.road(Reference::line(d.end(pre), acc + 20.0), n, LaneKind::Normal);
    let post = d.road(Reference::line(d.end(mid), 30.0), n, LaneKind::Normal);
    d.chain(pre, mid);
    d.chain(mid, post);
    let mid_edge = d.roads[mid].edge;
    let acc_lane = d.road(mid_edge.offset(-big_w), 1, LaneKind::Merge);
    d.sides.push((mid, n - 1, acc_lane, 0));
    // The ramp bends left into the acceleration lane, after a straight approach.
    let acc_start = lane_center(&d.roads[acc_lane].edge, 0, w).start_pose();
    let bend = Reference::arc_ending_at(acc_start, 40.0, deg(20.0), true);
    let approach_end = bend.start_pose();
    let approach = Reference::line(Pose { pos: approach_end.offset(-30.0, 0.0), heading: approach_end.heading }, 30.0);
    let a = d.road(edge_of_center(approach, w), 1, LaneKind::Normal);
    let b = d.road(edge_of_center(bend, w), 1, LaneKind::Normal);
    d.chain(a, b);
    d.links.push((b, 0, acc_lane, 0));
    d.route = vec![pre, mid, post];
    d
}

fn build_out_ramp(p: Pose, n: u8, w: f64, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::OutRamp);
    let dec = rng.uniform(20.0, 40.0);
    let big_w = n as f64 * w;
    let pre = d.road(Reference::line(p, 20.0), n, LaneKind::Normal);
    let mid = d.road(Reference::line(d.end(pre), dec), n, LaneKind::Normal);
    let post = d.road(Reference::line(d.end(mid), 40.0), n, LaneKind::Normal);
    d.chain(pre, mid);
    d.chain(mid, post);
    let mid_edge = d.roads[mid].edge;
    let dec_lane = d.road(mid_edge.offset(-big_w), 1, LaneKind::Normal);
    d.sides.push((mid, n - 1, dec_lane, 0));
    let c = lane_center(&d.roads[dec_lane].edge, 0, w);
    let bend = Reference::arc(c.end_pose(), 40.0, deg(20.0), false);
    let b = d.road(edge_of_center(bend, w), 1, LaneKind::Normal);
    let stub = d.road(Reference::line(d.end(b), 30.0), 1, LaneKind::Stub);
    d.links.push((dec_lane, 0, b, 0));
    d.chain(b, stub);
    d.route = vec![pre, mid, post];
    d
}

fn build_fork(p: Pose, n: u8, w: f64, rng: &mut Rng) -> Draft {
    let mut d = Draft::new(BlockKind::Fork);
    let len = rng.uniform(20.0, 40.0);
    let entry = d.road(Reference::line(p, len), n, LaneKind::Normal);
    let e = d.end(entry);
    let ang = deg(15.0);
    // Left branch bends gently left; the right branch starts where lane n-1 ends and bends
    // right, so lane n-1 leads into both.
    let lb = d.road(Reference::arc(e, 80.0, ang, true), n, LaneKind::Normal);
    let ls = d.road(Reference::line(d.end(lb), 30.0), n, LaneKind::Normal);
    let rpose = Pose { pos: e.offset(0.0, -(n as f64 - 1.0) * w), heading: e.heading };
    let rb = d.road(Reference::arc(rpose, 80.0, ang, false), n, LaneKind::Normal);
    let rs = d.road(Reference::line(d.end(rb), 30.0), n, LaneKind::Normal);
    d.chain(entry, lb);
    d.chain(lb, ls);
    d.links.push((entry, n - 1, rb, 0));
    d.chain(rb, rs);
    if rng.below(2) == 0 {
        d.roads[rs].kind = LaneKind::Stub;
        d.route = vec![entry, lb, ls];
    } else {
        d.roads[ls].kind = LaneKind::Stub;
        d.route = vec![entry, rb, rs];
    }
    d
}

struct Builder {
    map: Map,
    w: f64,
}

impl Builder {
    fn lane_bbox(geom: &Reference, w: f64) -> (V2, V2) {
        geom.bounds(0.5 * w)
    }

    /// Points on the lane centres of the draft, each with its distance from the socket.
    fn draft_samples(d: &Draft, w: f64, socket: V2) -> Vec<(V2, f64)> {
        let mut pts = Vec::new();
        for r in &d.roads {
            for i in [0, r.n - 1] {
                let c = lane_center(&r.edge, i, w);
                let len = c.length();
                let k = (len / 2.0).ceil().max(1.0) as usize;
                for j in 0..=k {
                    let p = c.point(len * j as f64 / k as f64, 0.0);
                    pts.push((p, (p - socket).norm()));
                }
            }
        }
        pts
    }

    /// The draft comes within a lane width of a committed block (other than where it
    /// attaches).
    fn overlaps(&self, d: &Draft, socket_road: RoadId, socket: V2) -> bool {
        let prev_block = self.map.roads[socket_road as usize].block;
        let margin = 1.0;
        for (p, dist) in Self::draft_samples(d, self.w, socket) {
            for lane in &self.map.lanes {
                if lane.road == socket_road || (dist < 20.0 && lane.block == prev_block) {
                    continue;
                }
                let (lo, hi) = lane.bbox;
                let pad = self.w + margin;
                if p.x < lo.x - pad || p.y < lo.y - pad || p.x > hi.x + pad || p.y > hi.y + pad {
                    continue;
                }
                let (s, l) = lane.geom.frenet(p);
                if s >= -margin && s <= lane.length() + margin && l.abs() < self.w + margin {
                    return true;
                }
            }
            for (ai, a) in self.map.areas.iter().enumerate() {
                let ablock = self.area_block(ai);
                if dist < 20.0 && ablock == Some(prev_block) {
                    continue;
                }
                let grown = Area { pose: a.pose, half: V2::new(a.half.x + self.w, a.half.y + self.w) };
                if grown.contains(p) {
                    return true;
                }
            }
        }
        false
    }

    fn area_block(&self, area: usize) -> Option<u16> {
        self.map.lanes.iter().find(|l| l.area == Some(area as u16)).map(|l| l.block)
    }

    /// Add the draft's lanes; link the socket road's lanes to the draft's first route road.
    fn commit(&mut self, d: Draft, socket_road: Option<RoadId>) {
        let block = self.map.blocks.len() as u16;
        let area_base = self.map.areas.len() as u16;
        self.map.areas.extend(d.areas.iter().copied());
        let mut road_ids = Vec::with_capacity(d.roads.len());
        for r in &d.roads {
            let rid = self.map.roads.len() as RoadId;
            let mut lanes = Vec::with_capacity(r.n as usize);
            for i in 0..r.n {
                let id = self.map.lanes.len() as LaneId;
                let geom = lane_center(&r.edge, i, self.w);
                self.map.lanes.push(Lane {
                    id,
                    geom,
                    width: self.w,
                    road: rid,
                    index: i,
                    block,
                    kind: r.kind,
                    left: None,
                    right: None,
                    successors: Vec::new(),
                    predecessors: Vec::new(),
                    nearby: Vec::new(),
                    overlaps: Vec::new(),
                    yields: Vec::new(),
                    stop_line: 0.0,
                    bbox: Self::lane_bbox(&geom, self.w),
                    area: r.area.map(|a| a + area_base),
                });
                lanes.push(id);
            }
            for i in 1..lanes.len() {
                self.map.lanes[lanes[i - 1] as usize].right = Some(lanes[i]);
                self.map.lanes[lanes[i] as usize].left = Some(lanes[i - 1]);
            }
            self.map.roads.push(Road { lanes, block, edge: r.edge });
            road_ids.push(rid);
        }
        let lane_of = |m: &Map, r: usize, i: u8| m.roads[road_ids[r] as usize].lanes[i as usize];
        for &(a, i, b, j) in &d.links {
            let (la, lb) = (lane_of(&self.map, a, i), lane_of(&self.map, b, j));
            self.link(la, lb);
        }
        for &(a, i, b, j) in &d.sides {
            let (la, lb) = (lane_of(&self.map, a, i), lane_of(&self.map, b, j));
            self.map.lanes[la as usize].right = Some(lb);
            self.map.lanes[lb as usize].left = Some(la);
        }
        if let Some(sr) = socket_road.filter(|_| !d.entry.is_empty()) {
            for &(i, r, j) in &d.entry {
                let la = self.map.roads[sr as usize].lanes[i as usize];
                let lb = lane_of(&self.map, r, j);
                self.link(la, lb);
            }
        } else if let Some(sr) = socket_road {
            let first = road_ids[d.route[0]];
            let n = self.map.roads[sr as usize].lanes.len().min(self.map.roads[first as usize].lanes.len());
            for i in 0..n {
                let la = self.map.roads[sr as usize].lanes[i];
                let lb = self.map.roads[first as usize].lanes[i];
                self.link(la, lb);
            }
        }
        self.map.route.roads.extend(d.route.iter().map(|&r| road_ids[r]));
        self.map.blocks.push(Block { kind: d.kind, roads: road_ids });
    }

    fn link(&mut self, a: LaneId, b: LaneId) {
        self.map.lanes[a as usize].successors.push(b);
        self.map.lanes[b as usize].predecessors.push(a);
    }
}

/// Generate the map of `seed`: a first straight and `cfg.blocks` sampled blocks.
pub fn generate(cfg: &MapConfig, seed: u64) -> Map {
    let mut rng = Rng::new(seed, 0x004D_4150); // "MAP"
    let w = cfg.lane_width;
    let n = cfg.lanes;
    let mut b = Builder {
        map: Map {
            lanes: Vec::new(),
            roads: Vec::new(),
            blocks: Vec::new(),
            areas: Vec::new(),
            route: Route::default(),
            route_index: Vec::new(),
            lane_width: w,
            lanes_per_road: n,
        },
        w,
    };
    let mut first = Draft::new(BlockKind::First);
    let r = first.road(Reference::line(Pose::new(0.0, 0.0, 0.0), cfg.first_length), n, LaneKind::Normal);
    first.route.push(r);
    b.commit(first, None);
    for _ in 0..cfg.blocks {
        let socket_road = *b.map.route.roads.last().expect("route has the first road");
        let socket = b.map.roads[socket_road as usize].edge.end_pose();
        let mut placed = false;
        for _ in 0..MAX_TRIES {
            let kind = BLOCK_KINDS[rng.weighted(&cfg.block_weights)];
            let d = match kind {
                BlockKind::Straight | BlockKind::First => build_straight(socket, n, &mut rng),
                BlockKind::Curve => build_curve(socket, n, w, &mut rng),
                BlockKind::XIntersection => build_junction(socket, n, w, None, &mut rng),
                BlockKind::TIntersection => {
                    let missing = rng.below(3) as u8;
                    build_junction(socket, n, w, Some(missing), &mut rng)
                }
                BlockKind::Roundabout => build_roundabout(socket, n, w, &mut rng),
                BlockKind::InRamp => build_in_ramp(socket, n, w, &mut rng),
                BlockKind::OutRamp => build_out_ramp(socket, n, w, &mut rng),
                BlockKind::Fork => build_fork(socket, n, w, &mut rng),
            };
            if !b.overlaps(&d, socket_road, socket.pos) {
                b.commit(d, Some(socket_road));
                placed = true;
                break;
            }
        }
        if !placed {
            break;
        }
    }
    finish(&mut b.map);
    b.map
}

/// Route offsets, route index and the nearby-lane lists.
fn finish(m: &mut Map) {
    m.route_index = vec![u32::MAX; m.roads.len()];
    let mut acc = 0.0;
    m.route.offset.clear();
    for (k, &r) in m.route.roads.iter().enumerate() {
        m.route_index[r as usize] = k as u32;
        m.route.offset.push(acc);
        acc += m.lanes[m.roads[r as usize].lanes[0] as usize].length();
    }
    m.route.length = acc;
    let pad = 2.0;
    let boxes: Vec<(V2, V2)> = m.lanes.iter().map(|l| l.bbox).collect();
    for (i, lane) in m.lanes.iter_mut().enumerate() {
        let (lo, hi) = boxes[i];
        lane.nearby = (0..boxes.len())
            .filter(|&j| {
                let (a, b) = boxes[j];
                j != i && a.x <= hi.x + pad && a.y <= hi.y + pad && b.x >= lo.x - pad && b.y >= lo.y - pad
            })
            .map(|j| j as LaneId)
            .collect();
    }
    for i in 0..m.lanes.len() {
        let a = &m.lanes[i];
        let related = |j: LaneId| {
            a.successors.contains(&j)
                || a.predecessors.contains(&j)
                || a.left == Some(j)
                || a.right == Some(j)
                || a.road == m.lanes[j as usize].road
        };
        let len = a.length();
        let k = (len / 1.0).ceil().max(1.0) as usize;
        let over: Vec<LaneId> = a
            .nearby
            .iter()
            .copied()
            .filter(|&j| !related(j))
            .filter(|&j| {
                let b = &m.lanes[j as usize];
                (0..=k).any(|t| {
                    let (s, l) = b.geom.frenet(a.geom.point(len * t as f64 / k as f64, 0.0));
                    s > 0.5 && s < b.length() - 0.5 && l.abs() < b.width
                })
            })
            .collect();
        m.lanes[i].overlaps = over;
    }
    // Entries that join a ring: the ring's lanes that lead into the same lane have right
    // of way over the whole width of the ring road (the entry's lanes sweep across the
    // outer ring lanes before they join).
    for i in 0..m.lanes.len() {
        let a = &m.lanes[i];
        if a.kind == LaneKind::Ring {
            continue;
        }
        let mut yields: Vec<LaneId> = Vec::new();
        for &b in &a.successors {
            for &p in &m.lanes[b as usize].predecessors {
                let pl = &m.lanes[p as usize];
                if p == a.id || pl.kind != LaneKind::Ring {
                    continue;
                }
                for &c in &m.roads[pl.road as usize].lanes {
                    if !yields.contains(&c) {
                        yields.push(c);
                    }
                }
            }
        }
        if yields.is_empty() {
            continue;
        }
        // Zones: sample both centre lines every 0.5 m; two vehicles on points closer than
        // 0.8 lane widths (2.8 m at 3.5 m, a car's width plus 0.9 m) would touch.
        let touch = 0.8 * a.width;
        let sample = |l: &Lane| -> Vec<(f64, V2)> {
            let len = l.length();
            let k = (len / 0.5).ceil().max(1.0) as usize;
            (0..=k).map(|t| len * t as f64 / k as f64).map(|s| (s, l.geom.point(s, 0.0))).collect()
        };
        let pa = sample(a);
        let mut stop = a.length();
        let mut zones: Vec<(LaneId, f64, f64)> = Vec::new();
        for &c in &yields {
            let mut zone: Option<(f64, f64)> = None;
            for (sc, qc) in sample(&m.lanes[c as usize]) {
                if let Some(&(sa, _)) = pa.iter().find(|(_, qa)| (*qa - qc).norm() < touch) {
                    zone = Some(zone.map_or((sc, sc), |(z0, _)| (z0, sc)));
                    stop = stop.min(sa);
                }
            }
            if let Some((z0, z1)) = zone {
                zones.push((c, z0, z1));
            }
        }
        let a = &mut m.lanes[i];
        a.yields = zones;
        a.stop_line = stop;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg_with(kind: BlockKind, blocks: usize) -> MapConfig {
        let mut w = [0.0; 8];
        w[BLOCK_KINDS.iter().position(|k| *k == kind).unwrap()] = 1.0;
        MapConfig { blocks, block_weights: w, ..MapConfig::default() }
    }

    /// Every route road hands over to the next one: some lane of road k has a successor
    /// on road k+1, and that successor starts where the lane ends.
    fn assert_route_connected(m: &Map) {
        for k in 0..m.route.roads.len() - 1 {
            let (a, b) = (m.route.roads[k], m.route.roads[k + 1]);
            let mut any = false;
            for &la in &m.roads[a as usize].lanes {
                for &lb in &m.lane(la).successors {
                    let end = m.lane(la).geom.end_pose();
                    let start = m.lane(lb).geom.start_pose();
                    assert!((end.pos - start.pos).norm() < 1e-6, "gap between lane {la} and {lb}");
                    assert!(crate::math::wrap(end.heading - start.heading).abs() < 1e-6);
                    any |= m.lane(lb).road == b;
                }
            }
            assert!(any, "route road {k} does not lead to road {}", k + 1);
        }
    }

    #[test]
    fn every_block_kind_connects() {
        for kind in BLOCK_KINDS {
            for seed in 0..15 {
                let m = generate(&cfg_with(kind, 2), seed);
                assert!(m.blocks.len() >= 2, "{kind:?} seed {seed}: no block placed");
                assert!(m.blocks[1..].iter().all(|b| b.kind == kind));
                assert_route_connected(&m);
                // Every lane link is geometrically continuous too.
                for lane in &m.lanes {
                    for &s in &lane.successors {
                        let d = (lane.geom.end_pose().pos - m.lane(s).geom.start_pose().pos).norm();
                        assert!(d < 1e-6, "{kind:?}: link {} -> {s} has a {d} m gap", lane.id);
                    }
                }
            }
        }
    }

    #[test]
    fn default_maps_have_the_asked_blocks_and_no_overlap() {
        let cfg = MapConfig::default();
        let mut full = 0;
        for seed in 0..60 {
            let m = generate(&cfg, seed);
            assert_route_connected(&m);
            full += (m.blocks.len() == cfg.blocks + 1) as usize;
            // Lanes of blocks two or more apart never come near each other.
            for a in &m.lanes {
                for b in &m.lanes {
                    if a.block + 1 < b.block {
                        for j in 0..=10 {
                            let p = b.geom.point(b.length() * j as f64 / 10.0, 0.0);
                            assert!(!a.contains(p), "seed {seed}: block {} overlaps block {}", b.block, a.block);
                        }
                    }
                }
            }
        }
        assert!(full >= 57, "only {full}/60 maps got every block");
    }

    #[test]
    fn same_seed_same_map() {
        let a = generate(&MapConfig::default(), 7);
        let b = generate(&MapConfig::default(), 7);
        assert_eq!(a.lanes.len(), b.lanes.len());
        for (x, y) in a.lanes.iter().zip(&b.lanes) {
            assert_eq!(x.geom, y.geom);
        }
        let c = generate(&MapConfig::default(), 8);
        assert!(a.lanes.len() != c.lanes.len() || a.lanes.iter().zip(&c.lanes).any(|(x, y)| x.geom != y.geom));
    }

    #[test]
    fn locate_finds_lane_and_offsets() {
        let m = generate(&cfg_with(BlockKind::Curve, 1), 3);
        let lane = m.lane(m.route.roads.iter().map(|&r| m.roads[r as usize].lanes[1]).nth(1).unwrap());
        let p = lane.geom.point(10.0, 0.4);
        let loc = m.locate(p, 0);
        assert_eq!(loc.lane, lane.id);
        assert!((loc.s - 10.0).abs() < 1e-9 && (loc.l - 0.4).abs() < 1e-9 && loc.on_lane);
        assert!(m.on_road(p, 0));
        let far = lane.geom.point(10.0, 3.0 * 3.5);
        assert!(!m.on_road(far, loc.lane));
    }

    #[test]
    fn the_ego_is_located_on_the_route_connector_where_connectors_overlap() {
        let (mut checked, mut plain_would_miss) = (0, 0);
        for kind in [BlockKind::XIntersection, BlockKind::TIntersection] {
            for seed in 0..20 {
                let m = generate(&cfg_with(kind, 1), seed);
                let Some(k) = (1..m.route.roads.len())
                    .find(|&k| m.lane(m.roads[m.route.roads[k] as usize].lanes[0]).kind == LaneKind::Junction)
                else {
                    continue;
                };
                for &id in &m.roads[m.route.roads[k] as usize].lanes {
                    let conn = m.lane(id);
                    let entry = conn.predecessors[0];
                    // A sibling connector: same entry lane, another road (a turn the route
                    // does not take).
                    let Some(&other) = m.lane(entry).successors.iter().find(|&&o| m.lane(o).road != conn.road) else {
                        continue;
                    };
                    // A point on the sibling's centre line 1.5 m in, still inside the route
                    // connector: the sibling is more central there.
                    let p = m.lane(other).geom.point(1.5, 0.0);
                    if !conn.contains(p) {
                        continue;
                    }
                    let loc = m.locate_on_route(p, entry, k - 1);
                    assert_eq!(loc.lane, id, "{kind:?} seed {seed}: located on {} not the route's {id}", loc.lane);
                    assert!(loc.on_lane);
                    plain_would_miss += (m.locate(p, entry).lane != id) as usize;
                    checked += 1;
                }
            }
        }
        assert!(checked >= 10, "only {checked} overlapping connectors found");
        assert!(plain_would_miss > 0, "no case where the most central lane is off the route");
    }

    #[test]
    fn junction_turns_only_from_the_outer_lanes() {
        let m = generate(&cfg_with(BlockKind::XIntersection, 1), 1);
        let entry_road = m.route.roads[0];
        let lanes = &m.roads[entry_road as usize].lanes;
        assert_eq!(m.lane(lanes[0]).successors.len(), 2); // straight and left
        assert_eq!(m.lane(lanes[1]).successors.len(), 1);
        assert_eq!(m.lane(lanes[2]).successors.len(), 2); // straight and right
        assert_eq!(m.areas.len(), 1);
    }
}
