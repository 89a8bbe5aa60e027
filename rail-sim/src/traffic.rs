//! Traffic: IDM car following, MOBIL lane changes, spawning, and the per-lane occupancy
//! index that makes leader/follower look-ups cheap.
//!
//! Traffic vehicles live in lane coordinates `(lane, s, d)`: `d` is a lateral offset from
//! the lane centre that is non-zero only while a lane change is in progress (it decays to
//! zero at [`LANE_CHANGE_SPEED`]). Their world pose is derived from the lane geometry.

use crate::collision::Obb;
use crate::map::{LaneId, LaneKind, Map};
use crate::math::{Pose, V2};
use crate::objects::StaticObject;
use crate::rng::Rng;

/// Top lateral speed of a lane change, m/s (3.5 m in about 3 s).
pub const LANE_CHANGE_SPEED: f64 = 1.2;
/// Steps between two MOBIL evaluations of one vehicle (staggered across vehicles).
pub const MOBIL_PERIOD: u32 = 10;
/// Look-ahead of leader searches, metres.
pub const LOOKAHEAD: f64 = 120.0;

/// Critical gap of a ring entry, seconds: an entering vehicle passes its stop line only
/// when every vehicle of the ring stream reaches the conflict zone at least this long
/// after the entering vehicle reaches the stop line (or has left the zone before). The
/// HCM's critical headway at single-lane roundabouts is 4.1-5.2 s; ours is at the low
/// end because the ring is entered tangentially, without a crossing movement.
pub const CRITICAL_GAP: f64 = 4.0;
/// What waiting brings the critical gap down to, seconds (impatience, as in SUMO's and
/// VISSIM's gap models): it shrinks by [`IMPATIENCE`] per second of waiting at the stop
/// line, so no entry waits for ever even at a busy ring. Gaps to the ego are never
/// shortened: traffic does not force its way in front of the ego.
pub const CRITICAL_GAP_MIN: f64 = 2.0;
/// Shrinking of the critical gap per second of waiting.
pub const IMPATIENCE: f64 = 0.2;

/// Critical lag gap of a merge from an acceleration lane, seconds: a merging vehicle
/// moves onto the main lane only when the vehicle that would follow it there is at
/// least this long (at its own speed) behind it, and the lead gap is at least
/// [`MERGE_LEAD_GAP`]. Freeway merges accept shorter gaps than ring entries because both
/// streams move the same way (the HCM's ramp-merge critical gaps are 1.4-2.5 s front to
/// front, about 1-2 s rear to front).
pub const MERGE_GAP: f64 = 1.5;
/// Lead gap of a merge, seconds (at the merging vehicle's speed).
pub const MERGE_LEAD_GAP: f64 = 0.5;

/// IDM parameters (MetaDrive `IDMPolicy`: `ACC_FACTOR` 1, `DEACC_FACTOR` -5,
/// `DISTANCE_WANTED` 10 m, `TIME_WANTED` 1.5 s, `DELTA` 10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdmParams {
    /// Maximum acceleration, m/s^2.
    pub a_max: f64,
    /// Comfortable deceleration, m/s^2 (> 0).
    pub b: f64,
    /// Minimum bumper-to-bumper gap, metres.
    pub s0: f64,
    /// Desired time headway, seconds.
    pub t: f64,
    /// Strongest braking the model may command, m/s^2 (> 0).
    pub b_max: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self { a_max: 1.0, b: 5.0, s0: 10.0, t: 1.5, b_max: 9.0 }
    }
}

/// MOBIL parameters (politeness, threshold and the safety bound on the new follower's
/// braking, highway-env's `LANE_CHANGE_MAX_BRAKING_IMPOSED` = 2 m/s^2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MobilParams {
    /// Weight of the other vehicles' acceleration change.
    pub politeness: f64,
    /// Minimum incentive, m/s^2.
    pub threshold: f64,
    /// The new follower may be made to brake at most this hard, m/s^2.
    pub b_safe: f64,
}

impl Default for MobilParams {
    fn default() -> Self {
        Self { politeness: 0.3, threshold: 0.2, b_safe: 2.0 }
    }
}

/// `x^10` by multiplications (bit-identical everywhere, unlike `powf`).
#[inline]
fn pow10(x: f64) -> f64 {
    let x2 = x * x;
    let x4 = x2 * x2;
    x4 * x4 * x2
}

/// IDM's desired gap `s*`.
#[inline]
pub fn idm_desired_gap(p: &IdmParams, v: f64, dv: f64) -> f64 {
    p.s0 + (v * p.t + v * dv / (2.0 * libm::sqrt(p.a_max * p.b))).max(0.0)
}

/// IDM acceleration at speed `v` with desired speed `v0`, and a leader at bumper gap
/// `gap` approached at `dv = v - v_leader` (`None`: free road). Saturated to
/// `[-b_max, a_max]`.
#[inline]
pub fn idm(p: &IdmParams, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
    let free = 1.0 - pow10(v / v0.max(0.1));
    let inter = match leader {
        Some((gap, dv)) => {
            let ss = idm_desired_gap(p, v, dv) / gap.max(0.01);
            ss * ss
        }
        None => 0.0,
    };
    (p.a_max * (free - inter)).clamp(-p.b_max, p.a_max)
}

/// Who occupies a slot of the lane index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Occ {
    /// Traffic vehicle by index.
    Traffic(u16),
    /// The ego.
    Ego,
    /// Static object by index.
    Object(u16),
}

/// One entry of the lane index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occupant {
    /// Lane.
    pub lane: LaneId,
    /// Longitudinal position of the centre on that lane.
    pub s: f64,
    /// Half length along the lane.
    pub half_len: f64,
    /// Speed along the lane, m/s.
    pub speed: f64,
    /// Who.
    pub who: Occ,
    /// Entered because the occupant physically overlaps this lane while driving on a
    /// crossing one (see [`crate::map::Lane::overlaps`]), not because it drives on it.
    pub overlap: bool,
}

/// A leader or follower found by the index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Distance from the query point to the neighbour's near end (rear for a leader,
    /// front for a follower), metres along the lanes.
    pub dist: f64,
    /// Its speed.
    pub speed: f64,
    /// Who (`None` for the virtual wall at the end of a merge lane).
    pub who: Option<Occ>,
}

/// Everything on each lane, sorted by `s`; rebuilt every step without allocating.
#[derive(Clone, Debug, Default)]
pub struct LaneIndex {
    entries: Vec<Occupant>,
    sorted: Vec<Occupant>,
    start: Vec<u32>,
    cursor: Vec<u32>,
}

impl LaneIndex {
    /// An index for `lanes` lanes.
    pub fn new(lanes: usize) -> Self {
        Self {
            entries: Vec::with_capacity(256),
            sorted: Vec::with_capacity(256),
            start: vec![0; lanes + 1],
            cursor: Vec::with_capacity(lanes),
        }
    }

    /// Forget everything (keeps capacity).
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Add an occupant.
    pub fn push(&mut self, o: Occupant) {
        self.entries.push(o);
    }

    /// Group by lane (counting sort) and sort each lane by `s` (insertion sort: a few
    /// entries per lane, nearly sorted from the last step). Ties are broken by identity,
    /// so the order, and everything that depends on it, is deterministic.
    pub fn finish(&mut self) {
        let n = self.start.len() - 1;
        self.start.fill(0);
        for o in &self.entries {
            self.start[o.lane as usize + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.sorted.clear();
        self.sorted.resize(
            self.entries.len(),
            Occupant { lane: 0, s: 0.0, half_len: 0.0, speed: 0.0, who: Occ::Ego, overlap: false },
        );
        self.cursor.clear();
        self.cursor.extend_from_slice(&self.start[..n]);
        for o in &self.entries {
            let c = &mut self.cursor[o.lane as usize];
            self.sorted[*c as usize] = *o;
            *c += 1;
        }
        let key = |o: &Occupant| match o.who {
            Occ::Ego => 0u32,
            Occ::Traffic(i) => 1 + i as u32,
            Occ::Object(i) => 100_000 + i as u32,
        };
        let less = |a: &Occupant, b: &Occupant| a.s < b.s || (a.s == b.s && key(a) < key(b));
        for lane in 0..n {
            let seg = &mut self.sorted[self.start[lane] as usize..self.start[lane + 1] as usize];
            for i in 1..seg.len() {
                let mut j = i;
                while j > 0 && less(&seg[j], &seg[j - 1]) {
                    seg.swap(j, j - 1);
                    j -= 1;
                }
            }
        }
        core::mem::swap(&mut self.entries, &mut self.sorted);
    }

    /// Occupants of `lane`, by increasing `s`.
    #[inline]
    pub fn lane(&self, lane: LaneId) -> &[Occupant] {
        let a = self.start[lane as usize] as usize;
        let b = self.start[lane as usize + 1] as usize;
        &self.entries[a..b]
    }

    /// All occupants.
    pub fn all(&self) -> &[Occupant] {
        &self.entries
    }

    /// The first occupant ahead of `s` on `lane` and then on the lanes `next` chooses
    /// (`next(lane)` is the lane after `lane`), up to `max_dist`. The end of a merge lane
    /// counts as a standing wall.
    pub fn leader(
        &self,
        map: &Map,
        lane: LaneId,
        s: f64,
        exclude: Occ,
        max_dist: f64,
        next: impl FnMut(LaneId) -> Option<LaneId>,
    ) -> Option<Neighbour> {
        self.leader_filtered(map, lane, s, exclude, max_dist, true, next)
    }

    /// [`Self::leader`], optionally ignoring the entries of occupants that only overlap
    /// the lanes (`with_overlaps = false`).
    #[allow(clippy::too_many_arguments)]
    pub fn leader_filtered(
        &self,
        map: &Map,
        lane: LaneId,
        s: f64,
        exclude: Occ,
        max_dist: f64,
        with_overlaps: bool,
        next: impl FnMut(LaneId) -> Option<LaneId>,
    ) -> Option<Neighbour> {
        self.leader_where(map, lane, s, max_dist, |o| o.who != exclude && (with_overlaps || !o.overlap), next)
    }

    /// The first occupant ahead of `s` that `accept` admits, searched as [`Self::leader`].
    pub fn leader_where(
        &self,
        map: &Map,
        lane: LaneId,
        s: f64,
        max_dist: f64,
        accept: impl Fn(&Occupant) -> bool,
        mut next: impl FnMut(LaneId) -> Option<LaneId>,
    ) -> Option<Neighbour> {
        let mut lane = lane;
        let mut base = -s; // distance from the query point to s = 0 of `lane`
        let mut first = true;
        loop {
            for o in self.lane(lane) {
                if (!first || o.s > s) && accept(o) {
                    return Some(Neighbour { dist: base + o.s - o.half_len, speed: o.speed, who: Some(o.who) });
                }
            }
            let l = map.lane(lane);
            base += l.length();
            if base > max_dist {
                return None;
            }
            match next(lane) {
                Some(n) => lane = n,
                None => {
                    if l.kind == LaneKind::Merge {
                        return Some(Neighbour { dist: base, speed: 0.0, who: None });
                    }
                    return None;
                }
            }
            first = false;
        }
    }

    /// The last occupant behind `s` on `lane` (then on its first predecessor), up to
    /// `max_dist`.
    pub fn follower(&self, map: &Map, lane: LaneId, s: f64, exclude: Occ, max_dist: f64) -> Option<Neighbour> {
        for o in self.lane(lane).iter().rev() {
            if o.who != exclude && o.s <= s {
                return Some(Neighbour { dist: s - o.s - o.half_len, speed: o.speed, who: Some(o.who) });
            }
        }
        let l = map.lane(lane);
        let prev = *l.predecessors.first()?;
        let pl = map.lane(prev);
        let base = s + pl.length();
        if s > max_dist {
            return None;
        }
        self.lane(prev).iter().rev().find(|o| o.who != exclude).map(|o| Neighbour {
            dist: base - o.s - o.half_len,
            speed: o.speed,
            who: Some(o.who),
        })
    }
}

/// A traffic vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrafficVehicle {
    /// Current lane.
    pub lane: LaneId,
    /// Longitudinal position on it.
    pub s: f64,
    /// Lateral offset from the lane centre (non-zero during a lane change).
    pub d: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Desired speed, m/s.
    pub v0: f64,
    /// The lane it will take after this one.
    pub next: Option<LaneId>,
    /// Still in the simulation (false once it drove off a stub).
    pub active: bool,
    /// Waiting for the ego to come near (MetaDrive's "trigger" traffic mode).
    pub dormant: bool,
    /// Block it was spawned in.
    pub block: u16,
    /// Length, metres.
    pub length: f64,
    /// Width, metres.
    pub width: f64,
    /// World pose (derived).
    pub pose: Pose,
    /// World velocity (derived).
    pub vel: V2,
    /// Acceleration applied last step.
    pub accel: f64,
    /// Steps until it may consider another lane change.
    pub lc_cooldown: u16,
    /// Steps it has stood waiting for a gap at a ring entry; see [`CRITICAL_GAP`].
    pub wait: u16,
    /// A slow mover.
    pub slow: bool,
    /// Its box (derived, cached with the pose).
    pub obb: Obb,
}

impl TrafficVehicle {
    /// Length and width of a traffic car (MetaDrive's default vehicle), metres.
    pub const SIZE: (f64, f64) = (4.515, 1.852);

    /// An awake car of [`TrafficVehicle::SIZE`] centred on lane `lane` at `s`, driving at
    /// `speed` toward `v0`, taking `next` after this lane; pose and box derived.
    pub fn new(map: &Map, lane: LaneId, s: f64, speed: f64, v0: f64, next: Option<LaneId>) -> Self {
        let (length, width) = Self::SIZE;
        let mut v = TrafficVehicle {
            lane,
            s,
            d: 0.0,
            speed,
            v0,
            next,
            active: true,
            dormant: false,
            block: map.lane(lane).block,
            length,
            width,
            pose: Pose::default(),
            vel: V2::default(),
            accel: 0.0,
            lc_cooldown: 0,
            wait: 0,
            slow: false,
            obb: Obb::new(Pose::default(), length, width),
        };
        v.update_pose(map, 0.0);
        v
    }

    /// Its box.
    #[inline]
    pub fn obb(&self) -> Obb {
        self.obb
    }

    /// Recompute the world pose from lane coordinates.
    pub fn update_pose(&mut self, map: &Map, d_rate: f64) {
        let lane = map.lane(self.lane);
        let (pos, lane_dir, h) = lane.geom.frame(self.s, self.d);
        let (heading, dir) = if d_rate == 0.0 {
            (h, lane_dir)
        } else {
            // (The floor keeps a creeping car's yaw small: 4 deg at 0.3 m/s sideways.)
            let yaw = libm::atan2(d_rate, self.speed.max(4.0));
            (h + yaw, V2::from_angle(h + yaw))
        };
        self.pose = Pose { pos, heading };
        self.vel = dir * self.speed;
        self.obb = Obb { center: self.pose.pos, axis: dir, half: V2::new(0.5 * self.length, 0.5 * self.width) };
    }
}

/// Pick the lane after `lane` at random among its successors.
pub fn choose_next(map: &Map, lane: LaneId, rng: &mut Rng) -> Option<LaneId> {
    let succ = &map.lane(lane).successors;
    match succ.len() {
        0 => None,
        1 => Some(succ[0]),
        n => Some(succ[rng.below(n)]),
    }
}

/// Seconds a vehicle has waited, from its step count (the step is 0.1 s).
fn dt_wait(wait: u16) -> f64 {
    0.1 * wait as f64
}

/// The critical gap after waiting `waited` seconds at the stop line.
pub fn critical_gap(waited: f64) -> f64 {
    (CRITICAL_GAP - IMPATIENCE * waited).max(CRITICAL_GAP_MIN)
}

/// Gap acceptance at a ring entry: the distance from vehicle `i`'s front to the stop line
/// of the entry it is on or is about to take, when the ring stream leaves no acceptable
/// gap and the vehicle can still stop before the line; `None` when it may go (or is
/// past the line, or no entry is near).
///
/// The entering vehicle reaches the stop line after `t_v` (its speed, accelerating at
/// 1 m/s^2). A ring vehicle at distance `d_in` from the conflict zone of its lane and
/// `d_out` from the zone's end, at speed `u`, is in the zone during
/// `[d_in/u, d_out/u]`; the gap is acceptable when every such interval ends before `t_v`
/// or starts after `t_v + critical_gap`. Ring vehicles one lane upstream whose next lane
/// is a conflict lane count too.
pub fn entry_stop(map: &Map, veh: &[TrafficVehicle], index: &LaneIndex, i: usize, waited: f64) -> Option<f64> {
    let v = &veh[i];
    let half = 0.5 * v.length;
    let here = map.lane(v.lane);
    let (entry, before) = if !here.yields.is_empty() {
        (here, 0.0)
    } else {
        let n = map.lane(v.next?);
        if n.yields.is_empty() {
            return None;
        }
        (n, here.length() - v.s)
    };
    let s_on_entry = if before > 0.0 { -before } else { v.s };
    let to_line = entry.stop_line - (s_on_entry + half);
    // Too far to matter, past the line, or unable to stop before it even at IDM's
    // strongest braking (9 m/s^2).
    if !(-0.5..=60.0).contains(&to_line) || to_line < v.speed * v.speed / (2.0 * 9.0) - 0.5 {
        return None;
    }
    let t_v = to_line.max(0.0) / v.speed.max(1.0);
    let gap_traffic = critical_gap(waited);
    let me = Occ::Traffic(i as u16);
    let conflict = |o: &Occupant, d_in: f64, d_out: f64| -> bool {
        if o.overlap || o.who == me {
            return false;
        }
        let gap = match o.who {
            Occ::Traffic(_) => gap_traffic,
            Occ::Ego => CRITICAL_GAP,
            Occ::Object(_) => return false,
        };
        let u = o.speed.max(0.1);
        let (t_in, t_out) = (d_in / u, d_out / u);
        !(t_out < t_v || t_in > t_v + gap)
    };
    for &(c, z0, z1) in &entry.yields {
        let cl = map.lane(c);
        for o in index.lane(c) {
            if conflict(o, z0 - (o.s + o.half_len), z1 - (o.s - o.half_len)) {
                return Some(to_line);
            }
        }
        for &p in &cl.predecessors {
            let pl = map.lane(p);
            if pl.kind != LaneKind::Ring {
                continue;
            }
            let pre = pl.length();
            for o in index.lane(p) {
                let heads_here = match o.who {
                    Occ::Traffic(j) => veh[j as usize].next == Some(c),
                    _ => true,
                };
                let back = pre - o.s;
                if heads_here && back < 60.0 && conflict(o, z0 + back - o.half_len, z1 + back + o.half_len) {
                    return Some(to_line);
                }
            }
        }
    }
    None
}

/// The traffic model: parameters plus the per-step update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrafficModel {
    /// Car following.
    pub idm: IdmParams,
    /// Lane changes.
    pub mobil: MobilParams,
}

/// Desired speed of an occupant (for MOBIL's view of the followers).
fn desired_speed(veh: &[TrafficVehicle], who: Occ, ego_v0: f64) -> Option<f64> {
    match who {
        Occ::Traffic(j) => Some(veh[j as usize].v0),
        Occ::Ego => Some(ego_v0),
        Occ::Object(_) => None,
    }
}

impl TrafficModel {
    /// IDM acceleration of vehicle `i` given the index.
    fn accel(&self, map: &Map, veh: &[TrafficVehicle], index: &LaneIndex, i: usize) -> f64 {
        let v = &veh[i];
        let me = Occ::Traffic(i as u16);
        let dir = v.pose.dir();
        // A vehicle mid lane change is indexed on both lanes, and on lanes of different
        // curvature the projected positions disagree: two vehicles could each find the
        // other ahead and wait for each other forever. Only a vehicle whose centre is
        // really ahead along our heading counts as our leader.
        let ahead = |o: &Occupant| match o.who {
            Occ::Traffic(j) if o.who != me => (veh[j as usize].pose.pos - v.pose.pos).dot(dir) > 0.0,
            w => w != me,
        };
        let mut hop = 0;
        let leader = index.leader_where(map, v.lane, v.s, LOOKAHEAD, ahead, |l| {
            hop += 1;
            if hop == 1 && l == v.lane {
                v.next
            } else {
                map.lane(l).successors.first().copied()
            }
        });
        let mut lead = leader.map(|n| (n.dist - 0.5 * v.length, v.speed - n.speed));
        // No gap in the ring stream yet: the stop line is a standing leader.
        if let Some(stop) = entry_stop(map, veh, index, i, dt_wait(v.wait)) {
            if lead.is_none_or(|(g, _)| stop < g) {
                lead = Some((stop.max(0.0), v.speed));
            }
        }
        idm(&self.idm, v.speed, v.v0, lead)
    }

    /// MOBIL: should vehicle `i` move to `target`? Returns the Frenet position there.
    pub fn mobil(
        &self,
        map: &Map,
        veh: &[TrafficVehicle],
        index: &LaneIndex,
        i: usize,
        target: LaneId,
        ego_v0: f64,
    ) -> Option<(f64, f64)> {
        let me = &veh[i];
        let tl = map.lane(target);
        // Nobody changes onto an in-ramp's acceleration lane: it ends, and a car that
        // stopped there at its end would have nowhere to go.
        if tl.kind == LaneKind::Junction || tl.kind == LaneKind::Merge {
            return None;
        }
        let (st, dt) = tl.geom.frenet(me.pose.pos);
        if st < 0.0 || st > tl.length() {
            return None;
        }
        let half = 0.5 * me.length;
        let id = Occ::Traffic(i as u16);
        let lead = index.leader(map, target, st, id, LOOKAHEAD, |l| map.lane(l).successors.first().copied());
        let foll = index.follower(map, target, st, id, 60.0);
        let gap_f = lead.map(|n| n.dist - half);
        let gap_b = foll.map(|n| n.dist - half);
        if gap_f.is_some_and(|g| g < 2.0) || gap_b.is_some_and(|g| g < 2.0) {
            return None;
        }
        // A merge from an acceleration lane is also a gap acceptance: the new follower
        // must be the critical lag gap behind and the leader the lead gap ahead, on top of
        // MOBIL's braking bound, which alone lets a merging car that is faster than the
        // main-lane traffic cut in at a few metres.
        if map.lane(me.lane).kind == LaneKind::Merge {
            if let (Some(f), Some(gb)) = (foll, gap_b) {
                if gb < MERGE_GAP * f.speed {
                    return None;
                }
            }
            if gap_f.is_some_and(|g| g < MERGE_LEAD_GAP * me.speed) {
                return None;
            }
        }
        // Safety: the new follower must not have to brake harder than b_safe.
        let mut follower_gain = 0.0;
        if let (Some(f), Some(gb)) = (foll, gap_b) {
            if let Some(fv0) = f.who.and_then(|w| desired_speed(veh, w, ego_v0)) {
                let fl_lead_before = lead.map(|n| (n.dist + f.dist, f.speed - n.speed));
                let before = idm(&self.idm, f.speed, fv0, fl_lead_before);
                let after = idm(&self.idm, f.speed, fv0, Some((gb, f.speed - me.speed)));
                if after < -self.mobil.b_safe {
                    return None;
                }
                follower_gain = after - before;
            }
        }
        let a_before = self.accel(map, veh, index, i);
        let a_after = idm(&self.idm, me.speed, me.v0, lead.map(|n| (n.dist - half, me.speed - n.speed)));
        // The old follower gains the gap we leave.
        let mut old_gain = 0.0;
        if let Some(of) = index.follower(map, me.lane, me.s, id, 60.0) {
            if let Some(ofv0) = of.who.and_then(|w| desired_speed(veh, w, ego_v0)) {
                let my_gap = of.dist - half;
                let before = idm(&self.idm, of.speed, ofv0, Some((my_gap.max(0.1), of.speed - me.speed)));
                let after_lead =
                    index.leader(map, me.lane, me.s, id, LOOKAHEAD, |l| map.lane(l).successors.first().copied());
                let after = idm(&self.idm, of.speed, ofv0, after_lead.map(|n| (n.dist + of.dist, of.speed - n.speed)));
                old_gain = after - before;
            }
        }
        let incentive = a_after - a_before + self.mobil.politeness * (follower_gain + old_gain);
        (incentive > self.mobil.threshold).then_some((st, dt))
    }

    /// Advance all active, non-dormant vehicles by `dt`. `index` must describe the current
    /// state (traffic, ego and objects).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        map: &Map,
        veh: &mut [TrafficVehicle],
        index: &LaneIndex,
        accel_buf: &mut Vec<f64>,
        rng: &mut Rng,
        dt: f64,
        step: u32,
        ego_v0: f64,
    ) {
        accel_buf.clear();
        for i in 0..veh.len() {
            let a = if veh[i].active && !veh[i].dormant { self.accel(map, veh, index, i) } else { 0.0 };
            accel_buf.push(a);
        }
        // Lane-change decisions, all taken on the same snapshot.
        for i in 0..veh.len() {
            let v = veh[i];
            if !v.active || v.dormant || v.d.abs() > 0.2 || v.lc_cooldown > 0 {
                continue;
            }
            // (`is_multiple_of` needs Rust 1.87; the workspace supports 1.85.)
            #[allow(clippy::manual_is_multiple_of)]
            if (step + i as u32) % MOBIL_PERIOD != 0 {
                continue;
            }
            let lane = map.lane(v.lane);
            if lane.kind == LaneKind::Junction {
                continue;
            }
            let mut best: Option<(LaneId, f64, f64)> = None;
            for t in [lane.left, lane.right].into_iter().flatten() {
                if let Some((st, dt_)) = self.mobil(map, veh, index, i, t, ego_v0) {
                    if best.is_none() {
                        best = Some((t, st, dt_));
                    }
                }
            }
            if let Some((t, st, d)) = best {
                let w = &mut veh[i];
                w.lane = t;
                w.s = st;
                w.d = d;
                w.next = choose_next(map, t, rng);
                w.lc_cooldown = 30;
            }
        }
        for (i, w) in veh.iter_mut().enumerate() {
            if !w.active || w.dormant {
                continue;
            }
            let a = accel_buf[i];
            let v1 = (w.speed + a * dt).max(0.0);
            w.wait = if v1 < 0.5 && !map.lane(w.lane).yields.is_empty()
                || w.next.is_some_and(|n| v1 < 0.5 && !map.lane(n).yields.is_empty())
            {
                w.wait.saturating_add(1)
            } else {
                0
            };
            let ds = 0.5 * (w.speed + v1) * dt;
            w.accel = (v1 - w.speed) / dt;
            w.speed = v1;
            w.s += ds;
            w.lc_cooldown = w.lc_cooldown.saturating_sub(1);
            // Lateral speed is bounded by the forward speed (at most a 15 deg yaw), but a car
            // that stops mid change still creeps on to its lane (0.3 m/s) rather than stand
            // across two lanes, blocking both; its box is then turned by a few degrees only
            // (see `update_pose`), not swung across the lanes.
            let lat = LANE_CHANGE_SPEED.min((0.27 * w.speed).max(0.3));
            let step_d = (lat * dt).min(w.d.abs());
            let d_rate = -w.d.signum() * step_d / dt;
            w.d -= w.d.signum() * step_d;
            loop {
                let len = map.lane(w.lane).length();
                if w.s <= len {
                    break;
                }
                match w.next {
                    Some(n) => {
                        w.s -= len;
                        w.lane = n;
                        w.next = choose_next(map, n, rng);
                    }
                    None => {
                        if map.lane(w.lane).kind == LaneKind::Merge {
                            w.s = len;
                            w.speed = 0.0;
                        } else {
                            w.active = false;
                        }
                        break;
                    }
                }
            }
            if w.active {
                w.update_pose(map, d_rate);
            }
        }
    }
}

/// Spawn traffic MetaDrive-style: on every block but the first, each non-junction lane
/// gets `ceil(density * n)` vehicles on a random subset of its `n` slots spaced 10 m
/// apart; spawns that would overlap an object, another vehicle or `keep_clear` are
/// dropped. A fraction `slow_prob` are slow movers.
#[allow(clippy::too_many_arguments)]
pub fn spawn_traffic(
    map: &Map,
    objects: &[StaticObject],
    density: f64,
    v_normal: f64,
    v_slow: f64,
    slow_prob: f64,
    keep_clear: &Obb,
    rng: &mut Rng,
) -> Vec<TrafficVehicle> {
    let (length, width) = TrafficVehicle::SIZE;
    let mut out: Vec<TrafficVehicle> = Vec::new();
    if density <= 0.0 {
        return out;
    }
    let mut slots: Vec<f64> = Vec::new();
    for lane in &map.lanes {
        if lane.block == 0 || lane.kind == LaneKind::Junction {
            continue;
        }
        let n = (lane.length() / 10.0) as usize;
        slots.clear();
        slots.extend((0..n).map(|i| i as f64 * 10.0 + 0.5 * length));
        for i in (1..slots.len()).rev() {
            let j = rng.below(i + 1);
            slots.swap(i, j);
        }
        let take = ((density * n as f64).ceil() as usize).min(n);
        for &s in &slots[..take] {
            if s > lane.length() - 0.5 * length {
                continue;
            }
            let slow = rng.chance(slow_prob);
            let v0 = if slow { v_slow } else { v_normal * rng.uniform(0.9, 1.1) };
            let mut v = TrafficVehicle::new(map, lane.id, s, v0, v0, choose_next(map, lane.id, rng));
            v.dormant = true;
            v.slow = slow;
            // Grow the box so spawns keep a margin from each other and from objects.
            let grown = Obb::new(v.pose, length + 6.0, width + 0.6);
            let clash = objects.iter().any(|o| grown.overlaps(&o.obb))
                || out.iter().any(|u| grown.overlaps(&u.obb()))
                || grown.overlaps(keep_clear);
            if !clash {
                out.push(v);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idm_free_road_and_standstill() {
        let p = IdmParams::default();
        assert!((idm(&p, 0.0, 10.0, None) - 1.0).abs() < 1e-12);
        assert!(idm(&p, 10.0, 10.0, None).abs() < 1e-12);
        // Stopped at exactly the minimum gap behind a stopped leader: balanced.
        assert!((idm(&p, 0.0, 10.0, Some((p.s0, 0.0))) - 0.0).abs() < 1e-12);
        // Closer than s0: brakes (here saturated at b_max).
        assert!(idm(&p, 0.0, 10.0, Some((2.0, 0.0))) < -1.0);
    }
}
