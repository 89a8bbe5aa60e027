//! rail-sim: a fast kinematic traffic simulator standing in for MetaDrive.
//!
//! RAIL is trained, attacked and tested in this world. It reproduces the parts of
//! MetaDrive (0.4, "PG" maps) that the paper's experiments rely on: procedurally
//! generated multi-lane roads, IDM/MOBIL traffic, accident scenes, a 72- or 240-beam LiDAR, the
//! MetaDrive reward and the SafeMetaDrive cost, and the 10 Hz `[-1, 1]^2` action space;
//! and it adds what RAIL needs: the exact inputs of rail-core's cues, tamper hooks for
//! the attack models, a privileged expert, cheap cloning for look-ahead, and top-down
//! SVG pictures. Everything is deterministic: the same seed and the same actions give
//! bit-identical trajectories (all trigonometry goes through `libm`, all randomness
//! through the crate's own seeded [`rng::Rng`]). A step with 20+ vehicles and the LiDAR
//! on takes a few microseconds (see BENCHMARKS.md).
//!
//! ```
//! use rail_sim::{DrivingEnv, Env, Scenes, SimConfig};
//!
//! // Observation v2: nearest objects, a 240-beam 50 m LiDAR and its range rates.
//! let cfg = SimConfig::default().with_obs_v2();
//! let mut env = DrivingEnv::new(cfg).expect("the defaults are valid");
//! let mut obs = vec![0.0f32; env.obs_dim()];  // 523 values (v1: 95)
//! env.reset(Scenes::test().seed(0), &mut obs);
//! for _ in 0..100 {
//!     let a = env.expert_action();            // the privileged expert
//!     let cues = env.cue_inputs();            // what rail-core's cues consume
//!     assert!(cues.ranges.iter().all(|r| (0.0..=1.0).contains(r)));
//!     let out = env.step(&[a.steer, a.accel], &mut obs);
//!     if out.done() {
//!         break;
//!     }
//! }
//! ```
//!
//! # The model
//!
//! * **Roads** ([`map`], [`geometry`]): a 50 m first straight and `map_blocks` sampled
//!   blocks (straight, curve, X and T intersection, roundabout, in-ramp, out-ramp, fork)
//!   with MetaDrive's parameter ranges and its default (V2) sampling weights. Lanes are
//!   exact reference lines (segments and arcs; a parallel lane of an arc is an arc of
//!   another radius), so Frenet projection is analytic. A lane graph holds successors and
//!   left/right neighbours; the route runs from the spawn road to the last block's exit.
//!   Blocks that would overlap earlier ones are re-sampled, as in MetaDrive.
//! * **Ego** ([`vehicle`]): kinematic bicycle about the centre of gravity, 4.515 m x
//!   1.852 m, axles 1.05 m / 1.17 m from the centre (MetaDrive's default vehicle),
//!   steering +-0.35 rad, acceleration [-4.0, 2.5] m/s^2, 10 Hz, no reverse, top speed
//!   80 km/h (configurable, e.g. HACO's 40 km/h).
//! * **Traffic** ([`traffic`]): IDM with MetaDrive's `IDMPolicy` constants (1 m/s^2,
//!   5 m/s^2, 10 m, 1.5 s, exponent 10, 30 km/h desired speed +-10 %) and MOBIL lane
//!   changes (politeness 0.3, threshold 0.2 m/s^2, new follower braking <= 2 m/s^2),
//!   spawned per lane as MetaDrive does (`ceil(density * slots)` of the 10 m slots), in
//!   MetaDrive's "trigger" mode (a block's vehicles wait until the ego is one block
//!   away), picking a random successor at every fork; a fraction are slow movers. Static
//!   accident scenes ([`objects`]) with `accident_prob` per block: a broken-down car with
//!   a warning triangle, a cone taper, a barrier with cones.
//! * **Collisions** ([`collision`]): oriented boxes, separating-axis test; out of road
//!   when the ego's centre or any corner leaves the lanes and junction areas (MetaDrive:
//!   off the lanes, or touching a solid edge line / the sidewalk); success 5 m before the
//!   end of the route; timeout after `horizon` = 1000 steps.
//! * **Sensors** ([`lidar`], [`perception`], [`observation`]): a LiDAR of
//!   [`SimConfig::beams`] beams over 360 deg (v1 72 at 60 m; v2 240 at 50 m, MetaDrive's
//!   default; both configurable), on vehicles and objects, normalised to [0, 1], and its
//!   72-beam cue scan (each 5-degree sector's minimum range; the scan itself with 72
//!   beams); the perceived-object list (ground truth within LiDAR range) from which the
//!   TTC cue's threat is computed. Two observation layouts, chosen by
//!   [`SimConfig::observation`] and serialised with the config: v1 (the default, every
//!   run before v2), MetaDrive's `LidarStateObservation` (ego state and side detectors,
//!   two navigation checkpoints, lane features, 72-beam LiDAR), 95 values; v2, the same
//!   state, the 4 nearest perceived objects' relative position and velocity, the
//!   240-beam LiDAR and its per-beam range rates, 523 values. Either may be followed by
//!   a lane command ([`SimConfig::lane_command`]: a one-hot of which way to change
//!   lanes, from a lane planner that sees what the LiDAR's range shows, or from the
//!   privileged expert as an oracle), 3 values more. Every entry is in [0, 1];
//!   the tables are in [`observation`], the length is [`SimConfig::obs_dim`].
//! * **Reward and cost** ([`driving`]): `1.0 * route progress (m) + 0.1 * speed /
//!   max_speed` per step; an event replaces it: success +10, out of road -5,
//!   crash with a vehicle -5, crash with an object -5; cost 1 on a crash or
//!   out-of-road step. By default (MetaDrive) every event ends the episode;
//!   [`SimConfig::safe`] is SafeMetaDrive's mode, where crashes do not, so an episode
//!   can arrive after a crash: metrics then report arrival (MetaDrive's success) and safe
//!   success (arrival with no event) apart.
//! * **Splits** ([`scenes`]): training scenes 100..150, validation 500..550, test
//!   1000..1100; a scene (map, objects, traffic) is a pure function of its seed.
//!
//! # Hooks for RAIL, the simulated human and the attacks
//!
//! [`DrivingEnv::cue_inputs`] builds `rail_core::CueInputs<72>` from the *perceived*
//! objects and the *current* 72-beam cue scan ([`DrivingEnv::scan`], also what the OOD
//! cue's calibration reads, so a 240-beam LiDAR changes nothing for rail-core but the
//! finer sampling behind each sector). An attack tampers after [`Env::step`] through
//! [`DrivingEnv::lidar_mut`], [`DrivingEnv::perception_mut`] or
//! [`DrivingEnv::inject_phantom`] (which also ray-casts the phantom into the scan), then
//! refreshes the observation with [`DrivingEnv::write_observation`] (with more than 72
//! beams a tamper of the cue scan reaches the observation's LiDAR per 5-degree sector);
//! sensing is recomputed from the truth every step. [`DrivingEnv::expert_action`] is the privileged
//! [`Expert`]; the truth is in [`DrivingEnv::ego`], [`DrivingEnv::traffic`],
//! [`DrivingEnv::objects`]; `clone()` is cheap (the scene is shared) and
//! [`DrivingEnv::predict_danger`] rolls a copy forward. The simulated human ([`human`])
//! and the attack models ([`attack`]) are built on these hooks.
//!
//! # The simulated human
//!
//! [`ExpertPolicy`] ([`expert_policy`]) is the expert as a diagonal Gaussian policy (its
//! action as the mean, PVP's expert's standard deviations 0.1365 on steer and 0.4583 on
//! accel), which gives an agent's action a density under the expert. The default
//! [`human::HumanConfig`] follows the peers' simulated human: every tick it takes over
//! when that density is below `1 - free_level` (0.95), when the vehicle's actual motion
//! leaves the expert's plan (lane offset, heading, yaw rate; an actuator fault the
//! command does not show is caught), or when the danger look-ahead predicts an event; it
//! switches at once, holds no minimum, and hands back the first tick all three pass.
//! [`human::HumanConfig::legacy`] keeps the earlier rule (a held deviation, a reaction
//! delay, at least 20 ticks of control).
//!
//! # The expert
//!
//! [`Expert`] is privileged (true lanes, route, vehicles and objects): pure-pursuit lane
//! keeping, a cruise speed limited by a curvature and junction preview, IDM-style
//! following of the nearest occupant on its current and target lanes plus anything in
//! its swept corridor, lane changes toward the lane that keeps the route and is free of
//! standing obstacles and slow cars (gated by front and rear gaps), and yielding at
//! merges (roundabout entries) to vehicles on the other branch arriving within 2.5 s of
//! it. The corridor tests the corners and edge midpoints of each box against the band
//! the ego sweeps (static objects are kept a longitudinal margin away); when it stands
//! almost still with something standing close on its arc, it takes the tightest arc
//! toward its target lane at a crawl if that arc is clear. It stops at the end of a lane
//! that leaves the route (also mid change toward a lane that ends too), and leaving a
//! ring from an inner lane it waits at the ring lane's end while a vehicle on an outer
//! lane it would sweep across is beside it or due there. Its success per split and
//! preset is in BENCHMARKS.md.
//!
//! # Crossing lanes
//!
//! Where lanes cross without being linked (junction connectors, a roundabout entry over
//! the outer ring lanes), a vehicle is also entered in the lane index of the lanes it
//! physically overlaps, so their traffic sees it; between two traffic streams only the
//! one with right of way (the ring, then the lower lane id) is entered on the other, so
//! two streams can never wait for each other. The ego is entered on every lane it
//! overlaps (traffic yields to it); the expert does not wait for overlap entries but
//! yields by its merge rule and its corridor check.
//!
//! # Gap acceptance at ring entries and merges
//!
//! Each lane that joins a ring lists the ring lanes its surface touches with the
//! stretch of each where it does (its conflict zones) and a stop line where the first
//! zone begins ([`map::Lane::yields`], [`map::Lane::stop_line`]). Traffic approaching
//! the line enters only when every vehicle of those ring lanes (and of the ring lanes
//! just upstream that lead into them) is out of its zone from the moment the entering
//! vehicle reaches the line until [`traffic::CRITICAL_GAP`] (4 s) later; otherwise the
//! line is a standing leader. Waiting shortens the critical gap by
//! [`traffic::IMPATIENCE`] per second down to [`traffic::CRITICAL_GAP_MIN`] (2 s), so
//! no entry waits for ever; gaps to the ego are never shortened. A vehicle that can no
//! longer stop before the line goes. Nobody changes lanes onto an in-ramp's
//! acceleration lane (it ends); its own traffic merges by MOBIL (whose safety check
//! refuses any change next to a vehicle alongside) and by a gap acceptance of its own:
//! the new follower at least [`traffic::MERGE_GAP`] (1.5 s at its speed) behind and the
//! new leader [`traffic::MERGE_LEAD_GAP`] (0.5 s) ahead, which MOBIL's braking bound
//! alone does not ask of a merging car faster than the main lane.
//!
//! # Deliberate deviations from MetaDrive
//!
//! * One-way world: only the lanes in the ego's direction exist (MetaDrive also builds
//!   the opposite carriageway, which its ego may not enter anyway: crossing the yellow
//!   line is out of road), so there is no oncoming traffic, and junctions have no
//!   crossing traffic from the side roads. Junction exits off the route are 40 m stubs
//!   where traffic leaves; the junction interior is one paved rectangle.
//! * The lane count is constant (MetaDrive's junctions may add or drop a lane); a fork
//!   splits the rightmost lane into a right branch of the same width.
//! * The roundabout is the route's path (entry bend, ring, exit bend) plus the rest of
//!   the ring, on which traffic circulates; the other entries and exits are not built.
//!   Its radii are re-sampled until the ring keeps clear of its own entry.
//! * Traffic vehicles all have the ego's size; traffic never collides with traffic
//!   (IDM and MOBIL keep it apart; only ego collisions are checked); traffic sees the
//!   ego where it was one step earlier (one lane-index rebuild per step).
//! * IDM stops short of `s0` behind a standing obstacle (it cannot reverse after its
//!   last, slightly too strong braking): 7.1 m instead of 10 m with these constants.
//! * Accident scenes are not placed in junctions or roundabouts, nor where they would
//!   block the only lane the route can continue on.
//! * The speed reward uses `max_speed_kmh` (80 km/h) like MetaDrive's `max_speed_km_h`;
//!   the lateral factor of MetaDrive's reward is off, as in its default config.
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod attack;
pub mod closed_loop;
pub mod collision;
pub mod config;
pub mod driving;
pub mod env;
pub mod expert;
pub mod expert_policy;
pub mod geometry;
pub mod human;
pub mod lidar;
pub mod map;
pub mod math;
pub mod objects;
pub mod observation;
pub mod perception;
pub mod render;
pub mod rng;
pub mod scenes;
pub mod traffic;
pub mod vehicle;

pub use closed_loop::{ClosedLoop, NoLayer, SafetyLayer, Tick};
pub use config::{ConfigError, SimConfig};
pub use driving::{Danger, DrivingEnv, Scene, StepInfo};
pub use env::{Env, StepOutcome};
pub use expert::{Expert, LaneIntent};
pub use expert_policy::{ExpertPolicy, ExpertPolicyConfig};
pub use lidar::{Scan, LIDAR_BEAMS};
pub use observation::{LaneCommand, ObsVersion, OBS_DIM};
pub use perception::{PerceivedClass, PerceivedObject};
pub use scenes::Scenes;
