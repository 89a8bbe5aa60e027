//! TOML configuration files for the whole controller.
//!
//! A file mirrors [`RailConfig`] key for key, plus the standard shields' parameters and
//! where the OOD model comes from. Every key is optional: a missing key takes
//! rail-core's default, so the empty file is the paper's configuration. Unknown keys
//! are errors, so a typo (`horizn = 30`) cannot silently leave a default in place.
//!
//! ```toml
//! version = 1            # file format version
//! beams = 72             # LiDAR beams N the OOD model is for
//! ema_beta = 0.5
//! alpha_rate = 0.25
//!
//! [weights]              # Noisy-OR weights, on the simplex
//! curvature = 0.3
//! ttc = 0.4
//! ood = 0.3
//!
//! [authority]
//! tau = 0.3
//! full = 0.6
//!
//! [curvature]            # kappa_max, gain, v_floor, speed_max, kappa_plan_max, yaw_rate_max
//! [ttc]                  # tau, eps, gap_max, closing_speed_max
//!
//! [ood]                  # exactly one of:
//! model = "ood.railood"  #   a model file (relative to this file), see `model_file`
//! # isotropic = { mean = 0.8, std = 0.25 }   (the uncalibrated default)
//! # inline = { mean = [...], whitening = [[...], ...], mu_m = 9.1, delta_m = 0.8 }
//! # range_tolerance = 0.001                   (overrides the model's)
//!
//! [bandit]               # learning_rate, baseline, theta_max, temperature, temperature_min,
//!                        # temperature_decay, effort_penalty, horizon, seed
//! [[bandit.arms]]        # exactly 9 arms, each a shield (name or index), gain and prior
//! shield = "steering_guard"
//! gain = 0.35
//! theta0 = [2.0, 0.0, 0.0]
//!
//! [shields.steering_guard]   # wheelbase, max_steer
//! [shields.speed_cap]        # v_high, v_low, k_p
//! ```
//!
//! A file must end with a newline: TOML has no checksum, and a file cut inside a value
//! often still parses (`closing_speed_max = 100.0` cut to `= 10`), so a missing final
//! newline is reported as a probable truncation.
//!
//! Errors name the file, the key as a dotted path (`bandit.arms[3].gain`), the line
//! when it can be found, and the reason; rail-core's own validation errors are mapped
//! back to the key that holds the value.

use crate::fsutil::write_atomic;
use crate::model_file::{self, ModelFileError};
use rail_core::bandit::BanditConfig;
use rail_core::{
    Arm, AuthorityMap, ConfigError, ConfigErrorKind, CurvatureCue, OodModel, Rail, RailConfig, SpeedCap,
    StandardShields, SteeringGuard, TtcCue,
};
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::path::{Path, PathBuf};

/// Version of the file format this crate reads and writes.
pub const CONFIG_VERSION: u32 = 1;
/// Arms the standard controller has.
pub const ARMS: usize = 9;
/// Capacity of the pending-decision ring of the controller a file builds.
pub const RING: usize = rail_core::rail::DEFAULT_RING;

/// A configuration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// Reading or writing the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not valid TOML, or a value of the wrong type, or an unknown key.
    #[error("{}: {}{reason}", At(path, *line, *column), key_prefix(key))]
    Parse {
        /// The file.
        path: PathBuf,
        /// Dotted key path, empty for a syntax error outside any key.
        key: String,
        /// 1-based line, when known.
        line: Option<usize>,
        /// 1-based column, when known.
        column: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// A value is well-formed but not allowed.
    #[error("{}: `{key}` {reason}", At(path, *line, None))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted key path.
        key: String,
        /// 1-based line, when known.
        line: Option<usize>,
        /// Why it is rejected.
        reason: String,
    },
    /// The OOD model file named by `ood.model` could not be loaded.
    #[error("{}: `ood.model`: {source}", At(path, *line, None))]
    Model {
        /// The configuration file.
        path: PathBuf,
        /// Line of the `model` key, when known.
        line: Option<usize>,
        /// What went wrong with the model file.
        source: ModelFileError,
    },
    /// The configuration could not be written as TOML.
    #[error("{}: cannot serialise the configuration: {reason}", path.display())]
    Serialize {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl ConfigFileError {
    /// The dotted key the error is about, if any.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Parse { key, .. } | Self::Invalid { key, .. } => Some(key),
            Self::Model { .. } => Some("ood.model"),
            _ => None,
        }
    }
    /// The 1-based line the error is on, if known.
    pub fn line(&self) -> Option<usize> {
        match self {
            Self::Parse { line, .. } | Self::Invalid { line, .. } | Self::Model { line, .. } => *line,
            _ => None,
        }
    }
}

struct At<'a>(&'a Path, Option<usize>, Option<usize>);

impl fmt::Display for At<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0.display())?;
        if let Some(l) = self.1 {
            write!(f, ":{l}")?;
            if let Some(c) = self.2 {
                write!(f, ":{c}")?;
            }
        }
        Ok(())
    }
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("`{key}`: ")
    }
}

/// A shield of the standard library, by name (`steering_guard`, `brake_bias`,
/// `speed_cap`) or index (0, 1, 2). Written as the name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShieldRef(pub u8);

const SHIELD_NAMES: [&str; 3] = ["steering_guard", "brake_bias", "speed_cap"];

impl Serialize for ShieldRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match SHIELD_NAMES.get(usize::from(self.0)) {
            Some(n) => s.serialize_str(n),
            None => s.serialize_u8(self.0),
        }
    }
}

impl<'de> Deserialize<'de> for ShieldRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ShieldRef;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a shield name (\"steering_guard\", \"brake_bias\", \"speed_cap\") or index 0..=2")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ShieldRef, E> {
                u8::try_from(v).map(ShieldRef).map_err(|_| E::invalid_value(de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ShieldRef, E> {
                u8::try_from(v).map(ShieldRef).map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ShieldRef, E> {
                SHIELD_NAMES
                    .iter()
                    .position(|n| *n == v)
                    .map(|i| ShieldRef(i as u8))
                    .ok_or_else(|| E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(V)
    }
}

/// `[weights]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeightsSection {
    /// `w_curv`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub curvature: f32,
    /// `w_ttc`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub ttc: f32,
    /// `w_ood`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub ood: f32,
}

impl Default for WeightsSection {
    fn default() -> Self {
        let [curvature, ttc, ood] = RailConfig::<1>::default().weights;
        Self { curvature, ttc, ood }
    }
}

/// `[authority]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AuthoritySection {
    /// Threshold `tau`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub tau: f32,
    /// IRS of full authority.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub full: f32,
}

impl Default for AuthoritySection {
    fn default() -> Self {
        let a = AuthorityMap::default();
        Self { tau: a.tau, full: a.full }
    }
}

/// `[curvature]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurvatureSection {
    /// Normalising curvature, 1/m.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub kappa_max: f32,
    /// Logistic gain.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub gain: f32,
    /// Speed floor, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub v_floor: f32,
    /// Largest credible speed, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub speed_max: f32,
    /// Largest credible planned curvature, 1/m.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub kappa_plan_max: f32,
    /// Largest credible yaw rate, rad/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub yaw_rate_max: f32,
}

impl Default for CurvatureSection {
    fn default() -> Self {
        CurvatureCue::default().into()
    }
}

impl From<CurvatureCue> for CurvatureSection {
    fn from(c: CurvatureCue) -> Self {
        Self {
            kappa_max: c.kappa_max,
            gain: c.gain,
            v_floor: c.v_floor,
            speed_max: c.speed_max,
            kappa_plan_max: c.kappa_plan_max,
            yaw_rate_max: c.yaw_rate_max,
        }
    }
}

/// `[ttc]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TtcSection {
    /// Time scale, s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub tau: f32,
    /// Closing-speed floor, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub eps: f32,
    /// Largest credible gap, m.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub gap_max: f32,
    /// Largest credible closing speed, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub closing_speed_max: f32,
}

impl Default for TtcSection {
    fn default() -> Self {
        let t = TtcCue::default();
        Self { tau: t.tau, eps: t.eps, gap_max: t.gap_max, closing_speed_max: t.closing_speed_max }
    }
}

/// `ood.isotropic`: the uncalibrated placeholder model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IsotropicOod {
    /// Mean of every beam.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub mean: f32,
    /// Standard deviation of every beam.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub std: f32,
}

/// `ood.inline`: a whole model in the file (used by recordings, which must be
/// self-contained). `whitening` row `i` holds `W[i][0..=i]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InlineOod {
    /// Clean-scan mean, `N` values.
    #[serde(serialize_with = "crate::float::ser_f32_seq")]
    pub mean: Vec<f32>,
    /// Lower triangle of `W = L^-1`, row by row.
    #[serde(serialize_with = "crate::float::ser_f32_seq2")]
    pub whitening: Vec<Vec<f32>>,
    /// Centre of the distance.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub mu_m: f32,
    /// Scale of the distance.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub delta_m: f32,
}

impl InlineOod {
    /// The inline form of a model (its range tolerance goes to `ood.range_tolerance`).
    pub fn from_model<const N: usize>(m: &OodModel<N>) -> Self {
        Self {
            mean: m.mean().to_vec(),
            whitening: m.whitening().iter().enumerate().map(|(i, r)| r[..=i].to_vec()).collect(),
            mu_m: m.mu_m(),
            delta_m: m.delta_m(),
        }
    }
}

/// `[ood]`: where the OOD model comes from. Set exactly one of `model`, `isotropic`,
/// `inline`; none means rail-core's isotropic default (mean 0.8, std 0.25).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OodSection {
    /// Path of a model file (see [`crate::model_file`]), relative to the config file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<PathBuf>,
    /// Range tolerance; overrides the model's own when set.
    #[serde(skip_serializing_if = "Option::is_none", serialize_with = "crate::float::ser_opt_f32")]
    pub range_tolerance: Option<f32>,
    /// An isotropic placeholder model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub isotropic: Option<IsotropicOod>,
    /// A model written out in full.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inline: Option<InlineOod>,
}

impl OodSection {
    /// rail-core's default: `isotropic = { mean = 0.8, std = 0.25 }`.
    pub fn rail_default() -> Self {
        Self { isotropic: Some(IsotropicOod { mean: 0.8, std: 0.25 }), ..Self::default() }
    }
    /// A reference to a model file.
    pub fn file(path: impl Into<PathBuf>) -> Self {
        Self { model: Some(path.into()), ..Self::default() }
    }
    /// A model in full, range tolerance included.
    pub fn inline<const N: usize>(m: &OodModel<N>) -> Self {
        Self { inline: Some(InlineOod::from_model(m)), range_tolerance: Some(m.range_tolerance()), ..Self::default() }
    }
}

/// One `[[bandit.arms]]` entry.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmSection {
    /// The shield.
    pub shield: ShieldRef,
    /// Its gain, in `[0, 1]`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub gain: f32,
    /// Initial `theta_k` over `[curvature, ttc, ood]`; when omitted, rail-core's
    /// standard prior: 2 on the cue the arm's shield answers, 0 elsewhere.
    #[serde(default, skip_serializing_if = "Option::is_none", serialize_with = "crate::float::ser_opt_f32x3")]
    pub theta0: Option<[f32; 3]>,
}

impl ArmSection {
    /// `theta0`, or the standard prior when it is not set.
    pub fn theta0(&self) -> [f32; 3] {
        self.theta0.unwrap_or_else(|| {
            let mut t = [0.0; 3];
            // Shield i of the standard library answers cue i.
            if let Some(x) = t.get_mut(usize::from(self.shield.0)) {
                *x = 2.0;
            }
            t
        })
    }
}

/// `[bandit]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BanditSection {
    /// Learning rate `eta`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub learning_rate: f32,
    /// Feedback baseline `b`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub baseline: f32,
    /// Bound on `|theta_kj|`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub theta_max: f32,
    /// Initial temperature.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub temperature: f32,
    /// Temperature floor.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub temperature_min: f32,
    /// Temperature factor per update.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub temperature_decay: f32,
    /// Effort penalty `lambda`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub effort_penalty: f32,
    /// Feedback horizon `Delta`, ticks.
    pub horizon: u16,
    /// Sampling seed (below 2^63: TOML integers are signed 64-bit).
    pub seed: u64,
    /// The arms, exactly [`ARMS`] of them.
    pub arms: Vec<ArmSection>,
}

impl Default for BanditSection {
    fn default() -> Self {
        Self::from(&BanditConfig::<ARMS>::standard())
    }
}

impl From<&BanditConfig<ARMS>> for BanditSection {
    fn from(b: &BanditConfig<ARMS>) -> Self {
        Self {
            learning_rate: b.learning_rate,
            baseline: b.baseline,
            theta_max: b.theta_max,
            temperature: b.temperature,
            temperature_min: b.temperature_min,
            temperature_decay: b.temperature_decay,
            effort_penalty: b.effort_penalty,
            horizon: b.horizon,
            seed: b.seed,
            arms: b
                .arms
                .iter()
                .zip(&b.theta0)
                .map(|(a, t)| ArmSection { shield: ShieldRef(a.shield), gain: a.gain, theta0: Some(*t) })
                .collect(),
        }
    }
}

/// `[shields.steering_guard]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SteeringGuardSection {
    /// Wheelbase, m.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub wheelbase: f32,
    /// Steering angle at full command, rad.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub max_steer: f32,
}

impl Default for SteeringGuardSection {
    fn default() -> Self {
        let s = SteeringGuard::default();
        Self { wheelbase: s.wheelbase, max_steer: s.max_steer }
    }
}

/// `[shields.speed_cap]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpeedCapSection {
    /// Cap at gain 0, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub v_high: f32,
    /// Cap at gain 1, m/s.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub v_low: f32,
    /// Proportional gain.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub k_p: f32,
}

impl Default for SpeedCapSection {
    fn default() -> Self {
        let s = SpeedCap::default();
        Self { v_high: s.v_high, v_low: s.v_low, k_p: s.k_p }
    }
}

/// `[shields]` (the brake bias has no parameters).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldsSection {
    /// Shield 0.
    pub steering_guard: SteeringGuardSection,
    /// Shield 2.
    pub speed_cap: SpeedCapSection,
}

impl From<&StandardShields> for ShieldsSection {
    fn from(s: &StandardShields) -> Self {
        Self {
            steering_guard: SteeringGuardSection {
                wheelbase: s.steering_guard.wheelbase,
                max_steer: s.steering_guard.max_steer,
            },
            speed_cap: SpeedCapSection { v_high: s.speed_cap.v_high, v_low: s.speed_cap.v_low, k_p: s.speed_cap.k_p },
        }
    }
}

/// The whole file. `ConfigFile::default()` is rail-core's default configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfigFile {
    /// File format version, [`CONFIG_VERSION`].
    pub version: u32,
    /// LiDAR beams `N`.
    pub beams: usize,
    /// EMA factor `beta`.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub ema_beta: f32,
    /// Largest change of `alpha` per tick.
    #[serde(serialize_with = "crate::float::ser_f32")]
    pub alpha_rate: f32,
    /// `[weights]`.
    pub weights: WeightsSection,
    /// `[authority]`.
    pub authority: AuthoritySection,
    /// `[curvature]`.
    pub curvature: CurvatureSection,
    /// `[ttc]`.
    pub ttc: TtcSection,
    /// `[ood]`.
    pub ood: OodSection,
    /// `[bandit]`.
    pub bandit: BanditSection,
    /// `[shields]`.
    pub shields: ShieldsSection,
}

impl Default for ConfigFile {
    fn default() -> Self {
        let c = RailConfig::<72>::default();
        Self {
            version: CONFIG_VERSION,
            beams: 72,
            ema_beta: c.ema_beta,
            alpha_rate: c.alpha_rate,
            weights: WeightsSection::default(),
            authority: AuthoritySection::default(),
            curvature: CurvatureSection::default(),
            ttc: TtcSection::default(),
            ood: OodSection::rail_default(),
            bandit: BanditSection::default(),
            shields: ShieldsSection::default(),
        }
    }
}

/// A loaded, validated configuration.
#[derive(Clone, Debug)]
pub struct LoadedConfig<const N: usize = 72> {
    /// The controller configuration, validated.
    pub config: RailConfig<N, ARMS>,
    /// The shields, validated.
    pub shields: StandardShields,
    /// The file as parsed.
    pub file: ConfigFile,
    /// Where it came from.
    pub path: PathBuf,
}

impl<const N: usize> LoadedConfig<N> {
    /// A fresh controller with this configuration.
    pub fn rail(&self) -> Result<Rail<N, ARMS, StandardShields, RING>, ConfigError> {
        Rail::with_shields(self.config.clone(), self.shields)
    }
}

/// Why a section could not be turned into rail-core values (before the file is known).
enum Bad {
    Key(String, String),
    Model(ModelFileError),
}

fn bad(key: impl Into<String>, reason: impl Into<String>) -> Bad {
    Bad::Key(key.into(), reason.into())
}

fn kind_reason(kind: ConfigErrorKind) -> &'static str {
    match kind {
        ConfigErrorKind::NonFinite => "must be finite",
        ConfigErrorKind::NotPositive => "must be positive",
        ConfigErrorKind::OutOfRange => "is out of its allowed range",
        ConfigErrorKind::NotOnSimplex => "must be non-negative and sum to 1",
        ConfigErrorKind::Inconsistent => "contradicts another setting",
    }
}

/// rail-core's error, with the file's key and a reason that says what is allowed.
fn from_core(e: ConfigError, file: &ConfigFile, ood_key: &str) -> Bad {
    let f = e.field;
    let reason = match (f, e.kind) {
        ("weights", _) => {
            let w = &file.weights;
            format!("must be non-negative and sum to 1 (they sum to {})", w.curvature + w.ttc + w.ood)
        }
        ("authority.tau", _) => "must be in [0, 1)".into(),
        ("authority.full", ConfigErrorKind::Inconsistent) => "must be greater than `authority.tau`".into(),
        ("authority.full", _) => {
            let w = [file.weights.curvature, file.weights.ttc, file.weights.ood];
            format!(
                "must not exceed the largest reachable IRS 1 - prod(1 - w_i) = {} (full authority must be reachable)",
                rail_core::irs::max_reachable(&w)
            )
        }
        ("ema_beta" | "alpha_rate" | "bandit.temperature_decay", _) => "must be in (0, 1]".into(),
        ("curvature.speed_max", _) => "must be finite and greater than `curvature.v_floor`".into(),
        ("bandit.horizon", _) => format!("must be in 1..={RING} (the pending-decision ring)"),
        ("bandit.temperature", _) => "must be in [`bandit.temperature_min`, 1000]".into(),
        ("bandit.temperature_min", _) => "must be at least 0.001".into(),
        ("bandit.learning_rate" | "bandit.effort_penalty", _) => "must be in [0, 10]".into(),
        ("bandit.baseline", _) => "must be in [-10, 10]".into(),
        ("shields.speed_cap.v_high", _) => "must be finite and at least `shields.speed_cap.v_low`".into(),
        ("shields.speed_cap.v_low", _) => "must be finite and >= 0".into(),
        ("ood.range_tolerance", _) => "must be in [0, 0.5]".into(),
        (_, k) => kind_reason(k).into(),
    };
    // rail-core names the OOD model's parts `ood.*`; in the file they sit under the
    // table the model came from (`ood.isotropic.std`, `ood.inline.delta_m`).
    let key = match (f, f.strip_prefix("ood.")) {
        ("ood.range_tolerance", _) | (_, None) => f.to_string(),
        (_, Some(rest)) => format!("{ood_key}.{rest}"),
    };
    Bad::Key(key, reason)
}

impl ConfigFile {
    /// The file of a configuration; `ood` says how to write its OOD model (a model
    /// cannot be recovered from a `RailConfig` as a path).
    pub fn from_config<const N: usize>(c: &RailConfig<N, ARMS>, shields: &StandardShields, ood: OodSection) -> Self {
        Self {
            version: CONFIG_VERSION,
            beams: N,
            ema_beta: c.ema_beta,
            alpha_rate: c.alpha_rate,
            weights: WeightsSection { curvature: c.weights[0], ttc: c.weights[1], ood: c.weights[2] },
            authority: AuthoritySection { tau: c.authority.tau, full: c.authority.full },
            curvature: c.curvature.into(),
            ttc: TtcSection {
                tau: c.ttc.tau,
                eps: c.ttc.eps,
                gap_max: c.ttc.gap_max,
                closing_speed_max: c.ttc.closing_speed_max,
            },
            ood,
            bandit: BanditSection::from(&c.bandit),
            shields: ShieldsSection::from(shields),
        }
    }

    /// The file as TOML text.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string(self).map_err(|e| e.to_string())
    }

    fn ood_model<const N: usize>(&self, base: &Path) -> Result<(OodModel<N>, &'static str), Bad> {
        let o = &self.ood;
        let set = [o.model.is_some(), o.isotropic.is_some(), o.inline.is_some()];
        if set.iter().filter(|s| **s).count() > 1 {
            return Err(bad("ood", "set only one of `model`, `isotropic`, `inline`"));
        }
        let (model, key) = if let Some(p) = &o.model {
            let path = if p.is_absolute() { p.clone() } else { base.join(p) };
            (model_file::load::<N>(&path).map_err(Bad::Model)?, "ood.model")
        } else if let Some(inl) = &o.inline {
            if inl.mean.len() != N {
                return Err(bad(
                    "ood.inline.mean",
                    format!("has {} values, expected {N} (one per beam)", inl.mean.len()),
                ));
            }
            if inl.whitening.len() != N {
                return Err(bad("ood.inline.whitening", format!("has {} rows, expected {N}", inl.whitening.len())));
            }
            let mut w = Box::new([[0.0f32; N]; N]);
            for (i, row) in inl.whitening.iter().enumerate() {
                if row.len() != i + 1 && row.len() != N {
                    return Err(bad(
                        format!("ood.inline.whitening[{i}]"),
                        format!("has {} values, expected {} (the lower triangle) or {N}", row.len(), i + 1),
                    ));
                }
                for (j, x) in row.iter().enumerate().take(i + 1) {
                    w[i][j] = *x;
                }
            }
            let mean: [f32; N] = core::array::from_fn(|i| inl.mean[i]);
            let m = OodModel::new(mean, *w, inl.mu_m, inl.delta_m).map_err(|e| from_core(e, self, "ood.inline"))?;
            (m, "ood.inline")
        } else {
            let iso = o.isotropic.unwrap_or(IsotropicOod { mean: 0.8, std: 0.25 });
            let m = OodModel::isotropic(iso.mean, iso.std).map_err(|e| from_core(e, self, "ood.isotropic"))?;
            (m, "ood.isotropic")
        };
        let model = match o.range_tolerance {
            Some(t) => model.with_range_tolerance(t).map_err(|e| from_core(e, self, key))?,
            None => model,
        };
        Ok((model, key))
    }

    fn build<const N: usize>(&self, base: &Path) -> Result<(RailConfig<N, ARMS>, StandardShields), Bad> {
        if self.version != CONFIG_VERSION {
            return Err(bad("version", format!("is {}, this build reads version {CONFIG_VERSION}", self.version)));
        }
        if self.beams != N {
            return Err(bad("beams", format!("is {}, this controller is built for {N} beams", self.beams)));
        }
        let b = &self.bandit;
        if b.arms.len() != ARMS {
            return Err(bad("bandit.arms", format!("has {} arms, expected {ARMS}", b.arms.len())));
        }
        for (k, a) in b.arms.iter().enumerate() {
            if usize::from(a.shield.0) >= SHIELD_NAMES.len() {
                return Err(bad(format!("bandit.arms[{k}].shield"), "must be a shield index 0..=2 or name"));
            }
            if !(a.gain >= 0.0 && a.gain <= 1.0) {
                return Err(bad(format!("bandit.arms[{k}].gain"), "must be in [0, 1]"));
            }
            if !a.theta0().iter().all(|t| t.is_finite() && t.abs() <= b.theta_max) {
                return Err(bad(
                    format!("bandit.arms[{k}].theta0"),
                    format!("must be finite with every |entry| <= bandit.theta_max = {}", b.theta_max),
                ));
            }
        }
        let (ood, ood_key) = self.ood_model::<N>(base)?;
        let arms: [Arm; ARMS] = core::array::from_fn(|k| Arm { shield: b.arms[k].shield.0, gain: b.arms[k].gain });
        let theta0: [[f32; 3]; ARMS] = core::array::from_fn(|k| b.arms[k].theta0());
        let s = &self.shields;
        let shields = StandardShields {
            steering_guard: SteeringGuard {
                wheelbase: s.steering_guard.wheelbase,
                max_steer: s.steering_guard.max_steer,
            },
            brake_bias: rail_core::BrakeBias,
            speed_cap: SpeedCap { v_high: s.speed_cap.v_high, v_low: s.speed_cap.v_low, k_p: s.speed_cap.k_p },
        };
        let c = &self.curvature;
        let t = &self.ttc;
        let cfg = RailConfig {
            weights: [self.weights.curvature, self.weights.ttc, self.weights.ood],
            authority: AuthorityMap { tau: self.authority.tau, full: self.authority.full },
            ema_beta: self.ema_beta,
            alpha_rate: self.alpha_rate,
            curvature: CurvatureCue {
                kappa_max: c.kappa_max,
                gain: c.gain,
                v_floor: c.v_floor,
                speed_max: c.speed_max,
                kappa_plan_max: c.kappa_plan_max,
                yaw_rate_max: c.yaw_rate_max,
            },
            ttc: TtcCue { tau: t.tau, eps: t.eps, gap_max: t.gap_max, closing_speed_max: t.closing_speed_max },
            ood,
            bandit: BanditConfig {
                arms,
                theta0,
                learning_rate: b.learning_rate,
                baseline: b.baseline,
                theta_max: b.theta_max,
                temperature: b.temperature,
                temperature_min: b.temperature_min,
                temperature_decay: b.temperature_decay,
                effort_penalty: b.effort_penalty,
                horizon: b.horizon,
                seed: b.seed,
            },
        };
        shields.validate().map_err(|e| from_core(e, self, ood_key))?;
        cfg.validate(3, RING).map_err(|e| from_core(e, self, ood_key))?;
        Ok((cfg, shields))
    }
}

/// 1-based line and column of byte offset `pos` in `text`.
fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = &text[..pos];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Best-effort line of dotted `key` (`bandit.arms[3].gain`) in a TOML text: the line
/// that sets it, else the header of the closest enclosing table.
fn locate(text: &str, key: &str) -> Option<usize> {
    let key = key.split(' ').next().unwrap_or(key);
    let mut table = String::new();
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    let mut best: Option<(usize, usize)> = None; // (prefix length, line)
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if let Some(h) = line.strip_prefix("[[").and_then(|l| l.strip_suffix("]]")) {
            let h = h.trim().to_string();
            let i = counts.entry(h.clone()).or_insert(0);
            table = format!("{h}[{i}]");
            *i += 1;
        } else if let Some(h) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = h.trim().to_string();
        } else if let Some((k, _)) = line.split_once('=') {
            let k = k.trim();
            let full = if table.is_empty() { k.to_string() } else { format!("{table}.{k}") };
            if full == key {
                return Some(n + 1);
            }
            if key.starts_with(&format!("{full}.")) || key.starts_with(&format!("{full}[")) {
                best = Some((full.len(), n + 1));
            }
            continue;
        } else {
            continue;
        }
        if (key == table || key.starts_with(&format!("{table}.")) || key.starts_with(&format!("{table}[")))
            && best.is_none_or(|(l, _)| table.len() >= l)
        {
            best = Some((table.len(), n + 1));
        }
    }
    best.map(|(_, l)| l)
}

/// Parse and validate a configuration from `text`. `path` is used in messages and its
/// directory to resolve a relative `ood.model`.
pub fn parse<const N: usize>(text: &str, path: &Path) -> Result<LoadedConfig<N>, ConfigFileError> {
    let parse_err = |key: String, span: Option<std::ops::Range<usize>>, reason: String| {
        let (line, column) = match span {
            Some(s) => {
                let (l, c) = line_col(text, s.start);
                (Some(l), Some(c))
            }
            None => (locate(text, &key), None),
        };
        ConfigFileError::Parse { path: path.to_owned(), key, line, column, reason }
    };
    // TOML has no integrity check and a cut value often still parses (`100.0` -> `10`),
    // so a file whose last line lacks its newline is treated as truncated.
    if !text.is_empty() && !text.ends_with('\n') {
        let line = text.lines().count();
        return Err(ConfigFileError::Parse {
            path: path.to_owned(),
            key: String::new(),
            line: Some(line),
            column: text.lines().last().map(|l| l.chars().count() + 1),
            reason: "the file does not end with a newline, so it may be truncated (end the last line with a newline if it is complete)".into(),
        });
    }
    let de =
        toml::Deserializer::parse(text).map_err(|e| parse_err(String::new(), e.span(), e.message().to_string()))?;
    let file: ConfigFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { String::new() } else { key };
        let inner = e.into_inner();
        parse_err(key, inner.span(), inner.message().to_string())
    })?;
    file.resolve_with(path, Some(text))
}

impl ConfigFile {
    /// Validate this file's values and build the controller configuration; `path` is
    /// used in messages and its directory to resolve a relative `ood.model`.
    pub fn resolve<const N: usize>(&self, path: &Path) -> Result<LoadedConfig<N>, ConfigFileError> {
        self.clone().resolve_with(path, None)
    }

    fn resolve_with<const N: usize>(self, path: &Path, text: Option<&str>) -> Result<LoadedConfig<N>, ConfigFileError> {
        let base = path.parent().unwrap_or(Path::new(""));
        let line = |key: &str| text.and_then(|t| locate(t, key));
        match self.build::<N>(base) {
            Ok((config, shields)) => Ok(LoadedConfig { config, shields, file: self, path: path.to_owned() }),
            Err(Bad::Key(key, reason)) => {
                Err(ConfigFileError::Invalid { path: path.to_owned(), line: line(&key), key, reason })
            }
            Err(Bad::Model(source)) => {
                Err(ConfigFileError::Model { path: path.to_owned(), line: line("ood.model"), source })
            }
        }
    }
}

/// Load a configuration for a controller with `N` beams.
pub fn load_beams<const N: usize>(path: impl AsRef<Path>) -> Result<LoadedConfig<N>, ConfigFileError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigFileError::Io { path: path.to_owned(), source })?;
    parse::<N>(&text, path)
}

/// Load a configuration for the standard 72-beam controller.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("rail.toml");
/// std::fs::write(&path, "[authority]\ntau = 0.25\n\n[bandit]\nhorizon = 30\n").unwrap();
/// let loaded = rail_std::config::load(&path).unwrap();
/// assert_eq!(loaded.config.authority.tau, 0.25);
/// assert_eq!(loaded.config.bandit.horizon, 30);
/// let mut rail = loaded.rail().unwrap();
///
/// std::fs::write(&path, "[bandit]\nhorizon = 300\n").unwrap();
/// let err = rail_std::config::load(&path).unwrap_err();
/// assert_eq!(err.key(), Some("bandit.horizon"));
/// assert!(err.to_string().ends_with("rail.toml:2: `bandit.horizon` must be in 1..=64 (the pending-decision ring)"));
/// ```
pub fn load(path: impl AsRef<Path>) -> Result<LoadedConfig<72>, ConfigFileError> {
    load_beams::<72>(path)
}

/// Write `file` to `path` as TOML, atomically (an existing file is replaced whole or
/// not at all).
pub fn save(path: impl AsRef<Path>, file: &ConfigFile) -> Result<(), ConfigFileError> {
    let path = path.as_ref();
    let text = file.to_toml().map_err(|reason| ConfigFileError::Serialize { path: path.to_owned(), reason })?;
    write_atomic(path, text.as_bytes()).map_err(|e| ConfigFileError::Io { path: path.to_owned(), source: e.into_io() })
}
