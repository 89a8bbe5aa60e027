//! [`DrivingEnv`]: the driving task as an [`Env`], with the hooks RAIL, the simulated
//! human and the attack models need.

use std::sync::Arc;

use crate::collision::Obb;
use crate::config::{ConfigError, SimConfig};
use crate::env::{Env, StepOutcome};
use crate::expert::Expert;
use crate::geometry::Reference;
use crate::lidar::{Lidar, Scan, LIDAR_BEAMS};
use crate::map::{generate, LaneKind, Located, Map};
use crate::math::{wrap, Pose, V2};
use crate::objects::{place_objects, StaticObject};
use crate::observation::{self as ob, signed01, unit01, LaneCommand, ObsVersion};
use crate::perception::{most_threatening, PerceivedClass, PerceivedObject};
use crate::rng::Rng;
use crate::traffic::{spawn_traffic, LaneIndex, Occ, Occupant, TrafficModel, TrafficVehicle};
use crate::vehicle::{EgoState, VehicleParams};
use rail_core::{Action, CueInputs};

/// Where the ego spawns along its lane, metres (MetaDrive's spawn longitude 5 m, measured
/// here to the ego's centre plus half a length).
pub const SPAWN_S: f64 = 5.0 + 0.5 * 4.515;
/// Distance before the end of the route that counts as arrival, metres (MetaDrive 5 m).
pub const ARRIVAL_MARGIN: f64 = 5.0;

/// Everything generated from a scene seed; immutable, shared between clones.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The seed.
    pub seed: u64,
    /// Road network and route.
    pub map: Map,
    /// Static objects.
    pub objects: Vec<StaticObject>,
    /// Traffic at the start of the episode.
    pub traffic: Vec<TrafficVehicle>,
    /// The ego at the start.
    pub ego: EgoState,
    /// The ego's start lane.
    pub ego_lane: u32,
    /// Lane-index entries of the static objects (they never move).
    pub object_occupants: Vec<Occupant>,
}

impl Scene {
    /// Generate the scene of `seed` under `cfg` (assumed valid).
    pub fn generate(cfg: &SimConfig, seed: u64) -> Scene {
        let map = generate(&cfg.map_config(), seed);
        let mut rng_obj = Rng::new(seed, 0x004F_424A); // "OBJ"
        let objects = place_objects(&map, cfg.accident_prob, &mut rng_obj);
        let mut rng_ego = Rng::new(seed, 0x0045_474F); // "EGO"
        let spawn = map.spawn_lanes();
        let ego_lane = spawn[rng_ego.below(spawn.len())];
        let lane = map.lane(ego_lane);
        let pose = Pose { pos: lane.geom.point(SPAWN_S, 0.0), heading: lane.geom.heading(SPAWN_S) };
        let ego = EgoState::new(pose, 0.0);
        let p = VehicleParams::default();
        let keep_clear = Obb::new(pose, p.length + 20.0, p.width + 1.0);
        let mut rng_tr = Rng::new(seed, 0x0054_5246); // "TRF"
        let traffic = spawn_traffic(
            &map,
            &objects,
            cfg.traffic_density,
            cfg.traffic_speed_kmh / 3.6,
            cfg.slow_mover_speed_kmh / 3.6,
            cfg.slow_mover_prob,
            &keep_clear,
            &mut rng_tr,
        );
        let object_occupants = object_occupants(&map, &objects);
        Scene { seed, map, objects, traffic, ego, ego_lane, object_occupants }
    }
}

/// Right of way where lanes cross: the ring first.
fn priority(kind: LaneKind) -> u8 {
    match kind {
        LaneKind::Ring => 2,
        _ => 1,
    }
}

/// Index entries of static objects: on their lane, and on a neighbouring lane when they
/// reach well over the lane line.
pub fn object_occupants(map: &Map, objects: &[StaticObject]) -> Vec<Occupant> {
    let mut out = Vec::new();
    for (j, o) in objects.iter().enumerate() {
        let lane = map.lane(o.lane);
        let (s, l) = lane.geom.frenet(o.pose.pos);
        let half_len = 0.5 * o.kind.size().0;
        let half_w = 0.5 * o.kind.size().1;
        out.push(Occupant { lane: o.lane, s, half_len, speed: 0.0, who: Occ::Object(j as u16), overlap: false });
        let margin = 0.5 * lane.width + 0.5 - half_w;
        for (side, nb) in [(1.0, lane.left), (-1.0, lane.right)] {
            if let Some(nb) = nb {
                if l * side > margin {
                    let (s2, _) = map.lane(nb).geom.frenet(o.pose.pos);
                    out.push(Occupant {
                        lane: nb,
                        s: s2,
                        half_len,
                        speed: 0.0,
                        who: Occ::Object(j as u16),
                        overlap: false,
                    });
                }
            }
        }
    }
    out
}

/// Per-step diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Reached the destination.
    pub success: bool,
    /// Hit a traffic vehicle.
    pub crash_vehicle: bool,
    /// Hit a static object.
    pub crash_object: bool,
    /// Left the road.
    pub out_of_road: bool,
    /// Ran out of steps.
    pub timeout: bool,
    /// Speed, m/s.
    pub speed: f32,
    /// Longitudinal acceleration, m/s^2.
    pub accel_long: f32,
    /// Lateral acceleration, m/s^2.
    pub accel_lat: f32,
    /// Route completion in `[0, 1]`.
    pub route_completion: f32,
    /// Safety cost of this step.
    pub cost: f32,
    /// Steps taken in this episode.
    pub step: u32,
}

impl StepInfo {
    /// A crash of either kind.
    pub fn crash(&self) -> bool {
        self.crash_vehicle || self.crash_object
    }

    /// How an episode whose last step this is ended, by the first that holds of
    /// `arrived`, `crash_vehicle`, `crash_object`, `out_of_road`, else `timeout` (the
    /// names of the evaluation's episode-end counts).
    pub fn end_name(&self) -> &'static str {
        if self.success {
            "arrived"
        } else if self.crash_vehicle {
            "crash_vehicle"
        } else if self.crash_object {
            "crash_object"
        } else if self.out_of_road {
            "out_of_road"
        } else {
            "timeout"
        }
    }
}

/// A safety event predicted by [`DrivingEnv::predict_danger`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Danger {
    /// A collision with a vehicle.
    CrashVehicle,
    /// A collision with an object.
    CrashObject,
    /// Leaving the road.
    OutOfRoad,
}

/// The driving environment. See the crate docs for the model and the observation layout
/// in [`crate::observation`].
#[derive(Clone, Debug)]
pub struct DrivingEnv {
    cfg: SimConfig,
    params: VehicleParams,
    model: TrafficModel,
    lidar: Lidar,
    expert: Expert,
    scene: Arc<Scene>,
    ego: EgoState,
    ego_loc: Located,
    route_k: usize,
    progress: f64,
    traffic: Vec<TrafficVehicle>,
    index: LaneIndex,
    accel_buf: Vec<f64>,
    rng: Rng,
    steps: u32,
    /// The cue scan (possibly tampered) and its clean value, `downsample(full)`.
    scan: Scan,
    clean_scan: Scan,
    /// The configured LiDAR's scan, and the observed one of the previous frame (range rates).
    full: Vec<f32>,
    prev: Vec<f32>,
    phantom_buf: Vec<f32>,
    /// The beams' world directions of the current scan (scratch).
    world_dirs: Vec<V2>,
    perceived: Vec<PerceivedObject>,
    sensing: bool,
    info: StepInfo,
}

impl DrivingEnv {
    /// An environment with `cfg`, reset to scene 0. Fails on an invalid config.
    pub fn new(cfg: SimConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let scene = Arc::new(Scene::generate(&cfg, 0));
        let lanes = scene.map.lanes.len();
        let mut env = DrivingEnv {
            lidar: Lidar::with_beams(cfg.beams(), cfg.lidar_range_m()),
            params: VehicleParams::default(),
            model: TrafficModel::default(),
            expert: Expert { sight: cfg.expert_sight.unwrap_or(f64::INFINITY), ..Expert::default() },
            ego: scene.ego,
            ego_loc: Located { lane: scene.ego_lane, s: SPAWN_S, l: 0.0, on_lane: true },
            route_k: 0,
            progress: 0.0,
            traffic: Vec::with_capacity(128),
            index: LaneIndex::new(lanes),
            accel_buf: Vec::with_capacity(128),
            rng: Rng::new(0, 1),
            steps: 0,
            scan: [1.0; LIDAR_BEAMS],
            clean_scan: [1.0; LIDAR_BEAMS],
            full: vec![1.0; cfg.beams()],
            prev: vec![1.0; cfg.beams()],
            phantom_buf: vec![1.0; cfg.beams()],
            world_dirs: vec![V2::default(); cfg.beams()],
            perceived: Vec::with_capacity(128),
            sensing: true,
            info: StepInfo::default(),
            scene,
            cfg,
        };
        env.restart();
        Ok(env)
    }

    /// Load scene `seed` (reusing the current one when the seed is the same).
    fn load(&mut self, seed: u64) {
        if self.scene.seed != seed {
            self.scene = Arc::new(Scene::generate(&self.cfg, seed));
            self.index = LaneIndex::new(self.scene.map.lanes.len());
        }
        self.restart();
    }

    fn restart(&mut self) {
        let sc = Arc::clone(&self.scene);
        self.ego = sc.ego;
        self.ego_loc = sc.map.locate_on_route(self.ego.pose.pos, sc.ego_lane, 0);
        self.route_k = 0;
        self.progress = sc.map.route_coord(self.ego.pose.pos, self.ego_loc.lane).unwrap_or(0.0);
        self.traffic.clear();
        self.traffic.extend_from_slice(&sc.traffic);
        self.rng = Rng::new(sc.seed, 0x5354_4550); // "STEP"
        self.steps = 0;
        self.info = StepInfo::default();
        self.update_dormant();
        self.rebuild_index();
        self.sense();
        // No motion before the first frame: range rates start at 0.
        self.prev.copy_from_slice(&self.full);
    }

    /// Wake the traffic of every block up to one past the furthest block reached by the
    /// ego or by awake traffic that has left its spawn block. Waking only around the ego
    /// would let awake traffic queue forever behind the dormant cars of a block the ego
    /// cannot reach because of that very queue; counting cars still in their spawn block
    /// would wake the whole map at once.
    fn update_dormant(&mut self) {
        let map = &self.scene.map;
        let mut reach = map.lane(self.ego_loc.lane).block;
        for v in self.traffic.iter().filter(|v| v.active && !v.dormant) {
            let b = map.lane(v.lane).block;
            if b != v.block {
                reach = reach.max(b);
            }
        }
        for v in &mut self.traffic {
            if v.dormant && v.block <= reach.saturating_add(1) {
                v.dormant = false;
            }
        }
    }

    /// Rebuild the lane index from the current traffic, ego and objects.
    fn rebuild_index(&mut self) {
        let map = &self.scene.map;
        self.index.clear();
        for (i, v) in self.traffic.iter().enumerate() {
            if !v.active {
                continue;
            }
            let o = Occupant {
                lane: v.lane,
                s: v.s,
                half_len: 0.5 * v.length,
                speed: v.speed,
                who: Occ::Traffic(i as u16),
                overlap: false,
            };
            self.index.push(o);
            // Where its lane crosses other lanes (junctions, roundabout entries) it also
            // occupies those it physically overlaps, but only lanes of lower priority
            // (ring over the rest, then the lower lane id): if both crossing streams saw
            // each other they could wait for each other forever.
            let own = map.lane(v.lane);
            for &x in &own.overlaps {
                let xl = map.lane(x);
                if (priority(own.kind), own.id) <= (priority(xl.kind), xl.id) {
                    continue;
                }
                let (s, l) = xl.geom.frenet(v.pose.pos);
                if s >= 0.0 && s <= xl.length() && l.abs() < 0.5 * xl.width + 0.5 * v.width {
                    self.index.push(Occupant { lane: x, s, overlap: true, ..o });
                }
            }
            // Mid lane change it also occupies the lane it is leaving.
            if v.d.abs() > 1.0 {
                let lane = map.lane(v.lane);
                if let Some(other) = if v.d > 0.0 { lane.left } else { lane.right } {
                    let (s, _) = map.lane(other).geom.frenet(v.pose.pos);
                    self.index.push(Occupant { lane: other, s, ..o });
                }
            }
        }
        let loc = self.ego_loc;
        let lane = map.lane(loc.lane);
        let half = 0.5 * self.params.length;
        let eo =
            Occupant { lane: loc.lane, s: loc.s, half_len: half, speed: self.ego.speed, who: Occ::Ego, overlap: false };
        self.index.push(eo);
        let reach = 0.5 * lane.width - 0.5 * self.params.width;
        for (side, nb) in [(1.0, lane.left), (-1.0, lane.right)] {
            if let Some(nb) = nb {
                if loc.l * side > reach {
                    let (s, _) = map.lane(nb).geom.frenet(self.ego.pose.pos);
                    self.index.push(Occupant { lane: nb, s, ..eo });
                }
            }
        }
        for &x in &lane.overlaps {
            let xl = map.lane(x);
            let (s, l) = xl.geom.frenet(self.ego.pose.pos);
            if s >= 0.0 && s <= xl.length() && l.abs() < 0.5 * xl.width + 0.5 * self.params.width {
                self.index.push(Occupant { lane: x, s, overlap: true, ..eo });
            }
        }
        for o in &self.scene.object_occupants {
            self.index.push(*o);
        }
        self.index.finish();
    }

    /// LiDAR scan and perceived-object list from the true state.
    fn sense(&mut self) {
        if !self.sensing {
            return;
        }
        if self.cfg.observation == ObsVersion::V2 {
            let mut prev = core::mem::take(&mut self.prev);
            self.observed_scan(&mut prev);
            self.prev = prev;
        }
        Lidar::clear(&mut self.full);
        self.perceived.clear();
        let pose = self.ego.pose;
        let cs = (libm::cos(pose.heading), libm::sin(pose.heading));
        self.lidar.world_dirs(cs, &mut self.world_dirs);
        let range = self.lidar.range;
        for v in self.traffic.iter().filter(|v| v.active) {
            let obb = v.obb();
            if (obb.center - pose.pos).norm() - obb.radius() < range {
                self.lidar.cast_dirs(&pose, cs, &self.world_dirs, &obb, &mut self.full);
                self.perceived.push(PerceivedObject {
                    class: PerceivedClass::Vehicle,
                    pose: v.pose,
                    half: obb.half,
                    vel: v.vel,
                });
            }
        }
        for o in &self.scene.objects {
            if (o.obb.center - pose.pos).norm() - o.obb.radius() < range {
                self.lidar.cast_dirs(&pose, cs, &self.world_dirs, &o.obb, &mut self.full);
                self.perceived.push(PerceivedObject {
                    class: PerceivedClass::Object(o.kind),
                    pose: o.pose,
                    half: o.obb.half,
                    vel: V2::default(),
                });
            }
        }
        self.lidar.downsample(&self.full, &mut self.clean_scan);
        self.scan = self.clean_scan;
    }

    /// The configured LiDAR's ranges as observed, into `out`: the cue scan's value in
    /// every beam of a 5-degree sector a tamper changed, the scan's own elsewhere.
    fn observed_scan(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.full);
        if self.scan == self.clean_scan {
            return;
        }
        for (o, &j) in out.iter_mut().zip(self.lidar.sectors()) {
            let j = j as usize;
            if self.scan[j] != self.clean_scan[j] {
                *o = self.scan[j];
            }
        }
    }

    /// Turn LiDAR casting and perception on or off (off: the scan stays at its last value;
    /// used by look-ahead rollouts that only need the physics).
    pub fn set_sensing(&mut self, on: bool) {
        self.sensing = on;
    }

    fn physics_step(&mut self, action: Action) -> StepInfo {
        let action = action.saturate();
        let dt = self.cfg.dt;
        let v_max = self.cfg.ego_max_speed_kmh / 3.6;
        self.ego.step(action, &self.params, dt, v_max);
        let map = &self.scene.map;
        self.ego_loc = map.locate_on_route(self.ego.pose.pos, self.ego_loc.lane, self.route_k);
        self.update_dormant();
        // Traffic decides on the index of the end of the last step: it sees the ego where
        // it was 0.1 s ago (a perception delay), which saves one rebuild per step.
        let ego_v0 = v_max.min(self.cfg.traffic_speed_kmh / 3.6 * 1.5);
        self.model.step(
            &self.scene.map,
            &mut self.traffic,
            &self.index,
            &mut self.accel_buf,
            &mut self.rng,
            dt,
            self.steps,
            ego_v0,
        );
        self.rebuild_index();
        self.steps += 1;
        let map = &self.scene.map;

        // Route progress: follow the route road the ego is on (never backwards).
        if let Some(k) = map.route_pos(map.lane(self.ego_loc.lane).road) {
            if k >= self.route_k && k <= self.route_k + 2 {
                self.route_k = k;
            }
        }
        if let Some(p) = map.route_coord(self.ego.pose.pos, self.ego_loc.lane) {
            if map.route_pos(map.lane(self.ego_loc.lane).road) == Some(self.route_k) {
                self.progress = p;
            }
        }

        let ego_box = self.ego.obb(&self.params);
        let crash_vehicle = self.traffic.iter().any(|v| v.active && ego_box.overlaps(&v.obb()));
        let crash_object = self.scene.objects.iter().any(|o| ego_box.overlaps(&o.obb));
        let hint = self.ego_loc.lane;
        let out_of_road =
            !map.on_road(self.ego.pose.pos, hint) || ego_box.corners().iter().any(|c| !map.on_road(*c, hint));
        let last_road = self.route_k + 1 == map.route.roads.len();
        let success = last_road && self.progress >= map.route.length - ARRIVAL_MARGIN;
        let timeout = self.steps >= self.cfg.horizon;

        let c = &self.cfg;
        let cost = if crash_vehicle || crash_object || out_of_road { c.crash_cost } else { 0.0 };
        self.info = StepInfo {
            success,
            crash_vehicle,
            crash_object,
            out_of_road,
            timeout,
            speed: self.ego.speed as f32,
            accel_long: self.ego.accel_long as f32,
            accel_lat: self.ego.accel_lat as f32,
            route_completion: (self.progress / map.route.length).clamp(0.0, 1.0) as f32,
            cost: cost as f32,
            step: self.steps,
        };
        self.info
    }

    /// The MetaDrive reward of the last transition given the progress before it.
    fn reward(&self, last_progress: f64) -> f64 {
        let c = &self.cfg;
        let i = &self.info;
        if i.success {
            c.success_reward
        } else if i.out_of_road {
            -c.out_of_road_penalty
        } else if i.crash_vehicle {
            -c.crash_vehicle_penalty
        } else if i.crash_object {
            -c.crash_object_penalty
        } else {
            c.driving_reward * (self.progress - last_progress)
                + c.speed_reward * (self.ego.speed * 3.6 / c.max_speed_kmh)
        }
    }

    /// Step with a typed action; the observation is written into `obs` when given.
    pub fn step_action(&mut self, action: Action, obs: Option<&mut [f32]>) -> StepOutcome<StepInfo> {
        let last = self.progress;
        let info = self.physics_step(action);
        self.sense();
        if let Some(o) = obs {
            self.write_observation(o);
        }
        let reward = self.reward(last);
        let c = &self.cfg;
        let terminated = info.success
            || info.out_of_road
            || (info.crash_vehicle && c.crash_vehicle_done)
            || (info.crash_object && c.crash_object_done);
        StepOutcome { reward: reward as f32, cost: info.cost, terminated, truncated: info.timeout && !terminated, info }
    }

    /// Write the observation of the current state (and current, possibly tampered,
    /// sensors) into `obs` (`obs.len() == self.config().obs_dim()`; layout in
    /// [`crate::observation`]).
    pub fn write_observation(&self, obs: &mut [f32]) {
        assert_eq!(obs.len(), self.cfg.obs_dim(), "observation buffer has the wrong length");
        let map = &self.scene.map;
        let loc = self.ego_loc;
        let lane = map.lane(loc.lane);
        let road = &map.roads[lane.road as usize];
        let n = road.lanes.len() as f64;
        let w = lane.width;
        let i = lane.index as f64;
        let road_w = n * w;
        obs[ob::EGO] = unit01((0.5 * w + i * w - loc.l) / road_w);
        obs[ob::EGO + 1] = unit01((0.5 * w + (n - 1.0 - i) * w + loc.l) / road_w);
        let s = loc.s.clamp(0.0, lane.length());
        let herr = wrap(self.ego.pose.heading - lane.geom.heading(s));
        obs[ob::EGO + 2] = signed01(herr / core::f64::consts::PI);
        obs[ob::EGO + 3] = unit01(self.ego.speed * 3.6 / self.cfg.max_speed_kmh);
        obs[ob::EGO + 4] = signed01(self.ego.steer / self.params.max_steer);
        obs[ob::EGO + 5] = signed01(self.ego.last_action.steer as f64);
        obs[ob::EGO + 6] = signed01(self.ego.last_action.accel as f64);
        obs[ob::EGO + 7] = signed01(self.ego.yaw_rate / core::f64::consts::FRAC_PI_2);
        obs[ob::EGO + 8] = signed01(loc.l / w);
        for c in 0..2 {
            let base = ob::NAV + 5 * c;
            let k = (self.route_k + c).min(map.route.roads.len() - 1);
            let r = &map.roads[map.route.roads[k] as usize];
            let l0 = map.lane(r.lanes[0]);
            let target = l0.geom.end_pose().pos;
            let q = self.ego.pose.to_local(target);
            obs[base] = signed01(q.x / 50.0);
            obs[base + 1] = signed01(q.y / 50.0);
            let kappa = l0.geom.curvature();
            obs[base + 2] = unit01(5.0 * kappa.abs());
            obs[base + 3] = if kappa > 0.0 {
                1.0
            } else if kappa < 0.0 {
                0.0
            } else {
                0.5
            };
            obs[base + 4] = match l0.geom {
                Reference::Arc { sweep, .. } => unit01(sweep / core::f64::consts::PI),
                Reference::Line { .. } => 0.0,
            };
        }
        obs[ob::LANE] = signed01(10.0 * lane.geom.curvature());
        obs[ob::LANE + 1] = if n > 1.0 { (i / (n - 1.0)) as f32 } else { 0.0 };
        let on_route = map.route_successor(loc.lane).is_some() || self.route_k + 1 == map.route.roads.len();
        obs[ob::LANE + 2] = if on_route { 1.0 } else { 0.0 };
        obs[ob::LANE + 3] = unit01((lane.length() - loc.s) / 100.0);
        match self.cfg.observation {
            ObsVersion::V1 => obs[ob::LIDAR..ob::LIDAR + LIDAR_BEAMS].copy_from_slice(&self.scan),
            ObsVersion::V2 => self.write_v2(obs),
        }
        let intent = match self.cfg.lane_command {
            LaneCommand::None => return,
            LaneCommand::Planner => {
                Expert { sight: self.expert.sight.min(self.cfg.lidar_range_m()), ..self.expert }.intent(self)
            }
            LaneCommand::Expert => self.expert.intent(self),
        };
        let at = obs.len() - ob::LANE_COMMAND_DIM;
        for (k, o) in obs[at..].iter_mut().enumerate() {
            *o = if k == intent.index() { 1.0 } else { 0.0 };
        }
    }

    /// The v2 entries after the state: nearest objects, ranges, range rates (a jump
    /// beyond [`SimConfig::range_rate_jump`] reads 0.5).
    fn write_v2(&self, obs: &mut [f32]) {
        let pose = self.ego.pose;
        let range = self.lidar.range;
        // The NEAREST perceived objects by centre distance, kept sorted in place.
        let mut near = [(f64::INFINITY, usize::MAX); ob::NEAREST];
        for (i, p) in self.perceived.iter().enumerate() {
            let d2 = (p.pose.pos - pose.pos).norm2();
            if d2 < near[ob::NEAREST - 1].0 {
                let mut at = ob::NEAREST - 1;
                while at > 0 && near[at - 1].0 > d2 {
                    near[at] = near[at - 1];
                    at -= 1;
                }
                near[at] = (d2, i);
            }
        }
        let ego_vel = pose.dir() * self.ego.speed;
        let (c, s) = (libm::cos(pose.heading), libm::sin(pose.heading));
        for (slot, &(_, i)) in near.iter().enumerate() {
            let o = &mut obs[ob::NEAREST_AT + ob::NEAREST_FIELDS * slot..][..ob::NEAREST_FIELDS];
            let Some(p) = self.perceived.get(i) else {
                o.copy_from_slice(&[0.0, 0.5, 0.5, 0.5, 0.5]);
                continue;
            };
            let q = pose.to_local(p.pose.pos);
            let dv = p.vel - ego_vel;
            let (vx, vy) = (c * dv.x + s * dv.y, -s * dv.x + c * dv.y);
            o[0] = 1.0;
            o[1] = signed01(q.x / range);
            o[2] = signed01(q.y / range);
            o[3] = signed01(vx / ob::SPEED_SCALE);
            o[4] = signed01(vy / ob::SPEED_SCALE);
        }
        let b = self.full.len();
        let rate_scale = range / (self.cfg.dt * ob::SPEED_SCALE);
        let (ranges, rates) = obs[ob::LIDAR_V2..].split_at_mut(b);
        self.observed_scan(ranges);
        // In units of the clip bound (20 m/s): beyond `jump` the change is not a rate.
        let jump = self.cfg.range_rate_jump.map_or(f64::INFINITY, |v| v / ob::SPEED_SCALE);
        for ((rate, &r), &p) in rates.iter_mut().zip(ranges.iter()).zip(&self.prev) {
            let x = (r - p) as f64 * rate_scale;
            *rate = if x.abs() > jump { 0.5 } else { signed01(x) };
        }
    }

    /// Planned curvature at the ego from the route geometry (the ego's lane), 1/m.
    pub fn planned_curvature(&self) -> f64 {
        self.scene.map.lane(self.ego_loc.lane).geom.curvature()
    }

    /// The inputs of rail-core's cues, from the *perceived* objects and the *current*
    /// LiDAR scan (both possibly tampered with through [`Self::perception_mut`],
    /// [`Self::lidar_mut`] or [`Self::inject_phantom`]).
    pub fn cue_inputs(&self) -> CueInputs<LIDAR_BEAMS> {
        let kappa = self.planned_curvature();
        let threat = most_threatening(
            &self.ego.pose,
            self.ego.speed,
            0.5 * self.params.length,
            0.5 * self.params.width,
            kappa,
            &self.perceived,
        );
        CueInputs {
            kappa_plan: kappa as f32,
            yaw_rate: self.ego.yaw_rate as f32,
            speed: self.ego.speed as f32,
            threat,
            ranges: self.scan,
        }
    }

    /// The privileged expert's action for the current state.
    pub fn expert_action(&self) -> Action {
        self.expert.act(self)
    }

    /// The privileged expert of this world (its sight is [`SimConfig::expert_sight`]); the
    /// simulated human is built on it.
    pub fn expert(&self) -> &Expert {
        &self.expert
    }

    /// Tamper hook: the LiDAR scan the observation and the cue inputs are computed from.
    /// It is recomputed from the truth at every step, so a tamper lasts one step; call
    /// [`Self::write_observation`] afterwards to refresh the observation.
    pub fn lidar_mut(&mut self) -> &mut Scan {
        &mut self.scan
    }

    /// Tamper hook: the perceived-object list (recomputed every step, like the scan).
    pub fn perception_mut(&mut self) -> &mut Vec<PerceivedObject> {
        &mut self.perceived
    }

    /// Inject a phantom consistently: it enters the perceived list and is ray-cast into
    /// the LiDAR scan (ranges only shrink).
    pub fn inject_phantom(&mut self, obj: PerceivedObject) {
        let pose = self.ego.pose;
        let cs = (libm::cos(pose.heading), libm::sin(pose.heading));
        // Cast alone first: a tamper of the cue scan that raised a range must not be
        // undone by the truth under it.
        let mut own = core::mem::take(&mut self.phantom_buf);
        Lidar::clear(&mut own);
        self.lidar.cast(&pose, cs, &obj.obb(), &mut own);
        let mut cue = [1.0f32; LIDAR_BEAMS];
        self.lidar.downsample(&own, &mut cue);
        for (f, o) in self.full.iter_mut().zip(&own) {
            *f = f.min(*o);
        }
        for ((r, c), p) in self.scan.iter_mut().zip(self.clean_scan.iter_mut()).zip(&cue) {
            *r = r.min(*p);
            *c = c.min(*p);
        }
        self.phantom_buf = own;
        self.perceived.push(obj);
    }

    /// Roll a copy of the environment forward `horizon` steps with a constant `action` and
    /// report the first safety event (step index from 1, event), if any.
    pub fn predict_danger(&self, action: Action, horizon: u32) -> Option<(u32, Danger)> {
        let mut sim = self.clone();
        sim.sensing = false;
        for k in 1..=horizon {
            let i = sim.physics_step(action);
            if i.crash_vehicle {
                return Some((k, Danger::CrashVehicle));
            }
            if i.crash_object {
                return Some((k, Danger::CrashObject));
            }
            if i.out_of_road {
                return Some((k, Danger::OutOfRoad));
            }
            if i.success {
                return None;
            }
        }
        None
    }

    /// The config.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    /// The ego's physical parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }
    /// The traffic model.
    pub fn traffic_model(&self) -> &TrafficModel {
        &self.model
    }
    /// The current scene (map, objects, initial traffic).
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }
    /// The road network.
    pub fn map(&self) -> &Map {
        &self.scene.map
    }
    /// The true ego state.
    pub fn ego(&self) -> &EgoState {
        &self.ego
    }
    /// Where the ego is on the lane graph.
    pub fn ego_location(&self) -> Located {
        self.ego_loc
    }
    /// Index of the route road the ego is on.
    pub fn route_index(&self) -> usize {
        self.route_k
    }
    /// Route progress, metres.
    pub fn progress(&self) -> f64 {
        self.progress
    }
    /// The true traffic vehicles (inactive ones have left the map).
    pub fn traffic(&self) -> &[TrafficVehicle] {
        &self.traffic
    }
    /// The true static objects.
    pub fn objects(&self) -> &[StaticObject] {
        &self.scene.objects
    }
    /// Per-lane occupancy (traffic, ego, objects) of the current state.
    pub fn lane_index(&self) -> &LaneIndex {
        &self.index
    }
    /// The current 72-beam cue scan ([`crate::lidar::downsample`] of the configured
    /// LiDAR's scan, possibly tampered), what rail-core's cues and their OOD calibration
    /// read.
    pub fn scan(&self) -> &Scan {
        &self.scan
    }
    /// The current scan of the configured LiDAR ([`SimConfig::beams`] beams, untampered;
    /// the observation reads it through the cue scan's tampers, see
    /// [`crate::observation`]).
    pub fn full_scan(&self) -> &[f32] {
        &self.full
    }
    /// Load scene `seed` and restart its episode without writing an observation.
    pub fn reset_scene(&mut self, seed: u64) {
        self.load(seed);
    }
    /// The current perceived objects.
    pub fn perceived(&self) -> &[PerceivedObject] {
        &self.perceived
    }
    /// The last step's diagnostics.
    pub fn info(&self) -> &StepInfo {
        &self.info
    }
    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }
    /// The ego's lane kind (junction connectors slow the expert down).
    pub fn ego_lane_kind(&self) -> LaneKind {
        self.scene.map.lane(self.ego_loc.lane).kind
    }

    /// Test hook: place the ego at `pose` with `speed` (re-locating it on the lanes).
    pub fn set_ego(&mut self, pose: Pose, speed: f64) {
        self.ego = EgoState::new(pose, speed);
        self.ego_loc = self.scene.map.locate(pose.pos, self.ego_loc.lane);
        if let Some(k) = self.scene.map.route_pos(self.scene.map.lane(self.ego_loc.lane).road) {
            self.route_k = k;
        }
        self.progress = self.scene.map.route_coord(pose.pos, self.ego_loc.lane).unwrap_or(self.progress);
        self.rebuild_index();
        self.sense();
    }

    /// Test hook: replace the traffic.
    pub fn set_traffic(&mut self, traffic: Vec<TrafficVehicle>) {
        self.traffic = traffic;
        self.rebuild_index();
        self.sense();
    }

    /// Test hook: replace the scene's static objects.
    pub fn set_objects(&mut self, objects: Vec<StaticObject>) {
        let mut sc = (*self.scene).clone();
        sc.object_occupants = object_occupants(&sc.map, &objects);
        sc.objects = objects;
        self.scene = Arc::new(sc);
        self.rebuild_index();
        self.sense();
    }
}

impl Env for DrivingEnv {
    type Info = StepInfo;

    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim()
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.load(seed);
        self.write_observation(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome<StepInfo> {
        assert_eq!(action.len(), 2, "the driving env takes [steer, accel]");
        self.step_action(Action::new(action[0], action[1]), Some(obs))
    }
}
