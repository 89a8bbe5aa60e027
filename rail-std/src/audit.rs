//! Audit logs: [`AuditRecord`]s as JSON lines or CSV, written line by line and read back
//! bit for bit.
//!
//! **JSON lines** (`.jsonl`): one object per line,
//! `{"tick":1,"cues":[c,t,o],"irs":..,"irs_ema":..,"dominant":"ttc","alpha":..,"arm":4,
//! "arm_probability":..,"scores":[..K..],"action":{"steer":..,"accel":..},
//! "shield_action":{..},"executed":{..},"flags":96,"flag_names":["above_threshold",
//! "shield_active"]}`; `arm` is `null` when no shield acted (and `arm_probability` 0),
//! `flag_names` is informative (ignored on reading, `flags` is the truth).
//!
//! **CSV** (`.csv`): a header line, then one row per tick with the columns
//! `tick, cue_curvature, cue_ttc, cue_ood, irs, irs_ema, dominant, alpha, arm,
//! arm_probability, score_0 .. score_{K-1}, action_steer, action_accel, shield_steer,
//! shield_accel, executed_steer, executed_accel, flags, flag_names` (`arm` empty when
//! none, `flag_names` joined by `|`).
//!
//! Floats are written in their shortest round-trip form; the raw policy action may be
//! non-finite and is written `"NaN"`/`"inf"`/`"-inf"` (strings in JSON, bare words in
//! CSV); see [`crate::float`].
//!
//! Durability: the writer hands each record to the OS as one complete line and flushes
//! it, so a crash loses at most the line being written. A reader that meets a final line
//! without its newline that does not parse returns every complete record plus a
//! [`TruncatedTail`] saying where the torn line starts; a malformed line anywhere else
//! is an error naming its line and byte offset (or, with [`ReadMode::SkipMalformed`], is
//! reported and skipped). [`AuditWriter::append`] refuses to extend a file with a torn
//! tail (the new records would be glued to it); [`repair_torn_tail`] cuts it off.

use crate::float::{format_f32, parse_f32, F32};
use rail_core::{Action, AuditRecord, Cue, Flags};
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Log encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogFormat {
    /// One JSON object per line.
    JsonLines,
    /// Comma-separated values with a header.
    Csv,
}

impl LogFormat {
    /// From a file name: `.csv` is CSV, anything else JSON lines.
    pub fn from_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("csv") => LogFormat::Csv,
            _ => LogFormat::JsonLines,
        }
    }
}

/// What went wrong with a log.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// I/O failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file (`<stream>` for a reader or writer without one).
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// A complete line that is not a valid record.
    #[error("{}:{line}: byte {offset}: {reason}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// Byte offset of the line's start.
        offset: u64,
        /// Why it is not a record.
        reason: String,
        /// Records read before it.
        records_before: usize,
    },
    /// The CSV header is not the one for this record type.
    #[error("{}:1: CSV header does not match: expected `{expected}`, found `{found}`", path.display())]
    Header {
        /// The file.
        path: PathBuf,
        /// Header for `K` arms.
        expected: String,
        /// Header found.
        found: String,
    },
    /// A recorder's configuration was rejected by rail-core.
    #[error("{}: {source}", path.display())]
    Config {
        /// The configuration file it came from.
        path: PathBuf,
        /// rail-core's error.
        source: rail_core::ConfigError,
    },
    /// The file ends in an incomplete line; appending would corrupt the next record.
    #[error("{}: byte {offset}: the last line is incomplete (a torn write); cut it with `repair_torn_tail` before appending", path.display())]
    TornTail {
        /// The file.
        path: PathBuf,
        /// Where the incomplete line starts.
        offset: u64,
    },
}

fn stream() -> PathBuf {
    PathBuf::from("<stream>")
}

/// A final line without its newline that does not parse: a write torn by a crash.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TruncatedTail {
    /// 1-based line.
    pub line: u64,
    /// Byte offset of its start.
    pub offset: u64,
    /// Its length in bytes.
    pub bytes: u64,
    /// Why it did not parse.
    pub reason: String,
}

impl std::fmt::Display for TruncatedTail {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "line {} (byte {}, {} bytes) is truncated and was not read: {}",
            self.line, self.offset, self.bytes, self.reason
        )
    }
}

/// How strictly to read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ReadMode {
    /// Any malformed complete line is an error.
    #[default]
    Strict,
    /// Malformed lines are skipped and listed in [`LogRead::skipped`].
    SkipMalformed,
}

/// What a read produced.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRead<const K: usize = 9> {
    /// Every complete, valid record, in file order.
    pub records: Vec<AuditRecord<K>>,
    /// The torn final line, if any.
    pub truncated_tail: Option<TruncatedTail>,
    /// Malformed lines skipped in [`ReadMode::SkipMalformed`]: (line, byte offset, reason).
    pub skipped: Vec<(u64, u64, String)>,
}

// ---------------------------------------------------------------------------------------
// JSON mirror

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonAction {
    steer: F32,
    accel: F32,
}

impl From<Action> for JsonAction {
    fn from(a: Action) -> Self {
        Self { steer: F32(a.steer), accel: F32(a.accel) }
    }
}

impl From<JsonAction> for Action {
    fn from(a: JsonAction) -> Self {
        Action::new(a.steer.0, a.accel.0)
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct JsonRecord {
    tick: u32,
    cues: [F32; 3],
    irs: F32,
    irs_ema: F32,
    dominant: String,
    alpha: F32,
    arm: Option<u8>,
    arm_probability: F32,
    scores: Vec<F32>,
    action: JsonAction,
    shield_action: JsonAction,
    executed: JsonAction,
    flags: u32,
    #[serde(default)]
    flag_names: Vec<String>,
}

fn cue_from_name(s: &str) -> Result<Cue, String> {
    Cue::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| format!("unknown cue `{s}` (curvature, ttc, ood)"))
}

impl<const K: usize> From<&AuditRecord<K>> for JsonRecord {
    fn from(r: &AuditRecord<K>) -> Self {
        Self {
            tick: r.tick,
            cues: r.cues.map(F32),
            irs: F32(r.irs),
            irs_ema: F32(r.irs_ema),
            dominant: r.dominant.name().to_string(),
            alpha: F32(r.alpha),
            arm: r.arm,
            arm_probability: F32(r.arm_probability),
            scores: r.scores.iter().copied().map(F32).collect(),
            action: r.action.into(),
            shield_action: r.shield_action.into(),
            executed: r.executed.into(),
            flags: r.flags.bits(),
            flag_names: r.flags.names().map(str::to_string).collect(),
        }
    }
}

impl JsonRecord {
    pub(crate) fn into_record<const K: usize>(self) -> Result<AuditRecord<K>, String> {
        if self.scores.len() != K {
            return Err(format!("`scores` has {} values, expected {K} (one per arm)", self.scores.len()));
        }
        Ok(AuditRecord {
            tick: self.tick,
            cues: self.cues.map(|x| x.0),
            irs: self.irs.0,
            irs_ema: self.irs_ema.0,
            dominant: cue_from_name(&self.dominant)?,
            alpha: self.alpha.0,
            arm: self.arm,
            arm_probability: self.arm_probability.0,
            scores: core::array::from_fn(|k| self.scores[k].0),
            action: self.action.into(),
            shield_action: self.shield_action.into(),
            executed: self.executed.into(),
            flags: Flags::from_bits_retain(self.flags),
        })
    }
}

/// One record as a JSON line (without the newline).
pub fn to_json_line<const K: usize>(r: &AuditRecord<K>) -> String {
    // Serialising plain numbers, strings and vectors cannot fail.
    serde_json::to_string(&JsonRecord::from(r)).unwrap_or_default()
}

/// Parse one JSON line.
pub fn from_json_line<const K: usize>(line: &str) -> Result<AuditRecord<K>, String> {
    let j: JsonRecord = serde_json::from_str(line).map_err(|e| e.to_string())?;
    j.into_record()
}

// ---------------------------------------------------------------------------------------
// CSV

/// The CSV header for `K` arms.
pub fn csv_header<const K: usize>() -> Vec<String> {
    let mut h: Vec<String> = [
        "tick",
        "cue_curvature",
        "cue_ttc",
        "cue_ood",
        "irs",
        "irs_ema",
        "dominant",
        "alpha",
        "arm",
        "arm_probability",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    h.extend((0..K).map(|k| format!("score_{k}")));
    for s in ["action_steer", "action_accel", "shield_steer", "shield_accel", "executed_steer", "executed_accel"] {
        h.push(s.to_string());
    }
    h.push("flags".into());
    h.push("flag_names".into());
    h
}

fn csv_row<const K: usize>(r: &AuditRecord<K>) -> Vec<String> {
    let mut v = vec![r.tick.to_string()];
    v.extend(r.cues.iter().map(|x| format_f32(*x)));
    v.push(format_f32(r.irs));
    v.push(format_f32(r.irs_ema));
    v.push(r.dominant.name().into());
    v.push(format_f32(r.alpha));
    v.push(r.arm.map(|a| a.to_string()).unwrap_or_default());
    v.push(format_f32(r.arm_probability));
    v.extend(r.scores.iter().map(|x| format_f32(*x)));
    for a in [r.action, r.shield_action, r.executed] {
        v.push(format_f32(a.steer));
        v.push(format_f32(a.accel));
    }
    v.push(r.flags.bits().to_string());
    v.push(r.flags.names().collect::<Vec<_>>().join("|"));
    v
}

fn csv_parse<const K: usize>(f: &csv::StringRecord) -> Result<AuditRecord<K>, String> {
    let want = 10 + K + 6 + 2;
    if f.len() != want {
        return Err(format!("{} fields, expected {want}", f.len()));
    }
    let h = csv_header::<K>();
    let float = |i: usize| parse_f32(&f[i]).ok_or_else(|| format!("column `{}`: `{}` is not a number", h[i], &f[i]));
    let tick = f[0].trim().parse::<u32>().map_err(|e| format!("column `tick`: `{}`: {e}", &f[0]))?;
    let arm = match f[8].trim() {
        "" => None,
        s => Some(s.parse::<u8>().map_err(|e| format!("column `arm`: `{s}`: {e}"))?),
    };
    let mut scores = [0.0f32; K];
    for (k, s) in scores.iter_mut().enumerate() {
        *s = float(10 + k)?;
    }
    let a = 10 + K;
    let flags_i = a + 6;
    let flags = Flags::from_bits_retain(
        f[flags_i].trim().parse::<u32>().map_err(|e| format!("column `flags`: `{}`: {e}", &f[flags_i]))?,
    );
    // The names are redundant with the bits, so a row torn inside them is caught.
    let names = flags.names().collect::<Vec<_>>().join("|");
    if f[flags_i + 1] != names {
        return Err(format!(
            "column `flag_names`: `{}` does not match flags {} (`{names}`)",
            &f[flags_i + 1],
            flags.bits()
        ));
    }
    Ok(AuditRecord {
        tick,
        cues: [float(1)?, float(2)?, float(3)?],
        irs: float(4)?,
        irs_ema: float(5)?,
        dominant: cue_from_name(f[6].trim())?,
        alpha: float(7)?,
        arm,
        arm_probability: float(9)?,
        scores,
        action: Action::new(float(a)?, float(a + 1)?),
        shield_action: Action::new(float(a + 2)?, float(a + 3)?),
        executed: Action::new(float(a + 4)?, float(a + 5)?),
        flags,
    })
}

fn csv_line(fields: &[String]) -> Vec<u8> {
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    // Writing to a Vec cannot fail.
    let _ = w.write_record(fields);
    w.into_inner().unwrap_or_default()
}

fn parse_csv_fields(line: &[u8]) -> Result<csv::StringRecord, String> {
    let mut r = csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(line);
    let mut rec = csv::StringRecord::new();
    match r.read_record(&mut rec) {
        Ok(true) => Ok(rec),
        Ok(false) => Err("empty line".into()),
        Err(e) => Err(e.to_string()),
    }
}

// ---------------------------------------------------------------------------------------
// Writer

/// Writes records one complete line at a time, flushing after each.
///
/// ```
/// use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput};
/// use rail_std::audit::{read_log, AuditWriter, LogFormat, ReadMode};
///
/// let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
/// let mut w = AuditWriter::new(Vec::new(), LogFormat::JsonLines).unwrap();
/// for _ in 0..3 {
///     let out = rail.step(&StepInput { cues: CueInputs::clear(5.0), action: Action::new(0.0, 0.1), human: None });
///     rail.feedback(false);
///     w.write(&out.audit).unwrap();
/// }
/// let bytes = w.into_inner();
/// let log = read_log::<_, 9>(&bytes[..], LogFormat::JsonLines, ReadMode::Strict).unwrap();
/// assert_eq!(log.records.len(), 3);
/// assert_eq!(log.records[2].tick, 3);
/// ```
#[derive(Debug)]
pub struct AuditWriter<W: Write, const K: usize = 9> {
    out: W,
    format: LogFormat,
    path: PathBuf,
    written: u64,
}

impl<W: Write, const K: usize> AuditWriter<W, K> {
    /// A writer over `out`; a CSV log starts with its header.
    pub fn new(out: W, format: LogFormat) -> Result<Self, LogError> {
        let mut w = Self { out, format, path: stream(), written: 0 };
        if format == LogFormat::Csv {
            w.put(&csv_line(&csv_header::<K>()))?;
        }
        Ok(w)
    }

    fn put(&mut self, line: &[u8]) -> Result<(), LogError> {
        self.out
            .write_all(line)
            .and_then(|_| self.out.flush())
            .map_err(|source| LogError::Io { path: self.path.clone(), source })
    }

    /// Write one record as one line and flush it.
    pub fn write(&mut self, r: &AuditRecord<K>) -> Result<(), LogError> {
        let line = match self.format {
            LogFormat::JsonLines => {
                let mut l = to_json_line(r).into_bytes();
                l.push(b'\n');
                l
            }
            LogFormat::Csv => csv_line(&csv_row(r)),
        };
        self.put(&line)?;
        self.written += 1;
        Ok(())
    }

    /// Records written by this writer.
    pub fn records_written(&self) -> u64 {
        self.written
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}

impl<const K: usize> AuditWriter<File, K> {
    /// Create a new log at `path`; fails if the file exists, so no log is ever
    /// overwritten. The format follows the extension (see [`LogFormat::from_path`]).
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let io = |source| LogError::Io { path: path.to_owned(), source };
        let f = OpenOptions::new().write(true).create_new(true).open(path).map_err(io)?;
        let mut w = Self::new(f, LogFormat::from_path(path)).map_err(|e| relabel(e, path))?;
        w.path = path.to_owned();
        Ok(w)
    }

    /// Append to the log at `path` (created if missing). An existing CSV log's header
    /// must match; a file ending in a torn line is refused ([`LogError::TornTail`]).
    pub fn append(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let io = |source| LogError::Io { path: path.to_owned(), source };
        let format = LogFormat::from_path(path);
        let mut f = OpenOptions::new().read(true).append(true).create(true).open(path).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        if len == 0 {
            let mut w = Self::new(f, format).map_err(|e| relabel(e, path))?;
            w.path = path.to_owned();
            return Ok(w);
        }
        let mut last = [0u8; 1];
        f.seek(SeekFrom::Start(len - 1)).map_err(io)?;
        f.read_exact(&mut last).map_err(io)?;
        if last[0] != b'\n' {
            return Err(LogError::TornTail { path: path.to_owned(), offset: last_line_start(path)? });
        }
        if format == LogFormat::Csv {
            f.seek(SeekFrom::Start(0)).map_err(io)?;
            let mut first = Vec::new();
            BufReader::new(&mut f).read_until(b'\n', &mut first).map_err(io)?;
            check_header::<K>(&first, path)?;
        }
        Ok(Self { out: f, format, path: path.to_owned(), written: 0 })
    }

    /// fsync the file: the records written so far survive a power loss.
    pub fn sync(&mut self) -> Result<(), LogError> {
        self.out.sync_data().map_err(|source| LogError::Io { path: self.path.clone(), source })
    }
}

fn relabel(e: LogError, path: &Path) -> LogError {
    match e {
        LogError::Io { source, .. } => LogError::Io { path: path.to_owned(), source },
        other => other,
    }
}

fn last_line_start(path: &Path) -> Result<u64, LogError> {
    let bytes = std::fs::read(path).map_err(|source| LogError::Io { path: path.to_owned(), source })?;
    Ok(bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i as u64 + 1))
}

fn check_header<const K: usize>(line: &[u8], path: &Path) -> Result<(), LogError> {
    let expected = csv_header::<K>().join(",");
    let found = String::from_utf8_lossy(line).trim_end_matches(['\n', '\r']).to_string();
    if found != expected {
        return Err(LogError::Header { path: path.to_owned(), expected, found });
    }
    Ok(())
}

/// Cut a torn final line off the log at `path`; returns the bytes removed (0 if the
/// file ends in a newline). Everything before the torn line is kept.
pub fn repair_torn_tail(path: impl AsRef<Path>) -> Result<u64, LogError> {
    let path = path.as_ref();
    let io = |source| LogError::Io { path: path.to_owned(), source };
    let len = std::fs::metadata(path).map_err(io)?.len();
    let keep = last_line_start(path)?;
    if keep == len {
        return Ok(0);
    }
    let f = OpenOptions::new().write(true).open(path).map_err(io)?;
    f.set_len(keep).map_err(io)?;
    f.sync_all().map_err(io)?;
    Ok(len - keep)
}

// ---------------------------------------------------------------------------------------
// Reader

/// Read a log from `input`.
pub fn read_log<R: Read, const K: usize>(input: R, format: LogFormat, mode: ReadMode) -> Result<LogRead<K>, LogError> {
    read_inner(input, format, mode, &stream())
}

/// Read the log at `path` (format from the extension).
pub fn read_log_file<const K: usize>(path: impl AsRef<Path>, mode: ReadMode) -> Result<LogRead<K>, LogError> {
    let path = path.as_ref();
    let f = File::open(path).map_err(|source| LogError::Io { path: path.to_owned(), source })?;
    read_inner(f, LogFormat::from_path(path), mode, path)
}

/// The lines of a text with their 1-based number, start offset and whether they ended
/// in a newline; shared by the log and recording readers.
pub(crate) fn for_each_line<R: Read>(
    input: R,
    path: &Path,
    mut f: impl FnMut(u64, u64, &[u8], bool) -> Result<(), LogError>,
) -> Result<(), LogError> {
    let mut r = BufReader::new(input);
    let mut buf = Vec::new();
    let (mut line, mut offset) = (0u64, 0u64);
    loop {
        buf.clear();
        let n = r.read_until(b'\n', &mut buf).map_err(|source| LogError::Io { path: path.to_owned(), source })?;
        if n == 0 {
            return Ok(());
        }
        line += 1;
        let complete = buf.last() == Some(&b'\n');
        let body = buf.strip_suffix(b"\n").unwrap_or(&buf);
        let body = body.strip_suffix(b"\r").unwrap_or(body);
        f(line, offset, body, complete)?;
        offset += n as u64;
    }
}

fn read_inner<R: Read, const K: usize>(
    input: R,
    format: LogFormat,
    mode: ReadMode,
    path: &Path,
) -> Result<LogRead<K>, LogError> {
    let mut out = LogRead { records: Vec::new(), truncated_tail: None, skipped: Vec::new() };
    for_each_line(input, path, |line, offset, body, complete| {
        if format == LogFormat::Csv && line == 1 {
            if !complete && csv_header::<K>().join(",").as_bytes().starts_with(body) {
                out.truncated_tail =
                    Some(TruncatedTail { line, offset, bytes: body.len() as u64, reason: "torn CSV header".into() });
                return Ok(());
            }
            return check_header::<K>(body, path);
        }
        if body.iter().all(u8::is_ascii_whitespace) {
            return Ok(());
        }
        let parsed = match format {
            LogFormat::JsonLines => std::str::from_utf8(body).map_err(|e| e.to_string()).and_then(from_json_line::<K>),
            LogFormat::Csv => parse_csv_fields(body).and_then(|f| csv_parse::<K>(&f)),
        };
        match parsed {
            Ok(r) => out.records.push(r),
            Err(reason) if !complete => {
                out.truncated_tail = Some(TruncatedTail { line, offset, bytes: body.len() as u64, reason });
            }
            Err(reason) => match mode {
                ReadMode::Strict => {
                    return Err(LogError::Malformed {
                        path: path.to_owned(),
                        line,
                        offset,
                        reason,
                        records_before: out.records.len(),
                    })
                }
                ReadMode::SkipMalformed => out.skipped.push((line, offset, reason)),
            },
        }
        Ok(())
    })?;
    Ok(out)
}
