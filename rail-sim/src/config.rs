//! Simulator configuration (MetaDrive defaults) and its validation.

use crate::map::{MapConfig, METADRIVE_BLOCK_WEIGHTS};
use crate::observation::{LaneCommand, ObsVersion};

/// A configuration value that cannot be used, naming the field and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid rail-sim config: `{field}` = {value}: {reason}")]
pub struct ConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value, printed.
    pub value: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// Everything that shapes a driving scene and its reward. Validated once by
/// [`SimConfig::validate`] (called by [`crate::DrivingEnv::new`]); the hot loop trusts it.
#[derive(Clone, Debug, PartialEq)]
///
/// With the feature `serde` it (de)serialises as itself; missing keys take the
/// [`Default`] (MetaDrive) values, not [`SimConfig::haco`]'s, and unknown keys are errors.
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(default, deny_unknown_fields))]
pub struct SimConfig {
    /// Sampled blocks after the first straight (MetaDrive `map = 3`).
    pub map_blocks: usize,
    /// Lanes per road (MetaDrive `lane_num = 3`).
    pub lanes: u8,
    /// Lane width, metres (MetaDrive 3.5).
    pub lane_width: f64,
    /// Sampling weights of straight, curve, X, T, roundabout, in-ramp, out-ramp, fork.
    pub block_weights: [f64; 8],
    /// Traffic vehicles per 10 m of lane (MetaDrive `traffic_density = 0.1`).
    pub traffic_density: f64,
    /// Probability that a block gets an accident scene (SafeMetaDrive's 0.8).
    pub accident_prob: f64,
    /// Fraction of traffic vehicles that are slow movers.
    pub slow_mover_prob: f64,
    /// Traffic's desired speed, km/h (MetaDrive `IDMPolicy.NORMAL_SPEED = 30`).
    pub traffic_speed_kmh: f64,
    /// Slow movers' desired speed, km/h.
    pub slow_mover_speed_kmh: f64,
    /// Episode length limit in steps (MetaDrive `horizon = 1000`).
    pub horizon: u32,
    /// Observation layout ([`crate::observation`]); v1, the layout of every run before v2,
    /// by default. Serialised with the config, so a run's config records it.
    pub observation: ObsVersion,
    /// LiDAR beams over 360 degrees; `None`: the version's default (v1 72, v2 240, as
    /// MetaDrive). v1 needs 72; v2 takes 72..=1440 (each 5-degree sector of rail-core's
    /// 72-beam cue scan must hold a beam). Read it through [`SimConfig::beams`].
    pub lidar_beams: Option<usize>,
    /// LiDAR range, metres; `None`: the version's default (v1 60, v2 50 as MetaDrive).
    /// Read it through [`SimConfig::lidar_range_m`].
    pub lidar_range: Option<f64>,
    /// A lane command appended to the observation ([`crate::observation`]); none by
    /// default.
    pub lane_command: LaneCommand,
    /// How far along the lanes the privileged expert, and the simulated human built on
    /// it, see vehicles and objects, metres ([`crate::Expert::sight`]); `None`: as far as
    /// its look-ups reach. At the LiDAR's range the human changes lanes for what the
    /// sensors could show, and [`LaneCommand::Planner`] is its own lane choice.
    pub expert_sight: Option<f64>,
    /// Observation v2's range rates: a beam whose range changes faster than this, m/s,
    /// has changed what it hits (an object's edge passed it) rather than measured a
    /// motion, and reads 0.5 (no rate) instead of the clipped jump; `None`: every change
    /// is a rate, clipped at +-20 m/s.
    pub range_rate_jump: Option<f64>,
    /// Ego top speed, km/h (MetaDrive's vehicles 80; HACO caps at 40).
    pub ego_max_speed_kmh: f64,
    /// Speed that normalises the speed reward and observation, km/h.
    pub max_speed_kmh: f64,
    /// Reward per metre of route progress (MetaDrive `driving_reward = 1.0`).
    pub driving_reward: f64,
    /// Reward per step at `max_speed_kmh` (MetaDrive `speed_reward = 0.1`).
    pub speed_reward: f64,
    /// Terminal reward on reaching the destination (`success_reward = 10`).
    pub success_reward: f64,
    /// Terminal penalty for leaving the road (`out_of_road_penalty = 5`).
    pub out_of_road_penalty: f64,
    /// Terminal penalty for hitting a vehicle (`crash_vehicle_penalty = 5`).
    pub crash_vehicle_penalty: f64,
    /// Terminal penalty for hitting an object (`crash_object_penalty = 5`).
    pub crash_object_penalty: f64,
    /// Cost of a crash or out-of-road step (SafeMetaDrive 1).
    pub crash_cost: f64,
    /// Control period, seconds (10 Hz).
    pub dt: f64,
    /// A crash with a vehicle ends the episode (MetaDrive `crash_vehicle_done = True`;
    /// SafeMetaDrive sets it false, see [`SimConfig::safe`]).
    pub crash_vehicle_done: bool,
    /// A crash with an object ends the episode (MetaDrive `crash_object_done = True`).
    pub crash_object_done: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            map_blocks: 3,
            lanes: 3,
            lane_width: 3.5,
            block_weights: METADRIVE_BLOCK_WEIGHTS,
            traffic_density: 0.1,
            accident_prob: 0.8,
            slow_mover_prob: 0.1,
            traffic_speed_kmh: 30.0,
            slow_mover_speed_kmh: 10.0,
            horizon: 1000,
            observation: ObsVersion::V1,
            lidar_beams: None,
            lidar_range: None,
            lane_command: LaneCommand::None,
            expert_sight: None,
            range_rate_jump: None,
            ego_max_speed_kmh: 80.0,
            max_speed_kmh: 80.0,
            driving_reward: 1.0,
            speed_reward: 0.1,
            success_reward: 10.0,
            out_of_road_penalty: 5.0,
            crash_vehicle_penalty: 5.0,
            crash_object_penalty: 5.0,
            crash_cost: 1.0,
            dt: 0.1,
            crash_vehicle_done: true,
            crash_object_done: true,
        }
    }
}

fn check(
    ok: bool,
    field: &'static str,
    value: impl core::fmt::Display,
    reason: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError { field, value: value.to_string(), reason })
    }
}

fn finite_in(x: f64, lo: f64, hi: f64) -> bool {
    x.is_finite() && x >= lo && x <= hi
}

impl SimConfig {
    /// HACO's setting: traffic density 0.06 and the ego capped at 40 km/h.
    pub fn haco() -> Self {
        Self { traffic_density: 0.06, ego_max_speed_kmh: 40.0, ..Self::default() }
    }

    /// The same world in SafeMetaDrive's mode (`SafeMetaDriveEnv`, the environment HACO's
    /// and the other human-in-the-loop peers train in): crashes cost and are penalised
    /// but do not end the episode, so an episode can arrive after a crash; leaving the
    /// road still ends it. The kinematic world has no contact forces: after a crash the
    /// ego and the vehicle or object pass through each other, and every overlapping tick
    /// is another event (cost and penalty), as every contact step is in MetaDrive.
    pub fn safe(self) -> Self {
        Self { crash_vehicle_done: false, crash_object_done: false, ..self }
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.map_blocks >= 1 && self.map_blocks <= 30, "map_blocks", self.map_blocks, "must be in 1..=30")?;
        check(self.lanes >= 1 && self.lanes <= 5, "lanes", self.lanes, "must be in 1..=5 (MetaDrive's range)")?;
        check(finite_in(self.lane_width, 2.5, 6.0), "lane_width", self.lane_width, "must be in [2.5, 6] m")?;
        check(
            self.block_weights.iter().all(|w| w.is_finite() && *w >= 0.0)
                && self.block_weights.iter().sum::<f64>() > 0.0,
            "block_weights",
            format!("{:?}", self.block_weights),
            "must be finite, >= 0 and not all 0",
        )?;
        check(finite_in(self.traffic_density, 0.0, 1.0), "traffic_density", self.traffic_density, "must be in [0, 1]")?;
        check(finite_in(self.accident_prob, 0.0, 1.0), "accident_prob", self.accident_prob, "must be in [0, 1]")?;
        check(finite_in(self.slow_mover_prob, 0.0, 1.0), "slow_mover_prob", self.slow_mover_prob, "must be in [0, 1]")?;
        check(
            finite_in(self.traffic_speed_kmh, 1.0, 150.0),
            "traffic_speed_kmh",
            self.traffic_speed_kmh,
            "must be in [1, 150]",
        )?;
        check(
            finite_in(self.slow_mover_speed_kmh, 1.0, 150.0),
            "slow_mover_speed_kmh",
            self.slow_mover_speed_kmh,
            "must be in [1, 150]",
        )?;
        check(self.horizon >= 1, "horizon", self.horizon, "must be at least 1 step")?;
        if let Some(r) = self.lidar_range {
            check(finite_in(r, 1.0, 500.0), "lidar_range", r, "must be in [1, 500] m")?;
        }
        if let Some(d) = self.expert_sight {
            check(finite_in(d, 1.0, 1000.0), "expert_sight", d, "must be in [1, 1000] m")?;
        }
        if let Some(v) = self.range_rate_jump {
            check(finite_in(v, 1.0, 1000.0), "range_rate_jump", v, "must be in [1, 1000] m/s")?;
        }
        if let Some(b) = self.lidar_beams {
            match self.observation {
                ObsVersion::V1 => check(b == crate::LIDAR_BEAMS, "lidar_beams", b, "observation v1 has 72 beams")?,
                ObsVersion::V2 => check(
                    (crate::LIDAR_BEAMS..=1440).contains(&b),
                    "lidar_beams",
                    b,
                    "must be in 72..=1440 (every 5-degree cue sector needs a beam)",
                )?,
            }
        }
        check(
            finite_in(self.ego_max_speed_kmh, 1.0, 250.0),
            "ego_max_speed_kmh",
            self.ego_max_speed_kmh,
            "must be in [1, 250]",
        )?;
        check(finite_in(self.max_speed_kmh, 1.0, 250.0), "max_speed_kmh", self.max_speed_kmh, "must be in [1, 250]")?;
        for (f, v) in [
            ("driving_reward", self.driving_reward),
            ("speed_reward", self.speed_reward),
            ("success_reward", self.success_reward),
            ("out_of_road_penalty", self.out_of_road_penalty),
            ("crash_vehicle_penalty", self.crash_vehicle_penalty),
            ("crash_object_penalty", self.crash_object_penalty),
            ("crash_cost", self.crash_cost),
        ] {
            check(v.is_finite(), f, v, "must be finite")?;
        }
        check(finite_in(self.dt, 0.001, 1.0), "dt", self.dt, "must be in [0.001, 1] s")?;
        Ok(())
    }

    /// The LiDAR's beam count (the version's default unless set).
    pub fn beams(&self) -> usize {
        self.lidar_beams.unwrap_or(self.observation.default_beams())
    }

    /// The LiDAR's range, metres (the version's default unless set).
    pub fn lidar_range_m(&self) -> f64 {
        self.lidar_range.unwrap_or(self.observation.default_range())
    }

    /// Length of the observation ([`crate::observation`]).
    pub fn obs_dim(&self) -> usize {
        self.observation.dim(self.beams()) + self.lane_command.dim()
    }

    /// This config with observation v2 and its MetaDrive LiDAR (240 beams, 50 m).
    pub fn with_obs_v2(self) -> Self {
        Self { observation: ObsVersion::V2, lidar_beams: None, lidar_range: None, ..self }
    }

    /// The map generator's part of the config.
    pub fn map_config(&self) -> MapConfig {
        MapConfig {
            blocks: self.map_blocks,
            lanes: self.lanes,
            lane_width: self.lane_width,
            block_weights: self.block_weights,
            first_length: 50.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        SimConfig::default().validate().unwrap();
        SimConfig::haco().validate().unwrap();
        SimConfig::haco().safe().validate().unwrap();
        let e = SimConfig { traffic_density: -0.1, ..SimConfig::default() }.validate().unwrap_err();
        assert_eq!(e.field, "traffic_density");
        assert!(e.to_string().contains("traffic_density") && e.to_string().contains("-0.1"));
        let e = SimConfig { lane_width: f64::NAN, ..SimConfig::default() }.validate().unwrap_err();
        assert_eq!(e.field, "lane_width");
        let e = SimConfig { block_weights: [0.0; 8], ..SimConfig::default() }.validate().unwrap_err();
        assert_eq!(e.field, "block_weights");
        let e = SimConfig { horizon: 0, ..SimConfig::default() }.validate().unwrap_err();
        assert_eq!(e.field, "horizon");
        let e = SimConfig { lidar_beams: Some(240), ..SimConfig::default() }.validate().unwrap_err();
        assert_eq!((e.field, e.value.as_str()), ("lidar_beams", "240"));
        let v2 = SimConfig::default().with_obs_v2();
        v2.validate().unwrap();
        let e = SimConfig { lidar_beams: Some(71), ..v2.clone() }.validate().unwrap_err();
        assert_eq!(e.field, "lidar_beams");
        SimConfig { lidar_beams: Some(72), ..v2.clone() }.validate().unwrap();
        let e = SimConfig { lidar_range: Some(0.5), ..v2 }.validate().unwrap_err();
        assert_eq!(e.field, "lidar_range");
    }

    #[test]
    fn lengths_and_lidar_follow_the_version() {
        let v1 = SimConfig::default();
        assert_eq!((v1.beams(), v1.lidar_range_m(), v1.obs_dim()), (72, 60.0, crate::OBS_DIM));
        assert_eq!(crate::OBS_DIM, 95);
        let v2 = SimConfig::haco().with_obs_v2();
        assert_eq!((v2.beams(), v2.lidar_range_m(), v2.obs_dim()), (240, 50.0, 23 + 20 + 480));
        assert_eq!(v2.traffic_density, 0.06);
        let v2b = SimConfig { lidar_beams: Some(120), lidar_range: Some(80.0), ..v2 };
        assert_eq!((v2b.beams(), v2b.lidar_range_m(), v2b.obs_dim()), (120, 80.0, 23 + 20 + 240));
    }
}
