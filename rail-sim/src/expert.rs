//! The privileged scripted expert: lane keeping (pure pursuit), speed keeping with
//! curvature preview, IDM-style following, and lane changes toward the lane that keeps
//! the route and is free of obstacles and slow cars, gated by a gap check.
//!
//! It sees the truth (lanes, route, every vehicle and object), not the perceived list, so
//! attacks do not fool it; the simulated human is built on it.

use crate::driving::DrivingEnv;
use crate::map::{LaneId, LaneKind, Map};
use crate::traffic::{IdmParams, LaneIndex, Neighbour, Occ};
use rail_core::Action;

/// Expert parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expert {
    /// Cruise speed, m/s (capped at 95 % of the ego's top speed).
    pub cruise: f64,
    /// Lateral acceleration it allows in bends, m/s^2.
    pub a_lat: f64,
    /// Deceleration it plans with when previewing bends, m/s^2.
    pub b_preview: f64,
    /// Speed limit on junction connectors, m/s.
    pub junction_speed: f64,
    /// Its car-following model.
    pub idm: IdmParams,
    /// How far along the lanes it sees vehicles and objects, metres. Infinite by
    /// default: as far as its look-ups reach (leaders about 120 m ahead, followers
    /// about 60 m behind); [`crate::LaneCommand::Planner`] limits it to the LiDAR's range.
    /// The end of a merge lane is map knowledge and seen at any distance.
    pub sight: f64,
}

impl Default for Expert {
    fn default() -> Self {
        Self {
            cruise: 50.0 / 3.6,
            a_lat: 2.0,
            b_preview: 2.0,
            junction_speed: 8.0,
            idm: IdmParams { a_max: 2.5, b: 3.0, s0: 4.0, t: 1.0, b_max: 4.0 },
            sight: f64::INFINITY,
        }
    }
}

/// Which way the lane a driver steers to lies from the lane it is on: the decision a lane
/// change starts from, what a turn indicator shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LaneIntent {
    /// Toward the left neighbour.
    Left,
    /// Stay on the current lane (or follow the road onto its successor).
    Keep,
    /// Toward the right neighbour.
    Right,
}

impl LaneIntent {
    /// The three, in [`LaneIntent::index`] order.
    pub const ALL: [LaneIntent; 3] = [LaneIntent::Left, LaneIntent::Keep, LaneIntent::Right];

    /// 0 left, 1 keep, 2 right: its position in a one-hot encoding.
    pub fn index(self) -> usize {
        match self {
            LaneIntent::Left => 0,
            LaneIntent::Keep => 1,
            LaneIntent::Right => 2,
        }
    }
}

/// Farthest leader it looks for along the lanes, metres.
const LEADER_RANGE: f64 = 120.0;
/// Farthest follower it looks for on a lane it changes to, metres.
const FOLLOWER_RANGE: f64 = 60.0;
/// Distance it treats as "as good as unlimited", metres.
const FAR: f64 = 200.0;
/// A lane that keeps the route for this long needs no lane change soon, metres.
const ROUTE_OK: f64 = 80.0;
/// Extra distance kept to static objects, metres.
const STATIC_MARGIN: f64 = 4.0;
/// Below this speed (m/s) a standing obstacle close on the pursuit arc makes the expert
/// steer fully around it at this crawl speed, if that arc is clear.
const ESCAPE_SPEED: f64 = 1.5;
/// "Close" for that rule: a gap below this, metres.
const ESCAPE_GAP: f64 = 6.0;
/// A lane change is discretionary when the current lane keeps the route and its free
/// distance (to something standing; a slow car counts 30 m further) is at least this,
/// metres.
const DISCRETIONARY_FREE: f64 = 30.0;
/// Below this speed (m/s) the expert starts no discretionary lane change.
const STANDSTILL_SPEED: f64 = 1.0;
/// Nor within this distance plus 2 s of travel before a merge (a lane with several
/// predecessors: ring and in-ramp entries), metres.
const MERGE_APPROACH: f64 = 20.0;
/// Gap acceptance at merges (ring and in-ramp entries): the ego yields to a vehicle on
/// another branch that reaches the merge point up to this many seconds before it...
const MERGE_AHEAD: f64 = 2.0;
/// ...or up to this many seconds after it. A vehicle that gets there earlier is a leader
/// to follow once merged; the window is asymmetric because a vehicle that arrives after
/// the ego closes in on it, while one that arrives before it pulls away.
const MERGE_BEHIND: f64 = 2.5;

fn next_on_route(map: &Map, l: LaneId) -> Option<LaneId> {
    map.route_successor(l).or_else(|| map.lane(l).successors.first().copied())
}

/// Does the route from `s` on `lane` reach a merge (a lane with several predecessors)
/// within `d` metres?
fn merge_within(map: &Map, lane: LaneId, s: f64, d: f64) -> bool {
    let mut lane = lane;
    let mut ahead = map.lane(lane).length() - s;
    for _ in 0..4 {
        if ahead > d {
            return false;
        }
        match next_on_route(map, lane) {
            Some(n) if map.lane(n).predecessors.len() > 1 => return true,
            Some(n) => {
                lane = n;
                ahead += map.lane(n).length();
            }
            None => return false,
        }
    }
    false
}

#[inline]
fn pow4(x: f64) -> f64 {
    let x2 = x * x;
    x2 * x2
}

impl Expert {
    /// The speed it cruises at in `env`: [`Expert::cruise`], capped at 95 % of the ego's
    /// top speed. The speed [`Expert::target_lane`] and [`Expert::lane_prospect`] take.
    pub fn cruise_in(&self, env: &DrivingEnv) -> f64 {
        self.cruise.min(0.95 * env.config().ego_max_speed_kmh / 3.6)
    }

    /// How far one can drive along the route staying on lane `id` from `s`.
    fn feasible(&self, map: &Map, id: LaneId, s: f64) -> f64 {
        map.route_run(id, s, FAR)
    }

    /// Nearest occupant ahead on `lane` (route successors after it), ego excluded.
    ///
    /// Vehicles that only overlap the lanes (crossing streams) are left to the yield rule
    /// and the corridor check: waiting for them as leaders could deadlock with traffic
    /// that yields to the ego.
    fn leader(&self, map: &Map, index: &LaneIndex, lane: LaneId, s: f64) -> Option<Neighbour> {
        index
            .leader_filtered(map, lane, s, Occ::Ego, self.sight.min(LEADER_RANGE), false, |l| next_on_route(map, l))
            .filter(|n| n.who.is_none() || n.dist <= self.sight)
    }

    /// Is a lane change onto `nb` safe now?
    pub fn gap_ok(&self, env: &DrivingEnv, nb: LaneId) -> bool {
        let map = env.map();
        let ego = env.ego();
        let half = 0.5 * env.params().length;
        let v = ego.speed;
        let (s, _) = map.lane(nb).geom.frenet(ego.pose.pos);
        let index = env.lane_index();
        let front = self
            .leader(map, index, nb, s)
            .is_none_or(|n| n.dist - half >= (0.5 * v + 1.5 * (v - n.speed).max(0.0)).max(5.0));
        let back =
            index.follower(map, nb, s, Occ::Ego, self.sight.min(FOLLOWER_RANGE)).filter(|n| n.dist <= self.sight);
        let back = back.is_none_or(|n| {
            let moving = !matches!(n.who, Some(Occ::Object(_)));
            let need = if moving { (0.6 * n.speed + 2.0 * (n.speed - v).max(0.0)).max(5.0) } else { 1.0 };
            n.dist - half >= need
        });
        front && back
    }

    /// Free distance on lane `id` before a standing or slow occupant, and how far the
    /// route can be followed on it without a lane change.
    pub fn lane_prospect(&self, env: &DrivingEnv, id: LaneId, cruise: f64) -> (f64, f64) {
        let map = env.map();
        let (s, _) = map.lane(id).geom.frenet(env.ego().pose.pos);
        let feasible = self.feasible(map, id, s);
        // A standing obstacle ends the lane; a slow car only slows it down (it can be
        // followed), so it counts 30 m further away.
        let free = match self.leader(map, env.lane_index(), id, s) {
            Some(n) if n.speed < 0.5 => n.dist - 0.5 * env.params().length,
            Some(n) if n.speed < cruise - 3.0 => n.dist - 0.5 * env.params().length + 30.0,
            _ => FAR,
        };
        (free.min(FAR), feasible)
    }

    /// Score of driving on lane `id`: lanes that keep the route for long enough always
    /// beat lanes that end soon; among them the free distance decides.
    pub fn lane_score(&self, env: &DrivingEnv, id: LaneId, cruise: f64) -> f64 {
        let (free, feasible) = self.lane_prospect(env, id, cruise);
        if feasible >= ROUTE_OK {
            1000.0 + free.min(feasible)
        } else {
            4.0 * feasible
        }
    }

    /// The lane to steer to this step, and whether the current lane keeps the route.
    pub fn target_lane(&self, env: &DrivingEnv, cruise: f64) -> (LaneId, f64) {
        let map = env.map();
        let loc = env.ego_location();
        let lane = map.lane(loc.lane);
        let here = self.lane_score(env, loc.lane, cruise);
        if map.route_pos(lane.road).is_none() {
            // Where connectors start together (a junction entry), the look-up may pick the
            // one off the route: take the route's branch of the same predecessor.
            for &p in &lane.predecessors {
                if let Some(r) = map.route_successor(p) {
                    return (r, here);
                }
            }
        }
        if lane.kind == LaneKind::Junction {
            return (loc.lane, here);
        }
        let road = &map.roads[lane.road as usize];
        let cur = lane.index as usize;
        let hysteresis = if here >= 1000.0 { 15.0 } else { 0.0 };
        let mut best = (cur, here + hysteresis);
        for (j, &id) in road.lanes.iter().enumerate() {
            if j == cur {
                continue;
            }
            let sc = self.lane_score(env, id, cruise) - 8.0 * (j as f64 - cur as f64).abs();
            if sc > best.1 {
                best = (j, sc);
            }
        }
        // Half-way through a change (displaced toward a neighbour and still heading that
        // way): finish it unless the other lane became clearly worse.
        let half_way = 0.3 * lane.width;
        let s_here = loc.s.clamp(0.0, lane.length());
        let herr = crate::math::wrap(env.ego().pose.heading - lane.geom.heading(s_here));
        for (side, nb) in [(1.0, lane.left), (-1.0, lane.right)] {
            if let Some(nb) = nb {
                if loc.l * side > half_way && herr * side > 0.01 && map.lane(nb).road == lane.road {
                    let sc = self.lane_score(env, nb, cruise);
                    if sc + 20.0 >= here {
                        return (nb, here);
                    }
                }
            }
        }
        if best.0 == cur {
            return (loc.lane, here);
        }
        // A discretionary change (this lane keeps the route and nothing stands close on
        // it) is not started from a crawl nor on the approach to a merge. There the
        // scores differ by traffic moving ahead, e.g. ring traffic crossing the successors
        // of a roundabout's entry lanes, which changes faster than a change is made: the
        // target would flip from side to side, or the ego would stop mid change at the
        // merge's stop line.
        let v = env.ego().speed;
        let discretionary = here >= 1000.0 + DISCRETIONARY_FREE;
        if discretionary && (v < STANDSTILL_SPEED || merge_within(map, loc.lane, loc.s, MERGE_APPROACH + 2.0 * v)) {
            return (loc.lane, here);
        }
        let nb = if best.0 < cur { lane.left } else { lane.right };
        // Never start a change toward an obstacle too close to finish the change before it.
        let roomy = |nb: LaneId| self.lane_prospect(env, nb, cruise).0 > 15.0 + 2.0 * v || here < 1000.0;
        match nb {
            Some(nb) if roomy(nb) && self.gap_ok(env, nb) => (nb, here),
            _ => (loc.lane, here),
        }
    }

    /// Its lane intent in `env`: which way [`Expert::target_lane`] (at
    /// [`Expert::cruise_in`]) lies from the ego's lane. A target on another road (the
    /// route's branch at a junction entry) is [`LaneIntent::Keep`].
    pub fn intent(&self, env: &DrivingEnv) -> LaneIntent {
        let lane = env.map().lane(env.ego_location().lane);
        let (target, _) = self.target_lane(env, self.cruise_in(env));
        if Some(target) == lane.left {
            LaneIntent::Left
        } else if Some(target) == lane.right {
            LaneIntent::Right
        } else {
            LaneIntent::Keep
        }
    }

    /// Leaving a ring from an inner lane sweeps across the outer lanes where they go on
    /// round the ring: when a vehicle on one of them is beside the ego or closing in from
    /// behind, the distance to the end of the ring lane, where the ego waits for it to
    /// pass.
    fn exit_conflict(&self, env: &DrivingEnv) -> Option<f64> {
        let map = env.map();
        let loc = env.ego_location();
        let lane = map.lane(loc.lane);
        if lane.kind != LaneKind::Ring || lane.right.is_none() {
            return None;
        }
        let next = map.route_successor(loc.lane)?;
        if map.lane(next).kind == LaneKind::Ring {
            return None;
        }
        let v = env.ego().speed;
        let half = 0.5 * env.params().length;
        let to_end = lane.length() - loc.s;
        if to_end > 40.0 || to_end < half || to_end < v * v / (2.0 * 3.5) {
            return None;
        }
        let index = env.lane_index();
        let mut right = lane.right;
        while let Some(r) = right {
            let (s, _) = map.lane(r).geom.frenet(env.ego().pose.pos);
            // Time for the ego to reach the diverge point pulling away at 2 m/s^2; a vehicle
            // on the outer lane that gets there from 1 s before to 1.5 s after it (or is
            // beside the ego now) conflicts.
            let t_ego = (-v + libm::sqrt(v * v + 4.0 * to_end)) / 2.0;
            let rl = map.lane(r);
            let conflict = index.lane(r).iter().any(|o| {
                matches!(o.who, Occ::Traffic(_)) && !o.overlap && {
                    let d = rl.length() - o.s;
                    let beside = (o.s - s).abs() < 2.0 * half + 1.0;
                    beside || (o.s < s && d / o.speed.max(0.5) > t_ego - 1.0 && d / o.speed.max(0.5) < t_ego + 1.5)
                }
            });
            if conflict {
                return Some(to_end);
            }
            right = rl.right;
        }
        None
    }

    /// Distance to the stop line of the next merge ahead on the route (a lane with
    /// several predecessors, e.g. a roundabout entry) when a vehicle on another branch, or
    /// one already in the merge zone, would reach the merge point within
    /// [`MERGE_AHEAD`] s before the ego or [`MERGE_BEHIND`] s after it: the ego yields
    /// there. The stop line is where the ego's lane first touches a lane of the
    /// other branch or of the road it merges into.
    fn merge_conflict(&self, env: &DrivingEnv, start: LaneId, s0: f64) -> Option<f64> {
        let map = env.map();
        let v = env.ego().speed;
        let half = 0.5 * env.params().length;
        let index = env.lane_index();
        let mut lane = start;
        let mut base = -s0; // distance from the ego to the start of `lane`
        for _ in 0..4 {
            let l = map.lane(lane);
            if base > 45.0 {
                return None;
            }
            let next = next_on_route(map, lane)?;
            let nl = map.lane(next);
            if nl.predecessors.len() > 1 {
                // Conflict lanes: every lane of the other branches and of the merged road.
                let mut conflict: [u32; 16] = [u32::MAX; 16];
                let mut nc = 0;
                for &p in nl.predecessors.iter().filter(|&&p| map.lane(p).road != l.road) {
                    for &c in &map.roads[map.lane(p).road as usize].lanes {
                        if nc < 16 {
                            conflict[nc] = c;
                            nc += 1;
                        }
                    }
                }
                let conflict = &conflict[..nc];
                // Stop line: first point of our lane inside a conflict lane (widened).
                let len = l.length();
                let mut stop = len;
                let mut t = 0.0;
                while t < len {
                    let p = l.geom.point(t, 0.0);
                    let inside = conflict.iter().chain(map.roads[nl.road as usize].lanes.iter()).any(|&c| {
                        let cl = map.lane(c);
                        let (s, d) = cl.geom.frenet(p);
                        s >= 0.0 && s <= cl.length() && d.abs() < cl.width + 0.5 && !(c == next && s < 0.5)
                    });
                    if inside {
                        stop = t;
                        break;
                    }
                    t += 1.0;
                }
                let stop_dist = base + stop - half - 1.0;
                if stop_dist < -0.5 * half {
                    // Already in the merge zone: go on.
                    return None;
                }
                // Time to reach the merge point pulling away at 1.5 m/s^2.
                let d_m = (base + len).max(0.0);
                let t_ego = (-v + libm::sqrt(v * v + 3.0 * d_m)) / 1.5;
                let stoppable = stop_dist > v * v / (2.0 * 3.5) - 0.5;
                if !stoppable {
                    return None;
                }
                let arriving = conflict.iter().any(|&c| {
                    let cl = map.lane(c);
                    index.lane(c).iter().any(|o| {
                        matches!(o.who, Occ::Traffic(_)) && {
                            let to_end = cl.length() - o.s - o.half_len;
                            let t_o = to_end.max(0.0) / o.speed.max(0.5);
                            to_end < 40.0 && t_o - t_ego > -MERGE_AHEAD && t_o - t_ego < MERGE_BEHIND
                        }
                    })
                });
                if arriving {
                    return Some(stop_dist.max(0.0) + half);
                }
            }
            base += l.length();
            lane = next;
        }
        None
    }

    /// Nearest gap (bumper to bumper, metres, and that obstacle's speed along the ego's
    /// heading) to a vehicle or object in the corridor the ego sweeps along an arc of
    /// curvature `kappa` over the next 50 m.
    fn corridor_gap(&self, env: &DrivingEnv, kappa: f64) -> Option<(f64, f64)> {
        let ego = env.ego();
        let p = env.params();
        let half = 0.5 * p.length;
        let dir = ego.pose.dir();
        let mut best: Option<(f64, f64)> = None;
        // The box's corners and edge midpoints in the ego frame: it blocks when one of them
        // lies in the band the ego sweeps, or when they lie on both sides of the band (a box
        // wider than the band across it). A rotated box's axis-aligned extent would block
        // on objects beside the ego that it can pass.
        let band = 0.5 * p.width + 0.4;
        let mut check = |obb: &crate::collision::Obb, vel: crate::math::V2, keep: f64| {
            let q = ego.pose.to_local(obb.center);
            if q.x <= -obb.radius() || q.x > 50.0 + obb.radius() {
                return;
            }
            let c = obb.corners();
            let pts = [
                c[0],
                c[1],
                c[2],
                c[3],
                (c[0] + c[1]) * 0.5,
                (c[1] + c[2]) * 0.5,
                (c[2] + c[3]) * 0.5,
                (c[3] + c[0]) * 0.5,
            ];
            let (mut left, mut right, mut inside) = (false, false, false);
            let mut x_min = f64::INFINITY;
            for w in pts {
                let r = ego.pose.to_local(w);
                if r.x <= 0.0 || r.x > 50.0 {
                    continue;
                }
                let off = r.y - 0.5 * kappa * r.x * r.x;
                inside |= off.abs() < band;
                left |= off >= band;
                right |= off <= -band;
                x_min = x_min.min(r.x);
            }
            if inside || (left && right) {
                let g = x_min - half - keep;
                if best.is_none_or(|(g0, _)| g < g0) {
                    best = Some((g, vel.dot(dir).max(0.0)));
                }
            }
        };
        for t in env.traffic().iter().filter(|t| t.active) {
            check(&t.obb(), t.vel, 0.0);
        }
        // The margin kept to static objects is a longitudinal distance only.
        for o in env.objects() {
            check(&o.obb, crate::math::V2::default(), 0.5 * STATIC_MARGIN);
        }
        best
    }

    /// The expert's action for the current state of `env`.
    pub fn act(&self, env: &DrivingEnv) -> Action {
        let map = env.map();
        let ego = env.ego();
        let p = env.params();
        let v = ego.speed;
        let cruise = self.cruise_in(env);
        let (target, here_free) = self.target_lane(env, cruise);

        // Lateral: pure pursuit on the target lane's centre line.
        let tl = map.lane(target);
        let (mut s, _) = tl.geom.frenet(ego.pose.pos);
        let ld = (4.0 + 0.5 * v).clamp(5.0, 18.0);
        s += ld;
        let mut lane = target;
        let mut guard = 0;
        while s > map.lane(lane).length() && guard < 8 {
            match next_on_route(map, lane) {
                Some(n) => {
                    s -= map.lane(lane).length();
                    lane = n;
                }
                None => {
                    s = map.lane(lane).length();
                    break;
                }
            }
            guard += 1;
        }
        let aim = map.lane(lane).geom.point(s, 0.0);
        let q = ego.pose.to_local(aim);
        let d2 = (q.x * q.x + q.y * q.y).max(1.0);
        let kappa = 2.0 * q.y / d2;
        let delta = libm::atan(kappa * p.wheelbase());
        let steer = (delta / p.max_steer).clamp(-1.0, 1.0);

        // Longitudinal: preview bends and junctions along the target lane.
        let mut v_des = cruise;
        let horizon = (v * v / (2.0 * self.b_preview) + 25.0).min(90.0);
        let (s0, _) = tl.geom.frenet(ego.pose.pos);
        let mut lane = target;
        let mut s = s0.max(0.0);
        let mut dist = 0.0;
        let mut guard = 0;
        while dist < horizon && guard < 64 {
            let l = map.lane(lane);
            let kap = l.geom.curvature().abs();
            let mut v_allow = if kap > 1e-6 { libm::sqrt(self.a_lat / kap) } else { f64::INFINITY };
            if l.kind == LaneKind::Junction {
                v_allow = v_allow.min(self.junction_speed);
            }
            let reach = libm::sqrt(v_allow * v_allow + 2.0 * self.b_preview * (dist - 2.0).max(0.0));
            v_des = v_des.min(reach);
            let step = 4.0;
            s += step;
            dist += step;
            if s > l.length() {
                match next_on_route(map, lane) {
                    Some(n) => {
                        s -= l.length();
                        lane = n;
                    }
                    None => break,
                }
            }
            guard += 1;
        }

        // Leaders: on the current and the target lane, and anything in the swept corridor.
        let half = 0.5 * p.length;
        let loc = env.ego_location();
        let index = env.lane_index();
        let mut gap: Option<(f64, f64)> = None;
        let mut take = |g: f64, speed: f64| {
            if gap.is_none_or(|(g0, _)| g < g0) {
                gap = Some((g, speed));
            }
        };
        // While changing lanes the current lane's leader is left to the corridor check,
        // so the ego can pull out from behind a standing obstacle.
        // Static obstacles are kept STATIC_MARGIN further away, so there is room to steer
        // around them from a standstill.
        let margin = |n: &Neighbour| if matches!(n.who, Some(Occ::Object(_))) { STATIC_MARGIN } else { 0.0 };
        if let Some(n) = self.leader(map, index, target, s0) {
            take(n.dist - half - margin(&n), n.speed);
        }
        if target == loc.lane {
            if let Some(n) = self.leader(map, index, loc.lane, loc.s) {
                take(n.dist - half - margin(&n), n.speed);
            }
        }
        // The lane ends before the route continues and the change has not happened yet:
        // stop before its end. Mid change toward a lane that ends too (one step of several
        // toward the route's lane), roll on up to that lane's very end (the standstill gap
        // is given back) so that the change can go on, but never past it onto a branch off
        // the route.
        let on_route = map.route_pos(map.lane(loc.lane).road).is_some();
        if on_route {
            let feasible_here = self.feasible(map, loc.lane, loc.s);
            if here_free < 1000.0 && target == loc.lane && feasible_here < ROUTE_OK {
                take(feasible_here - half, 0.0);
            }
            if target != loc.lane && map.lane(target).road == map.lane(loc.lane).road {
                let f = self.feasible(map, target, s0);
                if f < ROUTE_OK {
                    take(f - half + self.idm.s0, 0.0);
                }
            }
        }
        if let Some(d) = self.exit_conflict(env) {
            take(d - half, 0.0);
        }
        if let Some(d) = self.merge_conflict(env, target, s0) {
            take(d - half, 0.0);
        }
        // Something standing close ahead on the pursuit arc, with the ego almost stopped:
        // from a standstill the arc barely bends, so the ego would wait for good. If the
        // tightest arc toward the target side clears it, take that arc at a crawl.
        let mut steer = steer;
        let mut path = self.corridor_gap(env, kappa);
        if v < ESCAPE_SPEED && kappa != 0.0 && path.is_some_and(|(g, vl)| g < ESCAPE_GAP && vl < 0.5) {
            let k_full = kappa.signum() * libm::tan(p.max_steer) / p.wheelbase();
            let alt = self.corridor_gap(env, k_full);
            let g_now = path.map_or(FAR, |(g, _)| g);
            if alt.is_none_or(|(g, _)| g > g_now + 3.0) {
                steer = kappa.signum();
                path = alt;
                v_des = v_des.min(ESCAPE_SPEED);
            }
        }
        if let Some((g, vl)) = path {
            take(g, vl);
        }
        let free = 1.0 - pow4(v / v_des.max(0.5));
        let inter = match gap {
            Some((g, vl)) => {
                let ss = crate::traffic::idm_desired_gap(&self.idm, v, v - vl) / g.max(0.1);
                ss * ss
            }
            None => 0.0,
        };
        let a = (self.idm.a_max * (free - inter)).clamp(-p.max_brake, p.max_accel);
        Action::new(steer as f32, p.command_of(a))
    }
}
