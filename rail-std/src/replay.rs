//! Recorded input streams and bit-exact replay.
//!
//! A recording is everything needed to re-run a drive through rail-core: the
//! configuration (with the OOD model written out in full, so the recording stands
//! alone), and per tick the [`StepInput`], the takeover flag passed to `feedback`, and
//! what the controller produced (its [`AuditRecord`] and the feedback report).
//! [`Recording::replay`] runs the inputs through a fresh controller and compares every
//! output bit for bit (NaNs compare equal as a class, `0.0` and `-0.0` differ); the
//! first difference is reported with its tick and field.
//!
//! File format (JSON lines, `.rrec.jsonl` by convention): line 1 is the header
//! `{"format":"rail-recording","version":1,"config":{..ConfigFile..}}`, then one line
//! per tick `{"input":{"kappa_plan":..,"yaw_rate":..,"speed":..,"threat":{"gap":..,
//! "closing_speed":..}|null,"ranges":[..N..],"action":{..},"human":{..}|null},
//! "takeover":false,"feedback":[successes,failures],"audit":{..as in the audit log..}}`.
//! Inputs may be non-finite (that is what fault handling is tested with) and are
//! written like the audit log's floats. A torn last line is reported, not fatal.

use crate::audit::{for_each_line, JsonRecord, LogError, TruncatedTail};
use crate::config::{ConfigFile, ConfigFileError, LoadedConfig, OodSection, ARMS, RING};
use crate::float::{format_f32, same_bits, F32};
use rail_core::{Action, AuditRecord, CueInputs, FeedbackReport, Rail, StandardShields, StepInput, StepOutput, Threat};
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Format tag of the header line.
pub const FORMAT: &str = "rail-recording";
/// Version of the recording format.
pub const VERSION: u32 = 1;

/// One recorded tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedTick<const N: usize = 72> {
    /// What `step` was given.
    pub input: StepInput<N>,
    /// What `feedback` was given.
    pub takeover: bool,
    /// What `step` produced.
    pub audit: AuditRecord<ARMS>,
    /// What `feedback` produced.
    pub feedback: FeedbackReport,
}

/// A recording read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording<const N: usize = 72> {
    /// The configuration (OOD model inline).
    pub config: ConfigFile<N>,
    /// The ticks, in order.
    pub ticks: Vec<RecordedTick<N>>,
    /// A torn final line, if the recorder was interrupted mid-write.
    pub truncated_tail: Option<TruncatedTail>,
}

/// The first output that differs between a recording and its replay.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mismatch {
    /// Position of the tick in the recording (0-based).
    pub index: usize,
    /// The recorded tick counter.
    pub tick: u32,
    /// The field, e.g. `executed.steer` or `scores[4]`.
    pub field: String,
    /// Recorded value.
    pub recorded: String,
    /// Replayed value.
    pub replayed: String,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {} (record {}): `{}` recorded {} but replayed {}",
            self.tick, self.index, self.field, self.recorded, self.replayed
        )
    }
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReplayReport {
    /// Ticks replayed (up to and including a mismatch).
    pub ticks: usize,
    /// The first difference, `None` if the replay is bit-exact.
    pub mismatch: Option<Mismatch>,
}

impl ReplayReport {
    /// Every output matched.
    pub fn is_exact(&self) -> bool {
        self.mismatch.is_none()
    }
}

/// The first field where two audit records differ (bitwise, NaN as a class).
pub fn first_difference<const K: usize>(
    recorded: &AuditRecord<K>,
    replayed: &AuditRecord<K>,
) -> Option<(String, String, String)> {
    let f = |name: &str, a: f32, b: f32| (!same_bits(a, b)).then(|| (name.to_string(), format_f32(a), format_f32(b)));
    if recorded.tick != replayed.tick {
        return Some(("tick".into(), recorded.tick.to_string(), replayed.tick.to_string()));
    }
    for (i, name) in ["cues[0]", "cues[1]", "cues[2]"].iter().enumerate() {
        if let Some(d) = f(name, recorded.cues[i], replayed.cues[i]) {
            return Some(d);
        }
    }
    let scalars = [("irs", recorded.irs, replayed.irs), ("irs_ema", recorded.irs_ema, replayed.irs_ema)];
    for (n, a, b) in scalars {
        if let Some(d) = f(n, a, b) {
            return Some(d);
        }
    }
    if recorded.dominant != replayed.dominant {
        return Some(("dominant".into(), recorded.dominant.name().into(), replayed.dominant.name().into()));
    }
    if let Some(d) = f("alpha", recorded.alpha, replayed.alpha) {
        return Some(d);
    }
    if recorded.arm != replayed.arm {
        return Some(("arm".into(), format!("{:?}", recorded.arm), format!("{:?}", replayed.arm)));
    }
    if let Some(d) = f("arm_probability", recorded.arm_probability, replayed.arm_probability) {
        return Some(d);
    }
    for k in 0..K {
        if let Some(d) = f(&format!("scores[{k}]"), recorded.scores[k], replayed.scores[k]) {
            return Some(d);
        }
    }
    let actions = [
        ("action", recorded.action, replayed.action),
        ("shield_action", recorded.shield_action, replayed.shield_action),
        ("executed", recorded.executed, replayed.executed),
    ];
    for (n, a, b) in actions {
        if let Some(d) =
            f(&format!("{n}.steer"), a.steer, b.steer).or_else(|| f(&format!("{n}.accel"), a.accel, b.accel))
        {
            return Some(d);
        }
    }
    if recorded.flags != replayed.flags {
        return Some(("flags".into(), recorded.flags.bits().to_string(), replayed.flags.bits().to_string()));
    }
    None
}

impl<const N: usize> Recording<N> {
    /// Run the recorded inputs through a fresh controller built from the recorded
    /// configuration and compare every output.
    pub fn replay(&self) -> Result<ReplayReport, ConfigFileError> {
        let loaded = self.config.resolve(Path::new("<recording>"))?;
        let mut rail: Rail<N, ARMS, StandardShields, RING> = loaded.rail().map_err(|e| ConfigFileError::Invalid {
            path: PathBuf::from("<recording>"),
            key: e.key().to_string(),
            line: None,
            reason: e.to_string(),
        })?;
        for (index, t) in self.ticks.iter().enumerate() {
            let out = rail.step(&t.input);
            let fb = rail.feedback(t.takeover);
            let diff = first_difference(&t.audit, &out.audit).or_else(|| {
                (fb != t.feedback).then(|| {
                    (
                        "feedback".to_string(),
                        format!("{}/{}", t.feedback.successes, t.feedback.failures),
                        format!("{}/{}", fb.successes, fb.failures),
                    )
                })
            });
            if let Some((field, recorded, replayed)) = diff {
                let mismatch = Mismatch { index, tick: t.audit.tick, field, recorded, replayed };
                return Ok(ReplayReport { ticks: index + 1, mismatch: Some(mismatch) });
            }
        }
        Ok(ReplayReport { ticks: self.ticks.len(), mismatch: None })
    }
}

// ---------------------------------------------------------------------------------------
// JSON mirror

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header<const N: usize> {
    format: String,
    version: u32,
    config: ConfigFile<N>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonThreat {
    gap: F32,
    closing_speed: F32,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonAction {
    steer: F32,
    accel: F32,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonInput {
    kappa_plan: F32,
    yaw_rate: F32,
    speed: F32,
    threat: Option<JsonThreat>,
    ranges: Vec<F32>,
    action: JsonAction,
    human: Option<JsonAction>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonTick {
    input: JsonInput,
    takeover: bool,
    feedback: [u16; 2],
    audit: JsonRecord,
}

fn ja(a: Action) -> JsonAction {
    JsonAction { steer: F32(a.steer), accel: F32(a.accel) }
}

fn tick_line<const N: usize>(t: &RecordedTick<N>) -> String {
    let c = &t.input.cues;
    let j = JsonTick {
        input: JsonInput {
            kappa_plan: F32(c.kappa_plan),
            yaw_rate: F32(c.yaw_rate),
            speed: F32(c.speed),
            threat: c.threat.map(|t| JsonThreat { gap: F32(t.gap), closing_speed: F32(t.closing_speed) }),
            ranges: c.ranges.iter().copied().map(F32).collect(),
            action: ja(t.input.action),
            human: t.input.human.map(ja),
        },
        takeover: t.takeover,
        feedback: [t.feedback.successes, t.feedback.failures],
        audit: JsonRecord::from(&t.audit),
    };
    serde_json::to_string(&j).unwrap_or_default()
}

fn parse_tick<const N: usize>(line: &str) -> Result<RecordedTick<N>, String> {
    let j: JsonTick = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let i = j.input;
    if i.ranges.len() != N {
        return Err(format!("`input.ranges` has {} beams, expected {N}", i.ranges.len()));
    }
    let act = |a: JsonAction| Action::new(a.steer.0, a.accel.0);
    Ok(RecordedTick {
        input: StepInput {
            cues: CueInputs {
                kappa_plan: i.kappa_plan.0,
                yaw_rate: i.yaw_rate.0,
                speed: i.speed.0,
                threat: i.threat.map(|t| Threat { gap: t.gap.0, closing_speed: t.closing_speed.0 }),
                ranges: core::array::from_fn(|k| i.ranges[k].0),
            },
            action: act(i.action),
            human: i.human.map(act),
        },
        takeover: j.takeover,
        feedback: FeedbackReport { successes: j.feedback[0], failures: j.feedback[1] },
        audit: j.audit.into_record()?,
    })
}

/// Writes a recording tick by tick, one flushed line each.
#[derive(Debug)]
pub struct RecordingWriter<W: Write, const N: usize = 72> {
    out: W,
    path: PathBuf,
}

impl<W: Write, const N: usize> RecordingWriter<W, N> {
    /// Start a recording over `out` with `config` (its OOD model should be inline, or
    /// the recording depends on the model file).
    pub fn new(mut out: W, config: &ConfigFile<N>) -> Result<Self, LogError> {
        let h = Header { format: FORMAT.into(), version: VERSION, config: config.clone() };
        let mut line = serde_json::to_string(&h).unwrap_or_default().into_bytes();
        line.push(b'\n');
        let path = PathBuf::from("<stream>");
        out.write_all(&line).and_then(|_| out.flush()).map_err(|source| LogError::Io { path: path.clone(), source })?;
        Ok(Self { out, path })
    }

    /// Append one tick.
    pub fn write_tick(&mut self, t: &RecordedTick<N>) -> Result<(), LogError> {
        let mut line = tick_line(t).into_bytes();
        line.push(b'\n');
        self.out
            .write_all(&line)
            .and_then(|_| self.out.flush())
            .map_err(|source| LogError::Io { path: self.path.clone(), source })
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<const N: usize> RecordingWriter<File, N> {
    /// Create a new recording file (never overwrites one).
    pub fn create(path: impl AsRef<Path>, config: &ConfigFile<N>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let f = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|source| LogError::Io { path: path.to_owned(), source })?;
        let mut w = Self::new(f, config).map_err(|e| match e {
            LogError::Io { source, .. } => LogError::Io { path: path.to_owned(), source },
            other => other,
        })?;
        w.path = path.to_owned();
        Ok(w)
    }
}

/// A controller that records everything it is given and produces.
///
/// ```
/// use rail_core::{Action, CueInputs, StepInput};
/// use rail_std::config::ConfigFile;
/// use rail_std::replay::{read_recording, Recorder};
///
/// let loaded = ConfigFile::<72>::default().resolve("rail.toml".as_ref()).unwrap();
/// let mut rec = Recorder::new(Vec::new(), &loaded).unwrap();
/// for t in 0..50 {
///     let input = StepInput { cues: CueInputs::clear(8.0), action: Action::new(0.0, 0.2), human: None };
///     rec.step(&input);
///     rec.feedback(t == 30).unwrap();
/// }
/// let bytes = rec.into_inner();
/// let recording = read_recording::<_, 72>(&bytes[..]).unwrap();
/// assert!(recording.replay().unwrap().is_exact());
/// ```
#[derive(Debug)]
pub struct Recorder<W: Write, const N: usize = 72> {
    rail: Rail<N, ARMS, StandardShields, RING>,
    writer: RecordingWriter<W, N>,
    last: Option<(StepInput<N>, AuditRecord<ARMS>)>,
}

impl<W: Write, const N: usize> Recorder<W, N> {
    /// A fresh controller from `loaded`, recording to `out`.
    pub fn new(out: W, loaded: &LoadedConfig<N>) -> Result<Self, LogError> {
        let mut file = loaded.file.clone();
        file.ood = OodSection::inline(&loaded.config.ood);
        let rail = loaded.rail().map_err(|source| LogError::Config { path: loaded.path.clone(), source })?;
        Ok(Self { rail, writer: RecordingWriter::new(out, &file)?, last: None })
    }

    /// [`Rail::step`], remembering the input and output until [`Recorder::feedback`].
    pub fn step(&mut self, input: &StepInput<N>) -> StepOutput<ARMS> {
        let out = self.rail.step(input);
        self.last = Some((*input, out.audit));
        out
    }

    /// [`Rail::feedback`], then write the tick.
    pub fn feedback(&mut self, takeover: bool) -> Result<FeedbackReport, LogError> {
        let feedback = self.rail.feedback(takeover);
        if let Some((input, audit)) = self.last.take() {
            self.writer.write_tick(&RecordedTick { input, takeover, audit, feedback })?;
        }
        Ok(feedback)
    }

    /// The controller.
    pub fn rail(&self) -> &Rail<N, ARMS, StandardShields, RING> {
        &self.rail
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.writer.into_inner()
    }
}

/// Record `ticks` (input, takeover) through a fresh controller from `loaded`.
pub fn record<const N: usize>(
    loaded: &LoadedConfig<N>,
    ticks: &[(StepInput<N>, bool)],
) -> Result<Recording<N>, ConfigFileError> {
    let mut rail = loaded.rail().map_err(|e| ConfigFileError::Invalid {
        path: loaded.path.clone(),
        key: e.key().to_string(),
        line: None,
        reason: e.to_string(),
    })?;
    let mut config = loaded.file.clone();
    config.ood = OodSection::inline(&loaded.config.ood);
    let ticks = ticks
        .iter()
        .map(|(input, takeover)| {
            let audit = rail.step(input).audit;
            let feedback = rail.feedback(*takeover);
            RecordedTick { input: *input, takeover: *takeover, audit, feedback }
        })
        .collect();
    Ok(Recording { config, ticks, truncated_tail: None })
}

impl<const N: usize> Recording<N> {
    /// Write the recording to `out`.
    pub fn write_to<W: Write>(&self, out: W) -> Result<W, LogError> {
        let mut w = RecordingWriter::<W, N>::new(out, &self.config)?;
        for t in &self.ticks {
            w.write_tick(t)?;
        }
        Ok(w.into_inner())
    }
}

/// Read a recording.
pub fn read_recording<R: Read, const N: usize>(input: R) -> Result<Recording<N>, LogError> {
    read_inner(input, Path::new("<stream>"))
}

/// Read the recording at `path`.
pub fn read_recording_file<const N: usize>(path: impl AsRef<Path>) -> Result<Recording<N>, LogError> {
    let path = path.as_ref();
    let f = File::open(path).map_err(|source| LogError::Io { path: path.to_owned(), source })?;
    read_inner(f, path)
}

fn read_inner<R: Read, const N: usize>(input: R, path: &Path) -> Result<Recording<N>, LogError> {
    let mut config = None;
    let mut ticks = Vec::new();
    let mut tail = None;
    for_each_line(input, path, |line, offset, body, complete| {
        let text = std::str::from_utf8(body).map_err(|e| e.to_string());
        let malformed = |reason: String, n: usize| LogError::Malformed {
            path: path.to_owned(),
            line,
            offset,
            reason,
            records_before: n,
        };
        if line == 1 {
            let h: Header<N> = text
                .and_then(|t| serde_json::from_str(t).map_err(|e| e.to_string()))
                .map_err(|r| malformed(format!("recording header: {r}"), 0))?;
            if h.format != FORMAT || h.version != VERSION {
                return Err(malformed(
                    format!("header says `{}` version {}, expected `{FORMAT}` version {VERSION}", h.format, h.version),
                    0,
                ));
            }
            config = Some(h.config);
            return Ok(());
        }
        if body.iter().all(u8::is_ascii_whitespace) {
            return Ok(());
        }
        match text.and_then(parse_tick::<N>) {
            Ok(t) => ticks.push(t),
            Err(reason) if !complete => {
                tail = Some(TruncatedTail { line, offset, bytes: body.len() as u64, reason });
            }
            Err(reason) => return Err(malformed(reason, ticks.len())),
        }
        Ok(())
    })?;
    let config = config.ok_or_else(|| LogError::Malformed {
        path: path.to_owned(),
        line: 1,
        offset: 0,
        reason: "empty recording: no header line".into(),
        records_before: 0,
    })?;
    Ok(Recording { config, ticks, truncated_tail: tail })
}
