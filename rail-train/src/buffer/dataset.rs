//! An offline dataset of transitions (for offline RL and imitation), saved in a
//! safetensors container (or, for small hand-made ones, as JSON lines) and sampled in
//! [`Batch`]es.
//!
//! # File format, version 2 (what [`Dataset::save`] writes)
//! A safetensors file whose metadata holds `format` = `rail-dataset`, `version` = 2,
//! `obs_dim`, `act_dim` and `rows` (JSON numbers), and whose tensors are, for `N` rows:
//! `obs` and `next_obs` `f32 [N, obs_dim]`, `action` and `agent_action` `f32 [N,
//! act_dim]`, `reward` and `cost` `f32 [N]`, and the `u8 [N]` flags `has_agent_action`,
//! `terminated`, `truncated` (a time-limit or recording cut: the episode boundary that is
//! not terminal) and `takeover` (the action was a human's or the expert's
//! demonstration). Episodes are the runs of rows between boundaries. A truncated or
//! corrupt file, a missing tensor or one of the wrong size is refused with the file and
//! the reason.
//!
//! # File format, version 1 ([`Dataset::save_jsonl`])
//! Line 1 is a header, `{"format":"rail-dataset","version":1,"obs_dim":D,"act_dim":A,
//! "rows":N}`; each of the next `N` lines is one [`DatasetRow`] as a JSON object. Floats
//! are written so that they read back bit for bit. A missing row (a truncated file), a
//! row of the wrong width or a line that does not parse is refused with the file, the
//! line and the reason. Files are written atomically.

use super::Batch;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader};
use std::path::Path;

const FORMAT: &str = "rail-dataset";
const VERSION: u32 = 1;
const BINARY_VERSION: u32 = 2;

/// One stored transition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetRow {
    /// Observation `s`.
    pub obs: Vec<f32>,
    /// The executed action.
    pub action: Vec<f32>,
    /// The agent's own action where one was proposed (absent: the executed one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent_action: Option<Vec<f32>>,
    /// Reward.
    pub reward: f32,
    /// Safety cost.
    pub cost: f32,
    /// Next observation `s'`.
    pub next_obs: Vec<f32>,
    /// `s'` is terminal.
    pub terminated: bool,
    /// The episode was cut by a time limit after this step (an episode boundary that
    /// is not terminal).
    #[serde(default)]
    pub truncated: bool,
    /// The executed action was a human's (or an expert's) demonstration.
    #[serde(default)]
    pub takeover: bool,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    version: u32,
    obs_dim: usize,
    act_dim: usize,
    rows: usize,
}

/// Why a dataset could not be built, saved or read.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A row has a field of the wrong width.
    #[error("dataset row {row}: {field} has length {got}, expected {want}")]
    Shape {
        /// The row (0-based).
        row: usize,
        /// The field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        want: usize,
    },
    /// Reading or writing the file failed.
    #[error("dataset file {path}: {why}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        why: String,
    },
    /// A line of the file is not what the format says.
    #[error("dataset file {path}, line {line}: {why}")]
    Format {
        /// The file.
        path: String,
        /// The line (1-based).
        line: usize,
        /// What is wrong with it.
        why: String,
    },
    /// Sampling from an empty dataset.
    #[error("cannot sample from an empty dataset")]
    Empty,
}

/// An offline dataset; see the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    obs_dim: usize,
    act_dim: usize,
    rows: Vec<DatasetRow>,
}

impl Dataset {
    /// An empty dataset of the given widths.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self { obs_dim, act_dim, rows: Vec::new() }
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Stored rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The rows.
    pub fn rows(&self) -> &[DatasetRow] {
        &self.rows
    }

    /// Append a row after checking its widths.
    pub fn push(&mut self, row: DatasetRow) -> Result<(), DatasetError> {
        self.check(self.rows.len(), &row)?;
        self.rows.push(row);
        Ok(())
    }

    fn check(&self, i: usize, r: &DatasetRow) -> Result<(), DatasetError> {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let agent = r.agent_action.as_ref().map_or(ad, Vec::len);
        for (field, got, want) in [
            ("obs", r.obs.len(), od),
            ("next_obs", r.next_obs.len(), od),
            ("action", r.action.len(), ad),
            ("agent_action", agent, ad),
        ] {
            if got != want {
                return Err(DatasetError::Shape { row: i, field, got, want });
            }
        }
        Ok(())
    }

    /// Write the dataset to `path` (atomically) in the binary format (version 2).
    pub fn save(&self, path: &Path) -> Result<(), DatasetError> {
        let (n, od, ad) = (self.rows.len(), self.obs_dim, self.act_dim);
        let mut f = crate::checkpoint::TensorFile::default();
        f.meta.insert("format".into(), FORMAT.into());
        f.set_meta_json("version", &BINARY_VERSION);
        f.set_meta_json("obs_dim", &od);
        f.set_meta_json("act_dim", &ad);
        f.set_meta_json("rows", &n);
        let cat = |g: &dyn Fn(&DatasetRow) -> &[f32]| {
            self.rows.iter().flat_map(|r| g(r).iter().copied()).collect::<Vec<f32>>()
        };
        f.put_f32("obs", &[n, od], &cat(&|r| &r.obs));
        f.put_f32("next_obs", &[n, od], &cat(&|r| &r.next_obs));
        f.put_f32("action", &[n, ad], &cat(&|r| &r.action));
        f.put_f32("agent_action", &[n, ad], &cat(&|r| r.agent_action.as_deref().unwrap_or(&r.action)));
        f.put_f32("reward", &[n], &self.rows.iter().map(|r| r.reward).collect::<Vec<_>>());
        f.put_f32("cost", &[n], &self.rows.iter().map(|r| r.cost).collect::<Vec<_>>());
        let flag = |g: &dyn Fn(&DatasetRow) -> bool| self.rows.iter().map(|r| u8::from(g(r))).collect::<Vec<u8>>();
        f.put_u8("has_agent_action", &[n], &flag(&|r| r.agent_action.is_some()));
        f.put_u8("terminated", &[n], &flag(&|r| r.terminated));
        f.put_u8("truncated", &[n], &flag(&|r| r.truncated));
        f.put_u8("takeover", &[n], &flag(&|r| r.takeover));
        f.write(path).map_err(|e| DatasetError::Io { path: e.path, why: e.why })
    }

    /// Read a dataset in either format (version 2 from [`Dataset::save`], version 1 from
    /// [`Dataset::save_jsonl`]; a JSON-lines file starts with `{`).
    pub fn load(path: &Path) -> Result<Self, DatasetError> {
        let p = path.display().to_string();
        let mut first = [0u8; 1];
        let io = |e: std::io::Error| DatasetError::Io { path: p.clone(), why: e.to_string() };
        let n = std::io::Read::read(&mut std::fs::File::open(path).map_err(io)?, &mut first).map_err(io)?;
        if n == 1 && first[0] == b'{' {
            Self::load_jsonl(path)
        } else {
            Self::load_binary(path)
        }
    }

    fn load_binary(path: &Path) -> Result<Self, DatasetError> {
        let p = path.display().to_string();
        let bad = |why: String| DatasetError::Io { path: p.clone(), why };
        let f = crate::checkpoint::TensorFile::read(path).map_err(|e| bad(e.why))?;
        if f.meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!("format {:?}, expected {FORMAT:?}", f.meta.get("format"))));
        }
        let version: u32 = f.meta_json("version").map_err(&bad)?;
        if version != BINARY_VERSION {
            return Err(bad(format!("version {version}, expected {BINARY_VERSION}")));
        }
        let (od, ad, n): (usize, usize, usize) = (
            f.meta_json("obs_dim").map_err(&bad)?,
            f.meta_json("act_dim").map_err(&bad)?,
            f.meta_json("rows").map_err(&bad)?,
        );
        let (obs, next_obs) = (f.f32("obs", n * od).map_err(&bad)?, f.f32("next_obs", n * od).map_err(&bad)?);
        let (action, agent) = (f.f32("action", n * ad).map_err(&bad)?, f.f32("agent_action", n * ad).map_err(&bad)?);
        let (reward, cost) = (f.f32("reward", n).map_err(&bad)?, f.f32("cost", n).map_err(&bad)?);
        let flags = |name: &str| f.u8(name, n).map_err(&bad);
        let (has_agent, term, trunc, take) =
            (flags("has_agent_action")?, flags("terminated")?, flags("truncated")?, flags("takeover")?);
        let mut d = Self::new(od, ad);
        d.rows.reserve(n);
        for i in 0..n {
            let row = DatasetRow {
                obs: obs[i * od..(i + 1) * od].to_vec(),
                action: action[i * ad..(i + 1) * ad].to_vec(),
                agent_action: (has_agent[i] != 0).then(|| agent[i * ad..(i + 1) * ad].to_vec()),
                reward: reward[i],
                cost: cost[i],
                next_obs: next_obs[i * od..(i + 1) * od].to_vec(),
                terminated: term[i] != 0,
                truncated: trunc[i] != 0,
                takeover: take[i] != 0,
            };
            d.rows.push(row);
        }
        Ok(d)
    }

    /// Write the dataset to `path` (atomically) as JSON lines (version 1: readable,
    /// large; for small hand-made datasets).
    pub fn save_jsonl(&self, path: &Path) -> Result<(), DatasetError> {
        let io = |e: String| DatasetError::Io { path: path.display().to_string(), why: e };
        let header = Header {
            format: FORMAT.into(),
            version: VERSION,
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            rows: self.rows.len(),
        };
        let mut out = Vec::new();
        push_json(&mut out, &header).map_err(io)?;
        for r in &self.rows {
            push_json(&mut out, r).map_err(io)?;
        }
        rail_std::fsutil::write_atomic(path, &out).map_err(|e| io(e.to_string()))
    }

    fn load_jsonl(path: &Path) -> Result<Self, DatasetError> {
        let p = path.display().to_string();
        let fmt = |line: usize, why: String| DatasetError::Format { path: p.clone(), line, why };
        let f = std::fs::File::open(path).map_err(|e| DatasetError::Io { path: p.clone(), why: e.to_string() })?;
        let mut lines = BufReader::new(f).lines();
        let mut next = |n: usize| -> Result<Option<String>, DatasetError> {
            lines.next().transpose().map_err(|e| fmt(n, e.to_string()))
        };
        let head = next(1)?.ok_or_else(|| fmt(1, "empty file, expected the dataset header".into()))?;
        let h: Header = serde_json::from_str(&head).map_err(|e| fmt(1, format!("bad header: {e}")))?;
        if h.format != FORMAT || h.version != VERSION {
            return Err(fmt(
                1,
                format!("format {:?} version {}, expected {FORMAT:?} version {VERSION}", h.format, h.version),
            ));
        }
        let mut d = Self::new(h.obs_dim, h.act_dim);
        d.rows.reserve(h.rows);
        for i in 0..h.rows {
            let n = i + 2;
            let Some(l) = next(n)? else {
                return Err(fmt(
                    n,
                    format!("truncated: the header announces {} rows, the file ends after {i}", h.rows),
                ));
            };
            let row: DatasetRow = serde_json::from_str(&l).map_err(|e| fmt(n, e.to_string()))?;
            d.check(i, &row).map_err(|e| fmt(n, e.to_string()))?;
            d.rows.push(row);
        }
        if let Some(extra) = next(h.rows + 2)? {
            if !extra.trim().is_empty() {
                return Err(fmt(h.rows + 2, format!("the header announces {} rows, the file has more", h.rows)));
            }
        }
        Ok(d)
    }

    /// Fill `batch` with `size` rows drawn uniformly with `rng` (weights 1, `indices` the
    /// rows).
    pub fn sample<R: Rng + ?Sized>(&self, size: usize, batch: &mut Batch, rng: &mut R) -> Result<(), DatasetError> {
        if self.rows.is_empty() {
            return Err(DatasetError::Empty);
        }
        let idx: Vec<usize> = (0..size).map(|_| rng.random_range(0..self.rows.len())).collect();
        self.fill(&idx, batch);
        Ok(())
    }

    /// Copy rows `idx` into `batch`.
    pub fn fill(&self, idx: &[usize], batch: &mut Batch) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        batch.resize(idx.len(), od, ad);
        for (k, &i) in idx.iter().enumerate() {
            let r = &self.rows[i];
            batch.obs[k * od..(k + 1) * od].copy_from_slice(&r.obs);
            batch.next_obs[k * od..(k + 1) * od].copy_from_slice(&r.next_obs);
            batch.actions[k * ad..(k + 1) * ad].copy_from_slice(&r.action);
            batch.agent_actions[k * ad..(k + 1) * ad].copy_from_slice(r.agent_action.as_deref().unwrap_or(&r.action));
            batch.rewards[k] = r.reward;
            batch.costs[k] = r.cost;
            batch.terminated[k] = r.terminated as u8 as f32;
            batch.weights[k] = 1.0;
            batch.indices[k] = i;
            batch.takeover[k] = r.takeover as u8 as f32;
            batch.takeover_start[k] = 0.0;
            batch.takeover_cost[k] = 0.0;
        }
    }
}

/// `v` as one JSON line appended to `out`.
fn push_json<T: Serialize>(out: &mut Vec<u8>, v: &T) -> Result<(), String> {
    serde_json::to_writer(&mut *out, v).map_err(|e| e.to_string())?;
    out.push(b'\n');
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    fn row(i: usize) -> DatasetRow {
        let v = i as f32;
        DatasetRow {
            obs: vec![v, 0.1 * v],
            action: vec![-0.01 * v],
            agent_action: i.is_multiple_of(2).then(|| vec![0.3]),
            reward: 1.0 / (1.0 + v),
            cost: i.is_multiple_of(3) as u8 as f32,
            next_obs: vec![v + 1.0, f32::MIN_POSITIVE],
            terminated: i == 4,
            truncated: i == 2,
            takeover: i % 2 == 1,
        }
    }

    fn five() -> Dataset {
        let mut d = Dataset::new(2, 1);
        for i in 0..5 {
            d.push(row(i)).unwrap();
        }
        d
    }

    #[test]
    fn save_load_round_trips_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("rail-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = five();
        for (name, binary) in [("d.jsonl", false), ("d.safetensors", true)] {
            let p = dir.join(name);
            if binary {
                d.save(&p).unwrap();
            } else {
                d.save_jsonl(&p).unwrap();
            }
            let back = Dataset::load(&p).unwrap();
            assert_eq!(back, d, "{name}");
            for (a, b) in back.rows().iter().zip(d.rows()) {
                assert_eq!(a.reward.to_bits(), b.reward.to_bits());
            }
        }
        // A binary file cut short, or one with a tensor of the wrong size, is refused.
        let p = dir.join("d.safetensors");
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 7]).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("d.safetensors") && e.contains("not a safetensors file"), "{e}");
        let mut f = crate::checkpoint::TensorFile::read(&dir.join("d.safetensors").with_extension("x")).err();
        assert!(f.take().is_some(), "a missing file is an error");
        std::fs::write(&p, &bytes).unwrap();
        let mut t = crate::checkpoint::TensorFile::read(&p).unwrap();
        t.put_f32("reward", &[4], &[0.0; 4]);
        t.write(&p).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("tensor reward has 4 elements") && e.contains("expected 5"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn truncated_corrupt_and_misshapen_files_are_refused() {
        let dir = std::env::temp_dir().join(format!("rail-dataset-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("d.jsonl");
        five().save_jsonl(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        // Truncated after three rows.
        std::fs::write(&p, lines[..4].join("\n")).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("truncated") && e.contains("5 rows"), "{e}");
        // A row cut in the middle.
        std::fs::write(&p, format!("{}\n{}", lines[..3].join("\n"), &lines[3][..10])).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 4"), "{e}");
        // A wrong width.
        let bad = lines[2].replacen("\"obs\":[1.0,", "\"obs\":[", 1);
        assert_ne!(bad, lines[2]);
        std::fs::write(&p, format!("{}\n{}\n{}", lines[0], lines[1], bad)).unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("obs has length 1, expected 2"), "{e}");
        // Not a dataset.
        std::fs::write(&p, "{\"format\":\"other\",\"version\":1,\"obs_dim\":1,\"act_dim\":1,\"rows\":0}\n").unwrap();
        let e = Dataset::load(&p).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("rail-dataset"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
        // Pushing a misshapen row is refused too.
        let e = Dataset::new(2, 1).push(DatasetRow { action: vec![0.0, 0.0], ..row(0) }).unwrap_err();
        assert!(e.to_string().contains("action has length 2"), "{e}");
    }

    #[test]
    fn batches_copy_the_rows_they_name() {
        let d = five();
        let (mut b, mut rng) = (Batch::default(), rng_for(2, 0));
        d.sample(16, &mut b, &mut rng).unwrap();
        assert_eq!(b.size, 16);
        for k in 0..16 {
            let (i, r) = (b.indices[k], &d.rows()[b.indices[k]]);
            assert_eq!(&b.obs[2 * k..2 * k + 2], &r.obs[..]);
            assert_eq!(b.actions[k], r.action[0]);
            assert_eq!(b.agent_actions[k], if i % 2 == 0 { 0.3 } else { r.action[0] });
            assert_eq!((b.rewards[k], b.costs[k]), (r.reward, r.cost));
            assert_eq!(b.terminated[k], (i == 4) as u8 as f32);
            assert_eq!(b.takeover[k], (i % 2 == 1) as u8 as f32);
        }
        assert!(matches!(Dataset::new(1, 1).sample(1, &mut b, &mut rng), Err(DatasetError::Empty)));
    }
}
