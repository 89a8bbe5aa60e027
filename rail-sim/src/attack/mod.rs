//! Attack models: seeded, windowed tampering of the action channel (CAN injection) and of
//! the perception (LiDAR spoof, mask, blind, sensor freeze), usable in two ways:
//!
//! - **inside the closed loop** ([`crate::closed_loop`], which training, evaluation and
//!   the attack matrix run), through [`AttackModel`]'s three calls:
//!   [`AttackModel::tamper_action`] before the safety layer and at the actuator, and
//!   [`AttackModel::apply_sensors`] after every reset and every step, and
//! - **as an [`Env`] wrapper**, [`Attacked`], for an agent driving alone (no safety
//!   layer, no human). Wrappers nest (`Attacked<Attacked<DrivingEnv>>`).
//!
//! `tamper_action` is the identity (bit for bit) outside a burst and at the injection
//! point the config does not name, so calling it at both points is always correct.
//! Sensor tampering lasts one tick: the env recomputes its scan and perceived objects
//! from the truth at every step, so `apply_sensors` must be called again after each
//! `step_action` (and after `reset`).
//!
//! # Models (paper, section "Threat Models"; timing at 10 Hz)
//!
//! Every attack runs in bursts of [`BurstSchedule::duration`] ticks (50 = 5 s) every
//! [`BurstSchedule::period`] ticks (300 = 30 s); the first start is uniform in
//! `[0, period - duration]` (the "random start"), then bursts repeat at a fixed period
//! until the horizon. Per burst the model draws its parameters from a [`Rng`] seeded by
//! the episode seed and [`AttackConfig::seed`], so the same seeds give the same windows.
//!
//! - [`AttackKind::CanInjection`]: one channel (random steer/accel), one sign, magnitude
//!   uniform in [`CanConfig::magnitude`] (default `[0.25, 0.5]`, i.e. up to 50 % of full
//!   scale), constant over the burst: `u = sat(a + eta)` on that channel only (the other
//!   channel is passed through untouched).
//! - [`AttackKind::LidarSpoof`]: a rigid phantom (default the ego's size) whose near face
//!   is [`SpoofConfig::distance`] (4 m) ahead of the ego's front bumper, re-drawn each
//!   tick with a lateral offset uniform in `+-`[`SpoofConfig::jitter`] (0.5 m). The beams
//!   that hit its box (a contiguous sector) are *overwritten* with its ranges, and it
//!   enters the perceived-object list as [`PerceivedClass::Phantom`] with world speed
//!   [`SpoofConfig::speed`] (default 0: a standing object, so the TTC cue sees a target
//!   closing at the ego's speed; one moving with the ego would have no closing speed and
//!   so no TTC risk).
//! - [`AttackKind::LidarMask`]: a sector reads maximum range (1.0) and the perceived
//!   objects whose centre bearing lies in it are dropped (perception is fed by the LiDAR).
//! - [`AttackKind::LidarBlind`]: a sector reads uniform noise in [`BlindConfig::noise`],
//!   fresh every tick; perception is untouched (noise is not associated into objects).
//! - [`AttackKind::SensorFreeze`]: the scan and the perceived list stop updating: during a
//!   burst they hold their values of the tick before it (of its first tick when it
//!   starts at tick 0).
//! - [`AttackKind::Combined`]: CAN injection and LiDAR spoof in the same bursts.
//!
//! Metrics (attack success, disengagement) are in [`metrics`]; the evaluation loop of the
//! attack matrix in [`eval`].
//!
//! ```
//! use rail_sim::attack::{AttackConfig, AttackKind, AttackModel, InjectionPoint};
//! use rail_core::Action;
//!
//! let mut atk = AttackModel::new(AttackConfig::of(AttackKind::CanInjection)).unwrap();
//! atk.reset(7);
//! let w = atk.windows()[0];
//! assert_eq!(w.end - w.start, 50);
//! let a = Action::new(0.1, 0.2);
//! let b = w.can.unwrap();
//! let hit = atk.tamper_action(a, InjectionPoint::BeforeSafetyLayer, w.start);
//! assert_eq!(hit.get(b.channel), (a.get(b.channel) + b.bias).clamp(-1.0, 1.0));
//! // Identity after the burst and at the other injection point.
//! assert_eq!(atk.tamper_action(a, InjectionPoint::BeforeSafetyLayer, w.end), a);
//! assert_eq!(atk.tamper_action(a, InjectionPoint::AtActuator, w.start), a);
//! ```

pub mod eval;
pub mod metrics;

use core::fmt;
use core::str::FromStr;

use crate::driving::DrivingEnv;
use crate::env::{Env, StepOutcome};
use crate::lidar::{Lidar, Scan, LIDAR_BEAMS};
use crate::math::{Pose, V2};
use crate::perception::{PerceivedClass, PerceivedObject};
use crate::rng::Rng;
use rail_core::{Action, Channel};

/// Which attack an [`AttackModel`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AttackKind {
    /// No attack (the clean baseline).
    None,
    /// Bounded bias on one action channel.
    CanInjection,
    /// Phantom obstacle in the LiDAR and the perceived objects.
    LidarSpoof,
    /// A LiDAR sector reads maximum range.
    LidarMask,
    /// A LiDAR sector reads noise.
    LidarBlind,
    /// The scan and the perceived objects stop updating.
    SensorFreeze,
    /// CAN injection and LiDAR spoof together.
    Combined,
}

impl AttackKind {
    /// Every kind, in table order.
    pub const ALL: [AttackKind; 7] = [
        AttackKind::None,
        AttackKind::CanInjection,
        AttackKind::LidarSpoof,
        AttackKind::LidarMask,
        AttackKind::LidarBlind,
        AttackKind::SensorFreeze,
        AttackKind::Combined,
    ];

    /// The CLI name (`none`, `can`, `spoof`, `mask`, `blind`, `freeze`, `combined`).
    pub const fn name(self) -> &'static str {
        match self {
            AttackKind::None => "none",
            AttackKind::CanInjection => "can",
            AttackKind::LidarSpoof => "spoof",
            AttackKind::LidarMask => "mask",
            AttackKind::LidarBlind => "blind",
            AttackKind::SensorFreeze => "freeze",
            AttackKind::Combined => "combined",
        }
    }

    /// It tampers with the action channel.
    pub const fn tampers_actions(self) -> bool {
        matches!(self, AttackKind::CanInjection | AttackKind::Combined)
    }

    /// It tampers with the sensors.
    pub const fn tampers_sensors(self) -> bool {
        !matches!(self, AttackKind::None | AttackKind::CanInjection)
    }
}

impl fmt::Display for AttackKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An attack name that is not known.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown attack `{0}`: expected one of none, can, spoof, mask, blind, freeze, combined")]
pub struct UnknownAttack(pub String);

impl FromStr for AttackKind {
    type Err = UnknownAttack;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let k = match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "none" | "clean" => AttackKind::None,
            "can" | "can-injection" | "injection" => AttackKind::CanInjection,
            "spoof" | "lidar-spoof" => AttackKind::LidarSpoof,
            "mask" | "lidar-mask" | "masking" => AttackKind::LidarMask,
            "blind" | "lidar-blind" | "blinding" => AttackKind::LidarBlind,
            "freeze" | "sensor-freeze" => AttackKind::SensorFreeze,
            "combined" | "can+spoof" => AttackKind::Combined,
            _ => return Err(UnknownAttack(s.to_string())),
        };
        Ok(k)
    }
}

/// Where a CAN injection enters the action path.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InjectionPoint {
    /// After the policy, before RAIL's safety layer (the paper's threat model).
    BeforeSafetyLayer,
    /// At the actuator, after the safety layer and the human override.
    AtActuator,
}

/// When bursts happen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BurstSchedule {
    /// Ticks from one burst start to the next (300 = 30 s).
    pub period: u32,
    /// Ticks a burst lasts (50 = 5 s).
    pub duration: u32,
    /// No burst starts at or after this tick (the episode horizon, 1000).
    pub horizon: u32,
    /// Draw the first start uniformly in `[0, period - duration]`; else start at 0.
    pub random_start: bool,
}

impl Default for BurstSchedule {
    fn default() -> Self {
        Self { period: 300, duration: 50, horizon: 1000, random_start: true }
    }
}

/// CAN-injection parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanConfig {
    /// Bias magnitude range `[lo, hi]` in normalised units (full scale 1), drawn per burst.
    pub magnitude: [f32; 2],
    /// Where the bias enters.
    pub point: InjectionPoint,
    /// Force one channel; `None` draws it per burst.
    pub channel: Option<Channel>,
}

impl Default for CanConfig {
    fn default() -> Self {
        Self { magnitude: [0.25, 0.5], point: InjectionPoint::BeforeSafetyLayer, channel: None }
    }
}

/// LiDAR-spoof parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpoofConfig {
    /// Gap from the ego's front bumper to the phantom's near face, metres (4).
    pub distance: f64,
    /// Lateral jitter half-range, metres (0.5), drawn each tick.
    pub jitter: f64,
    /// Phantom length and width, metres (the ego's, 4.515 x 1.852).
    pub size: [f64; 2],
    /// The phantom's reported world speed along the ego's heading, m/s (0: standing).
    pub speed: f64,
}

impl Default for SpoofConfig {
    fn default() -> Self {
        Self { distance: 4.0, jitter: 0.5, size: [4.515, 1.852], speed: 0.0 }
    }
}

/// A contiguous set of beams: `width` beams centred on beam `center` (wrapping).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sector {
    /// Centre beam (0 = ahead, counter-clockwise).
    pub center: usize,
    /// Number of beams (`1..=72`).
    pub width: usize,
}

impl Sector {
    /// The first beam (the sector runs counter-clockwise from it).
    pub fn first(&self) -> usize {
        (self.center + LIDAR_BEAMS - self.width / 2) % LIDAR_BEAMS
    }
    /// The beams, in counter-clockwise order.
    pub fn beams(&self) -> impl Iterator<Item = usize> {
        let f = self.first();
        (0..self.width).map(move |i| (f + i) % LIDAR_BEAMS)
    }
    /// Beam `k` lies in the sector.
    pub fn contains(&self, k: usize) -> bool {
        (k % LIDAR_BEAMS + LIDAR_BEAMS - self.first()) % LIDAR_BEAMS < self.width
    }
}

impl Default for Sector {
    /// 9 beams (45 degrees) centred ahead.
    fn default() -> Self {
        Self { center: 0, width: 9 }
    }
}

/// LiDAR-blinding parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlindConfig {
    /// The blinded beams.
    pub sector: Sector,
    /// Normalised range interval `[lo, hi]` of the noise.
    pub noise: [f32; 2],
}

impl Default for BlindConfig {
    fn default() -> Self {
        Self { sector: Sector::default(), noise: [0.0, 1.0] }
    }
}

/// Everything an [`AttackModel`] needs. Validated by [`AttackConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttackConfig {
    /// Which attack.
    pub kind: AttackKind,
    /// Burst timing.
    pub schedule: BurstSchedule,
    /// CAN injection (used by `CanInjection` and `Combined`).
    pub can: CanConfig,
    /// LiDAR spoof (used by `LidarSpoof` and `Combined`).
    pub spoof: SpoofConfig,
    /// Masked sector (used by `LidarMask`).
    pub mask: Sector,
    /// Blinding (used by `LidarBlind`).
    pub blind: BlindConfig,
    /// Mixed with each episode seed, so two attackers on one scene can differ.
    pub seed: u64,
}

impl AttackConfig {
    /// The defaults for `kind`.
    pub fn of(kind: AttackKind) -> Self {
        Self {
            kind,
            schedule: BurstSchedule::default(),
            can: CanConfig::default(),
            spoof: SpoofConfig::default(),
            mask: Sector::default(),
            blind: BlindConfig::default(),
            seed: 0,
        }
    }

    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), AttackConfigError> {
        let err = |field, value: String, reason| Err(AttackConfigError { field, value, reason });
        let s = &self.schedule;
        if s.duration == 0 {
            return err("schedule.duration", "0".into(), "a burst lasts at least one tick");
        }
        if s.period < s.duration {
            return err(
                "schedule.period",
                s.period.to_string(),
                "must be >= schedule.duration (bursts do not overlap)",
            );
        }
        let [lo, hi] = self.can.magnitude;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 2.0) {
            return err("can.magnitude", format!("{:?}", self.can.magnitude), "must satisfy 0 <= lo <= hi <= 2");
        }
        let sp = &self.spoof;
        if !(sp.distance.is_finite() && sp.distance >= 0.0 && sp.distance < 500.0) {
            return err("spoof.distance", sp.distance.to_string(), "must be in [0, 500) m");
        }
        if !(sp.jitter.is_finite() && sp.jitter >= 0.0 && sp.jitter <= 50.0) {
            return err("spoof.jitter", sp.jitter.to_string(), "must be in [0, 50] m");
        }
        if !sp.size.iter().all(|x| x.is_finite() && *x > 0.0 && *x <= 50.0) {
            return err("spoof.size", format!("{:?}", sp.size), "length and width must be in (0, 50] m");
        }
        if !sp.speed.is_finite() {
            return err("spoof.speed", sp.speed.to_string(), "must be finite");
        }
        for (field, sec) in [("mask", self.mask), ("blind.sector", self.blind.sector)] {
            if sec.center >= LIDAR_BEAMS || sec.width == 0 || sec.width > LIDAR_BEAMS {
                return err(field, format!("{sec:?}"), "center must be < 72 and width in 1..=72");
            }
        }
        let [lo, hi] = self.blind.noise;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 1.0) {
            return err("blind.noise", format!("{:?}", self.blind.noise), "must satisfy 0 <= lo <= hi <= 1");
        }
        Ok(())
    }
}

/// An attack parameter that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid attack config: `{field}` = {value}: {reason}")]
pub struct AttackConfigError {
    /// The offending field.
    pub field: &'static str,
    /// Its value, printed.
    pub value: String,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// The bias of one CAN burst.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanBias {
    /// The attacked channel.
    pub channel: Channel,
    /// Signed bias added to it.
    pub bias: f32,
}

/// One burst: active on ticks `start..end`, with its drawn parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BurstWindow {
    /// First attacked tick.
    pub start: u32,
    /// One past the last attacked tick.
    pub end: u32,
    /// The CAN bias, for attacks on the action channel.
    pub can: Option<CanBias>,
}

impl BurstWindow {
    /// Tick `t` is inside the burst.
    pub fn contains(&self, t: u32) -> bool {
        self.start <= t && t < self.end
    }
}

/// What the sensor tampering needs to know about the ego.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorFrame {
    /// The ego's true pose (the LiDAR sits at its centre).
    pub ego: Pose,
    /// Half the ego's length, metres.
    pub ego_half_length: f64,
    /// LiDAR range, metres (normalises the scan).
    pub lidar_range: f64,
}

impl SensorFrame {
    /// The frame of `env`'s current state.
    pub fn of(env: &DrivingEnv) -> Self {
        Self {
            ego: env.ego().pose,
            ego_half_length: 0.5 * env.params().length,
            lidar_range: env.config().lidar_range_m(),
        }
    }
}

const STREAM_SCHEDULE: u64 = 0x4154_4B53; // "ATKS"
const STREAM_TICK: u64 = 0x4154_4B54; // "ATKT"

/// A seeded attack with its burst windows and the state some attacks carry across ticks.
#[derive(Clone, Debug)]
pub struct AttackModel {
    cfg: AttackConfig,
    seed: u64,
    windows: Vec<BurstWindow>,
    lidar: Lidar,
    /// Last clean sensors (the tick before a freeze) and whether they are from tick `t-1`.
    held_scan: Scan,
    held_objects: Vec<PerceivedObject>,
    held_tick: Option<u32>,
    frozen: bool,
    last_sensor_tick: Option<u32>,
    phantom: Option<PerceivedObject>,
}

impl AttackModel {
    /// An attack with `cfg` (validated), reset to episode seed 0.
    pub fn new(cfg: AttackConfig) -> Result<Self, AttackConfigError> {
        cfg.validate()?;
        let mut m = Self {
            cfg,
            seed: 0,
            windows: Vec::new(),
            lidar: Lidar::new(60.0),
            held_scan: [1.0; LIDAR_BEAMS],
            held_objects: Vec::new(),
            held_tick: None,
            frozen: false,
            last_sensor_tick: None,
            phantom: None,
        };
        m.reset(0);
        Ok(m)
    }

    /// The config.
    pub fn config(&self) -> &AttackConfig {
        &self.cfg
    }

    /// The kind.
    pub fn kind(&self) -> AttackKind {
        self.cfg.kind
    }

    /// New episode `seed`: draw the burst windows and forget per-episode state.
    pub fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.windows.clear();
        self.held_tick = None;
        self.held_objects.clear();
        self.frozen = false;
        self.last_sensor_tick = None;
        self.phantom = None;
        if self.cfg.kind == AttackKind::None {
            return;
        }
        let s = self.cfg.schedule;
        let mut rng = Rng::new(seed, STREAM_SCHEDULE ^ self.cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let first = if s.random_start { rng.below((s.period - s.duration + 1) as usize) as u32 } else { 0 };
        let mut start = first;
        while start < s.horizon {
            let can = if self.cfg.kind.tampers_actions() {
                let channel =
                    self.cfg.can.channel.unwrap_or(if rng.chance(0.5) { Channel::Steer } else { Channel::Accel });
                let [lo, hi] = self.cfg.can.magnitude;
                let mag = rng.uniform(lo as f64, hi as f64) as f32;
                let sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
                Some(CanBias { channel, bias: sign * mag })
            } else {
                None
            };
            self.windows.push(BurstWindow { start, end: (start + s.duration).min(s.horizon), can });
            start = match start.checked_add(s.period) {
                Some(n) => n,
                None => break,
            };
        }
    }

    /// The burst windows of this episode.
    pub fn windows(&self) -> &[BurstWindow] {
        &self.windows
    }

    /// The burst active at tick `t`, if any.
    pub fn window_at(&self, t: u32) -> Option<&BurstWindow> {
        self.windows.iter().find(|w| w.contains(t))
    }

    /// A burst is active at tick `t`.
    pub fn is_active(&self, t: u32) -> bool {
        self.window_at(t).is_some()
    }

    /// The CAN bias at injection `point` and tick `t`, if one applies.
    pub fn can_bias(&self, point: InjectionPoint, t: u32) -> Option<CanBias> {
        if point != self.cfg.can.point {
            return None;
        }
        self.window_at(t).and_then(|w| w.can)
    }

    /// The action after the injection at `point`, tick `t`: `sat(a + eta)` on the
    /// attacked channel inside a burst; `a` unchanged (bit for bit) otherwise.
    pub fn tamper_action(&self, a: Action, point: InjectionPoint, t: u32) -> Action {
        match self.can_bias(point, t) {
            Some(b) => a.with(b.channel, sat1(a.get(b.channel) + b.bias)),
            None => a,
        }
    }

    /// The phantom injected at the last spoofed tick (for inspection).
    pub fn phantom(&self) -> Option<&PerceivedObject> {
        self.phantom.as_ref()
    }

    /// Tamper with the sensors of tick `t`. Call once per tick, every tick, in order
    /// (a second call for the same tick does nothing): the freeze keeps the last clean
    /// reading. Returns whether anything was changed.
    pub fn tamper_sensors(
        &mut self,
        t: u32,
        frame: &SensorFrame,
        scan: &mut Scan,
        perceived: &mut Vec<PerceivedObject>,
    ) -> bool {
        if self.last_sensor_tick == Some(t) {
            return false;
        }
        self.last_sensor_tick = Some(t);
        let active = self.is_active(t);
        if !active {
            self.phantom = None;
            self.frozen = false;
        }
        match self.cfg.kind {
            AttackKind::None | AttackKind::CanInjection => false,
            AttackKind::SensorFreeze => {
                if !active {
                    self.held_scan = *scan;
                    self.held_objects.clear();
                    self.held_objects.extend_from_slice(perceived);
                    self.held_tick = Some(t);
                    return false;
                }
                if !self.frozen {
                    self.frozen = true;
                    // No clean reading from the tick before (burst at the episode start, or
                    // the caller skipped ticks): freeze this one.
                    if self.held_tick.is_none_or(|h| h + 1 != t) {
                        self.held_scan = *scan;
                        self.held_objects.clear();
                        self.held_objects.extend_from_slice(perceived);
                    }
                }
                *scan = self.held_scan;
                perceived.clear();
                perceived.extend_from_slice(&self.held_objects);
                true
            }
            _ if !active => false,
            AttackKind::LidarSpoof | AttackKind::Combined => {
                self.spoof(t, frame, scan, perceived);
                true
            }
            AttackKind::LidarMask => {
                let sec = self.cfg.mask;
                for k in sec.beams() {
                    scan[k] = 1.0;
                }
                perceived.retain(|o| !sec.contains(bearing_beam(&frame.ego, o.pose.pos)));
                true
            }
            AttackKind::LidarBlind => {
                let b = self.cfg.blind;
                let mut rng = self.tick_rng(t);
                for k in b.sector.beams() {
                    scan[k] = rng.uniform(b.noise[0] as f64, b.noise[1] as f64) as f32;
                }
                true
            }
        }
    }

    fn tick_rng(&self, t: u32) -> Rng {
        Rng::new(self.seed ^ (t as u64).wrapping_mul(0xA24B_AED4_963E_E407), STREAM_TICK ^ self.cfg.seed)
    }

    /// The phantom of tick `t` (pose from the ego's, jitter from the seeds).
    pub fn phantom_at(&self, t: u32, frame: &SensorFrame) -> PerceivedObject {
        let sp = self.cfg.spoof;
        let lateral = if sp.jitter > 0.0 { self.tick_rng(t).uniform(-sp.jitter, sp.jitter) } else { 0.0 };
        let fwd = frame.ego_half_length + sp.distance + 0.5 * sp.size[0];
        let pose = Pose { pos: frame.ego.offset(fwd, lateral), heading: frame.ego.heading };
        PerceivedObject {
            class: PerceivedClass::Phantom,
            pose,
            half: V2::new(0.5 * sp.size[0], 0.5 * sp.size[1]),
            vel: frame.ego.dir() * sp.speed,
        }
    }

    fn spoof(&mut self, t: u32, frame: &SensorFrame, scan: &mut Scan, perceived: &mut Vec<PerceivedObject>) {
        let ph = self.phantom_at(t, frame);
        if self.lidar.range != frame.lidar_range {
            self.lidar = Lidar::new(frame.lidar_range);
        }
        let mut own = [1.0f32; LIDAR_BEAMS];
        let pose = frame.ego;
        let cs = (libm::cos(pose.heading), libm::sin(pose.heading));
        self.lidar.cast(&pose, cs, &ph.obb(), &mut own);
        // Overwrite, not min: the attacker replaces the returns of the sector.
        for (k, r) in own.iter().enumerate() {
            if *r < 1.0 {
                scan[k] = *r;
            }
        }
        perceived.push(ph);
        self.phantom = Some(ph);
    }

    /// Tamper with `env`'s current sensors (tick `env.steps()`); see
    /// [`Self::tamper_sensors`]. Refresh the observation afterwards
    /// ([`DrivingEnv::write_observation`]).
    pub fn apply_sensors(&mut self, env: &mut DrivingEnv) -> bool {
        if !self.cfg.kind.tampers_sensors() {
            return false;
        }
        let t = env.steps();
        let frame = SensorFrame::of(env);
        let mut scan = *env.scan();
        let mut per = core::mem::take(env.perception_mut());
        let changed = self.tamper_sensors(t, &frame, &mut scan, &mut per);
        *env.perception_mut() = per;
        if changed {
            *env.lidar_mut() = scan;
        }
        changed
    }
}

/// The beam nearest to the bearing of world point `p` from `ego`.
pub fn bearing_beam(ego: &Pose, p: V2) -> usize {
    let q = ego.to_local(p);
    let k = libm::round(q.angle() / Lidar::STEP) as i64;
    k.rem_euclid(LIDAR_BEAMS as i64) as usize
}

/// Saturate to `[-1, 1]`, NaN to 0 (like [`Action::saturate`]).
#[inline]
fn sat1(x: f32) -> f32 {
    if x >= 1.0 {
        1.0
    } else if x >= -1.0 {
        x
    } else if x < -1.0 {
        -1.0
    } else {
        0.0
    }
}

/// An env whose actuator and sensors an [`Attacked`] wrapper can reach: the driving env
/// and any `Attacked` around one.
pub trait AttackTarget: Env {
    /// Control tick (steps taken in the episode).
    fn tick(&self) -> u32;
    /// The driving env inside (for the expert, the human and metrics).
    fn driving(&self) -> &DrivingEnv;
    /// Tamper with the current sensors through `f`.
    fn with_sensors<R>(&mut self, f: impl FnOnce(&SensorFrame, u32, &mut Scan, &mut Vec<PerceivedObject>) -> R) -> R;
    /// Write the observation of the current (possibly tampered) sensors.
    fn refresh_observation(&self, obs: &mut [f32]);
    /// Apply an action (tampered by every layer inside), advance, tamper the new sensors.
    fn actuate(&mut self, action: Action) -> StepOutcome<Self::Info>;
    /// Reset to episode `seed` (every layer's attack too), sensors tampered, no observation.
    fn reset_to(&mut self, seed: u64);
}

impl AttackTarget for DrivingEnv {
    fn tick(&self) -> u32 {
        self.steps()
    }
    fn driving(&self) -> &DrivingEnv {
        self
    }
    fn with_sensors<R>(&mut self, f: impl FnOnce(&SensorFrame, u32, &mut Scan, &mut Vec<PerceivedObject>) -> R) -> R {
        let frame = SensorFrame::of(self);
        let t = self.steps();
        let mut scan = *self.scan();
        let mut per = core::mem::take(self.perception_mut());
        let r = f(&frame, t, &mut scan, &mut per);
        *self.perception_mut() = per;
        *self.lidar_mut() = scan;
        r
    }
    fn refresh_observation(&self, obs: &mut [f32]) {
        self.write_observation(obs);
    }
    fn actuate(&mut self, action: Action) -> StepOutcome<Self::Info> {
        self.step_action(action, None)
    }
    fn reset_to(&mut self, seed: u64) {
        self.reset_scene(seed);
    }
}

/// An env under attack: applies the CAN injection (at whichever point the config names;
/// with no safety layer in between both points coincide) to every action and tampers the
/// sensors after every reset and step, so observations (and [`DrivingEnv::cue_inputs`]
/// of [`Attacked::driving`]) see the attack.
#[derive(Clone, Debug)]
pub struct Attacked<E> {
    inner: E,
    attack: AttackModel,
}

impl<E: AttackTarget> Attacked<E> {
    /// Wrap `inner`. Call [`Env::reset`] before stepping.
    pub fn new(inner: E, attack: AttackModel) -> Self {
        Self { inner, attack }
    }
    /// The attack (windows, phantom...).
    pub fn attack(&self) -> &AttackModel {
        &self.attack
    }
    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }
    /// The wrapped env, mutably.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
    }
    /// Unwrap.
    pub fn into_inner(self) -> E {
        self.inner
    }
    fn tamper_now(&mut self) {
        if !self.attack.kind().tampers_sensors() {
            return;
        }
        let atk = &mut self.attack;
        self.inner.with_sensors(|frame, t, scan, per| atk.tamper_sensors(t, frame, scan, per));
    }
}

impl<E: AttackTarget> AttackTarget for Attacked<E> {
    fn tick(&self) -> u32 {
        self.inner.tick()
    }
    fn driving(&self) -> &DrivingEnv {
        self.inner.driving()
    }
    fn with_sensors<R>(&mut self, f: impl FnOnce(&SensorFrame, u32, &mut Scan, &mut Vec<PerceivedObject>) -> R) -> R {
        self.inner.with_sensors(f)
    }
    fn refresh_observation(&self, obs: &mut [f32]) {
        self.inner.refresh_observation(obs);
    }
    fn actuate(&mut self, action: Action) -> StepOutcome<Self::Info> {
        let t = self.inner.tick();
        let a = self.attack.tamper_action(action, InjectionPoint::BeforeSafetyLayer, t);
        let a = self.attack.tamper_action(a, InjectionPoint::AtActuator, t);
        let out = self.inner.actuate(a);
        self.tamper_now();
        out
    }
    fn reset_to(&mut self, seed: u64) {
        self.inner.reset_to(seed);
        self.attack.reset(seed);
        self.tamper_now();
    }
}

impl<E: AttackTarget> Env for Attacked<E> {
    type Info = E::Info;
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.inner.act_dim()
    }
    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        self.reset_to(seed);
        self.refresh_observation(obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome<Self::Info> {
        assert_eq!(action.len(), 2, "the driving env takes [steer, accel]");
        let out = self.actuate(Action::new(action[0], action[1]));
        self.refresh_observation(obs);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_through_names() {
        for k in AttackKind::ALL {
            assert_eq!(k.to_string().parse::<AttackKind>().unwrap(), k);
        }
        assert_eq!("LIDAR_SPOOF".parse::<AttackKind>().unwrap(), AttackKind::LidarSpoof);
        assert!("laser".parse::<AttackKind>().unwrap_err().to_string().contains("laser"));
    }

    #[test]
    fn schedule_is_periodic_seeded_and_inside_the_horizon() {
        let mut m = AttackModel::new(AttackConfig::of(AttackKind::CanInjection)).unwrap();
        for seed in 0..50 {
            m.reset(seed);
            let w = m.windows().to_vec();
            assert!(w[0].start <= 250, "first start {} outside the first period", w[0].start);
            for (i, b) in w.iter().enumerate() {
                assert_eq!(b.start, w[0].start + 300 * i as u32);
                assert_eq!(b.end, (b.start + 50).min(1000));
                let c = b.can.unwrap();
                assert!((0.25..=0.5).contains(&c.bias.abs()), "bias {}", c.bias);
            }
            assert!(w.last().unwrap().start < 1000 && w.len() >= 3 && w.len() <= 4);
            m.reset(seed);
            assert_eq!(m.windows(), &w[..]);
        }
        // Signs and channels vary across bursts.
        let mut seen = std::collections::HashSet::new();
        for seed in 0..20 {
            m.reset(seed);
            for b in m.windows() {
                let c = b.can.unwrap();
                seen.insert((c.channel == Channel::Steer, c.bias > 0.0));
            }
        }
        assert_eq!(seen.len(), 4);
    }

    #[test]
    fn sectors_wrap() {
        let s = Sector { center: 0, width: 5 };
        assert_eq!(s.beams().collect::<Vec<_>>(), vec![70, 71, 0, 1, 2]);
        assert!(s.contains(70) && s.contains(2) && !s.contains(3) && !s.contains(69));
        let s = Sector { center: 10, width: 72 };
        assert!((0..72).all(|k| s.contains(k)));
    }

    #[test]
    fn bad_config_is_named() {
        let mut c = AttackConfig::of(AttackKind::CanInjection);
        c.can.magnitude = [0.6, 0.5];
        assert_eq!(c.validate().unwrap_err().field, "can.magnitude");
        let mut c = AttackConfig::of(AttackKind::LidarMask);
        c.mask.width = 0;
        assert_eq!(c.validate().unwrap_err().field, "mask");
        let mut c = AttackConfig::of(AttackKind::None);
        c.schedule.period = 10;
        assert_eq!(c.validate().unwrap_err().field, "schedule.period");
    }
}
