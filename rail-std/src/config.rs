//! TOML configuration files for the whole controller.
//!
//! A file is rail-core's own serde form of [`RailConfig`] (every key the struct's field,
//! see rail-core's docs for what each means and allows) plus four keys of the file: its
//! format `version`, the `beams` the OOD model is for, where the OOD model comes from
//! (`[ood]`) and the standard shields' parameters (`[shields]`). Every key is optional:
//! a missing key takes rail-core's default, so the empty file is the paper's
//! configuration. Unknown keys are errors, so a typo (`horizn = 30`) cannot silently
//! leave a default in place.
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
//! [authority]            # tau, full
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
//! theta0 = [[2.0, 0.0, 0.0], ...]   # the prior, one [curvature, ttc, ood] row per arm
//! [[bandit.arms]]        # exactly 9 arms, each a shield (name or index) and a gain
//! shield = "steering_guard"
//! gain = 0.35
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
//! when it can be found, and the reason; rail-core's validation errors say what the
//! value must be in rail-core's words ([`rail_core::ConfigField::allowed`]).

use crate::fsutil::write_atomic;
use crate::model_file::{self, ModelFileError};
use rail_core::{ConfigError, ConfigField, OodModel, Rail, RailConfig, StandardShields};
use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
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

/// The whole file: rail-core's [`RailConfig`] as itself, and the file's own keys.
/// `ConfigFile::default()` is rail-core's default configuration.
///
/// `rail.ood` is not part of the file (rail-core keeps the model out of its serde form):
/// the model is what [`ConfigFile::ood`] names, loaded by [`ConfigFile::resolve`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConfigFile<const N: usize = 72> {
    /// File format version, [`CONFIG_VERSION`].
    pub version: u32,
    /// LiDAR beams `N`.
    pub beams: usize,
    /// Everything but the OOD model, keys at the top level of the file.
    #[serde(flatten)]
    pub rail: RailConfig<N, ARMS>,
    /// `[ood]`: where the OOD model comes from.
    pub ood: OodSection,
    /// `[shields]`: the standard shields' parameters.
    pub shields: StandardShields,
}

impl Default for ConfigFile<72> {
    fn default() -> Self {
        Self::defaults()
    }
}

impl<const N: usize> ConfigFile<N> {
    /// rail-core's default configuration for `N` beams (`default()` is the 72-beam one).
    pub fn defaults() -> Self {
        Self {
            version: CONFIG_VERSION,
            beams: N,
            rail: RailConfig::default(),
            ood: OodSection::rail_default(),
            shields: StandardShields::default(),
        }
    }
}

/// The file's own keys, taken out of the top-level table while the rest goes to
/// rail-core's `RailConfig` deserialiser as it is.
#[derive(Default)]
struct FileKeys {
    version: Option<u32>,
    beams: Option<usize>,
    ood: Option<OodSection>,
    shields: Option<StandardShields>,
}

impl<'de, const N: usize> Deserialize<'de> for ConfigFile<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = ConfigFile<N>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a RAIL configuration table")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<ConfigFile<N>, A::Error> {
                let mut keys = FileKeys::default();
                let rail = RailConfig::<N, ARMS>::deserialize(Rest { map, keys: &mut keys })?;
                let d = ConfigFile::<N>::defaults();
                Ok(ConfigFile {
                    version: keys.version.unwrap_or(d.version),
                    beams: keys.beams.unwrap_or(d.beams),
                    rail,
                    ood: keys.ood.unwrap_or(d.ood),
                    shields: keys.shields.unwrap_or(d.shields),
                })
            }
        }
        d.deserialize_map(V::<N>)
    }
}

/// The top-level table without the file's own keys, as a deserialiser of its own.
struct Rest<'k, A> {
    map: A,
    keys: &'k mut FileKeys,
}

impl<'de, A: MapAccess<'de>> Deserializer<'de> for Rest<'_, A> {
    type Error = A::Error;
    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, A::Error> {
        v.visit_map(self)
    }
    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf option unit
        unit_struct newtype_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

impl<'de, A: MapAccess<'de>> MapAccess<'de> for Rest<'_, A> {
    type Error = A::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
        while let Some(key) = self.map.next_key::<String>()? {
            match key.as_str() {
                "version" => self.keys.version = Some(self.map.next_value()?),
                "beams" => self.keys.beams = Some(self.map.next_value()?),
                "ood" => self.keys.ood = Some(self.map.next_value()?),
                "shields" => self.keys.shields = Some(self.map.next_value()?),
                _ => {
                    return seed.deserialize(key.into_deserializer()).map(Some).map_err(|e: A::Error| {
                        de::Error::custom(format!("{e}, or one of the file's `version`, `beams`, `ood`, `shields`"))
                    })
                }
            }
        }
        Ok(None)
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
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
    pub file: ConfigFile<N>,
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

/// rail-core's error, with the file's key (`bandit.arms[4].gain`; the OOD model's parts
/// under the table the model came from, `ood.isotropic.std`) and rail-core's own words
/// for what the value must be, plus what the file's values make of it where that helps.
fn from_core<const N: usize>(e: ConfigError, file: &ConfigFile<N>, ood_key: &str) -> Bad {
    let w = &file.rail.weights;
    let context = match e.config_field() {
        Some(ConfigField::Weights) => format!(" (they sum to {})", w[0] + w[1] + w[2]),
        Some(ConfigField::AuthorityFull) => {
            format!(" ({} for these weights)", rail_core::irs::max_reachable(w))
        }
        Some(ConfigField::BanditHorizon) => format!(" (D = {RING})"),
        _ => String::new(),
    };
    let key = e.key().to_string();
    let key = match key.strip_prefix("ood.") {
        Some(rest) if e.config_field() != Some(ConfigField::OodRangeTolerance) => format!("{ood_key}.{rest}"),
        _ => key,
    };
    Bad::Key(key, format!("must be {}{context}", e.allowed))
}

impl<const N: usize> ConfigFile<N> {
    /// The file of a configuration; `ood` says how to write its OOD model (a model
    /// cannot be recovered from a `RailConfig` as a path).
    pub fn from_config(c: &RailConfig<N, ARMS>, shields: &StandardShields, ood: OodSection) -> Self {
        Self { version: CONFIG_VERSION, beams: N, rail: c.clone(), ood, shields: *shields }
    }

    /// The file as TOML text.
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string(self).map_err(|e| e.to_string())
    }

    fn ood_model(&self, base: &Path) -> Result<(OodModel<N>, &'static str), Bad> {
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

    fn build(&self, base: &Path) -> Result<(RailConfig<N, ARMS>, StandardShields), Bad> {
        if self.version != CONFIG_VERSION {
            return Err(bad("version", format!("is {}, this build reads version {CONFIG_VERSION}", self.version)));
        }
        if self.beams != N {
            return Err(bad("beams", format!("is {}, this controller is built for {N} beams", self.beams)));
        }
        let (ood, ood_key) = self.ood_model(base)?;
        let cfg = RailConfig { ood, ..self.rail.clone() };
        self.shields.validate().map_err(|e| from_core(e, self, ood_key))?;
        cfg.validate(StandardShields::NAMES.len(), RING).map_err(|e| from_core(e, self, ood_key))?;
        Ok((cfg, self.shields))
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
    let file: ConfigFile<N> = serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { String::new() } else { key };
        let inner = e.into_inner();
        parse_err(key, inner.span(), inner.message().to_string())
    })?;
    file.resolve_with(path, Some(text))
}

impl<const N: usize> ConfigFile<N> {
    /// Validate this file's values and build the controller configuration; `path` is
    /// used in messages and its directory to resolve a relative `ood.model`.
    pub fn resolve(&self, path: &Path) -> Result<LoadedConfig<N>, ConfigFileError> {
        self.clone().resolve_with(path, None)
    }

    fn resolve_with(self, path: &Path, text: Option<&str>) -> Result<LoadedConfig<N>, ConfigFileError> {
        let base = path.parent().unwrap_or(Path::new(""));
        let line = |key: &str| text.and_then(|t| locate(t, key));
        match self.build(base) {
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
/// assert!(err.to_string().ends_with("rail.toml:2: `bandit.horizon` must be in 1..=D, D the capacity of the pending-decision ring (D = 64)"));
/// ```
pub fn load(path: impl AsRef<Path>) -> Result<LoadedConfig<72>, ConfigFileError> {
    load_beams::<72>(path)
}

/// Write `file` to `path` as TOML, atomically (an existing file is replaced whole or
/// not at all).
pub fn save<const N: usize>(path: impl AsRef<Path>, file: &ConfigFile<N>) -> Result<(), ConfigFileError> {
    let path = path.as_ref();
    let text = file.to_toml().map_err(|reason| ConfigFileError::Serialize { path: path.to_owned(), reason })?;
    write_atomic(path, text.as_bytes()).map_err(|e| ConfigFileError::Io { path: path.to_owned(), source: e.into_io() })
}
