//! Observation layouts: v1 (MetaDrive's `LidarStateObservation` with 72 beams, the layout
//! of every run before v2) and v2 (MetaDrive's 240-beam, 50 m LiDAR, the relative
//! position and velocity of the nearest objects, and the per-beam range rate).
//!
//! The version is [`crate::SimConfig::observation`]; the length is
//! [`crate::SimConfig::obs_dim`] (v1: [`OBS_DIM`] = 95; v2 with 240 beams: 523). Every entry
//! lies in `[0, 1]`; signed quantities are mapped by `0.5 + 0.5 * clip(x, -1, 1)`.
//!
//! Both versions start with the same 23 state entries:
//!
//! | index | content |
//! |---|---|
//! | 0 | side detector: distance to the left road edge / road width |
//! | 1 | side detector: distance to the right road edge / road width |
//! | 2 | heading error to the lane, `0.5 + 0.5 * err / pi` |
//! | 3 | speed / `max_speed_kmh` |
//! | 4 | steering angle, `0.5 + 0.5 * delta / max_steer` |
//! | 5, 6 | last action (steer, accel), `0.5 + 0.5 * a` |
//! | 7 | yaw rate, `0.5 + 0.5 * clip(r / (pi/2))` |
//! | 8 | lateral offset in the lane, `0.5 + 0.5 * clip(l / lane_width)` |
//! | 9..14, 14..19 | next two route checkpoints: forward and lateral offset in the ego frame (`0.5 + 0.5 * clip(x / 50)`), `clip(5 * |curvature|)` of the road leading there, turn direction (`1` left, `0` right, `0.5` straight), swept angle / pi |
//! | 19 | lane curvature, `0.5 + 0.5 * clip(10 * kappa)` |
//! | 20 | lane index / (lanes - 1), 0 = leftmost |
//! | 21 | 1 when the current lane continues along the route, else 0 |
//! | 22 | distance to the end of the lane / 100, clipped |
//!
//! **v1** then has the LiDAR: `23..95`, 72 normalised ranges (60 m), beam 0 ahead,
//! counter-clockwise.
//!
//! **v2** (`B` = [`crate::SimConfig::beams`], 240 by default, range 50 m by default):
//!
//! | index | content |
//! |---|---|
//! | 23..43 | the [`NEAREST`] = 4 perceived objects nearest to the ego (centre distance, nearest first), 5 entries each: present (1, or 0 for an empty slot whose other entries are 0.5), forward and left offset of its centre in the ego frame `0.5 + 0.5 * clip(x / range)`, its velocity relative to the ego's in the ego frame `0.5 + 0.5 * clip(v / 20 m/s)` |
//! | 43..43+B | LiDAR, `B` normalised ranges, beam `k` at `k * 360 / B` degrees, counter-clockwise from ahead |
//! | 43+B..43+2B | per-beam range rate over the last control step, `0.5 + 0.5 * clip((r_t - r_{t-1}) / dt / 20 m/s)` (below 0.5: closing); 0.5 on the first frame of an episode. A beam that starts or stops hitting an object jumps, which the clip bounds, or which reads 0.5 when it exceeds [`crate::SimConfig::range_rate_jump`] |
//!
//! Closing speed is in v2 twice: the nearest objects' relative velocity (exact, for the
//! objects the perception reports) and the range rates (for everything the LiDAR sees,
//! per direction). Both are kept: an offline behaviour-cloning probe imitates the
//! expert's acceleration best with both (the measurement is in BENCHMARKS.md,
//! "rail-sim: observation v2").
//!
//! **Lane command** ([`crate::SimConfig::lane_command`], none by default): 3 more entries
//! at the very end, after either version's layout, a one-hot of which way to change lanes
//! (left, keep, right), the high-level command a route planner gives a policy (as
//! conditional imitation learning does). [`LaneCommand::Planner`] computes it from the
//! map, the route and the vehicles and objects within the LiDAR's range;
//! [`LaneCommand::Expert`] is the privileged expert's own intent, which by default sees
//! everything: an oracle for upper-bound experiments, not an input a deployed policy
//! could have.
//!
//! Tampering through [`crate::DrivingEnv::lidar_mut`] acts on the 72-beam cue scan. In v2
//! the observation's LiDAR reads it at 5-degree-sector resolution: every beam of a sector
//! whose cue value differs from the clean down-sampled value ([`crate::lidar::downsample`])
//! reads the tampered value; the range rates are computed from these observed ranges.

/// First ego-state entry.
pub const EGO: usize = 0;
/// First navigation entry.
pub const NAV: usize = 9;
/// First lane-feature entry.
pub const LANE: usize = 19;
/// First LiDAR entry (v1).
pub const LIDAR: usize = 23;
/// Length of the v1 observation (use [`crate::SimConfig::obs_dim`] for the configured one).
pub const OBS_DIM: usize = LIDAR + crate::lidar::LIDAR_BEAMS;
/// Entries shared by both versions (ego, navigation, lane).
pub const STATE: usize = 23;
/// v2: objects in the nearest-object block.
pub const NEAREST: usize = 4;
/// v2: entries per nearest object.
pub const NEAREST_FIELDS: usize = 5;
/// v2: first nearest-object entry.
pub const NEAREST_AT: usize = STATE;
/// v2: first LiDAR entry.
pub const LIDAR_V2: usize = NEAREST_AT + NEAREST * NEAREST_FIELDS;
/// v2: speed that normalises relative velocities and range rates, m/s.
pub const SPEED_SCALE: f64 = 20.0;

/// Entries the lane command adds when on.
pub const LANE_COMMAND_DIM: usize = 3;

/// Where the observation's lane command comes from (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum LaneCommand {
    /// No lane command (the layouts as they were; the default).
    #[default]
    None,
    /// The expert's lane choice ([`crate::Expert::intent`]) seeing only what lies within
    /// the LiDAR's range along the lanes (or the expert's own
    /// [`crate::SimConfig::expert_sight`], if shorter): a lane planner on the sensed world
    /// and the map. It reads those vehicles and objects from the truth, so perception
    /// attacks do not move it. With the expert's sight at the LiDAR's range it is the
    /// lane choice of the simulated human itself.
    Planner,
    /// The privileged expert's own intent, at its [`crate::SimConfig::expert_sight`] (by
    /// default it sees every vehicle and object, beyond the LiDAR's range): an oracle.
    Expert,
}

impl LaneCommand {
    /// Entries it adds to the observation.
    pub fn dim(self) -> usize {
        match self {
            LaneCommand::None => 0,
            _ => LANE_COMMAND_DIM,
        }
    }
}

impl core::fmt::Display for LaneCommand {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            LaneCommand::None => "none",
            LaneCommand::Planner => "planner",
            LaneCommand::Expert => "expert",
        })
    }
}

/// The observation layout version.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum ObsVersion {
    /// 95 entries: state and a 72-beam scan (runs before v2; the default).
    #[default]
    V1,
    /// State, nearest objects, a `B`-beam scan and its range rates.
    V2,
}

impl ObsVersion {
    /// Default beam count of the version.
    pub fn default_beams(self) -> usize {
        match self {
            ObsVersion::V1 => crate::lidar::LIDAR_BEAMS,
            ObsVersion::V2 => 240,
        }
    }

    /// Default LiDAR range of the version, metres.
    pub fn default_range(self) -> f64 {
        match self {
            ObsVersion::V1 => 60.0,
            ObsVersion::V2 => 50.0,
        }
    }

    /// Observation length with `beams` beams.
    pub fn dim(self, beams: usize) -> usize {
        match self {
            ObsVersion::V1 => LIDAR + beams,
            ObsVersion::V2 => LIDAR_V2 + 2 * beams,
        }
    }

    /// First LiDAR entry.
    pub fn lidar_at(self) -> usize {
        match self {
            ObsVersion::V1 => LIDAR,
            ObsVersion::V2 => LIDAR_V2,
        }
    }

    /// First range-rate entry with `beams` beams (`None` in v1).
    pub fn rates_at(self, beams: usize) -> Option<usize> {
        match self {
            ObsVersion::V1 => None,
            ObsVersion::V2 => Some(LIDAR_V2 + beams),
        }
    }
}

impl core::fmt::Display for ObsVersion {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            ObsVersion::V1 => "v1",
            ObsVersion::V2 => "v2",
        })
    }
}

/// `0.5 + 0.5 * clip(x, -1, 1)`.
#[inline]
pub fn signed01(x: f64) -> f32 {
    (0.5 + 0.5 * crate::math::clampf(x, -1.0, 1.0)) as f32
}

/// `clip(x, 0, 1)`.
#[inline]
pub fn unit01(x: f64) -> f32 {
    crate::math::clampf(x, 0.0, 1.0) as f32
}
