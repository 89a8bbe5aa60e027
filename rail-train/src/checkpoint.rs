//! Checkpoints as safetensors files: [`Sac::save`]/[`Sac::load`] (what
//! [`crate::algo::Algorithm`]'s save/load call for SAC) and
//! [`Replay::save`]/[`Replay::load`].
//!
//! A SAC checkpoint holds everything its next update depends on: actor, both critics and
//! their targets, every Adam moment and step count, `log_alpha` and its optimiser, the
//! update counter, the config and the position of the update-noise RNG. Loading it and
//! continuing gives bit-for-bit the updates the uninterrupted agent would have made (a
//! test checks this). A replay file holds the stored transitions with their annotations,
//! the ring position, the priorities, the largest TD error seen and the beta schedule's
//! position, so a resumed run samples from the same distribution it left.
//!
//! Tensor names: `{net}.{layer}.w` (row-major `[in, out]`, see [`crate::nn`]) and
//! `{net}.{layer}.b`, with `net` one of `actor`, `critic0`, `critic1`, `target0`,
//! `target1` (and, with a cost critic, `cost_critic0`, `cost_critic1`, `cost_target0`,
//! `cost_target1`), and `{net}.adam_m` / `{net}.adam_v` prefixes for optimiser moments. Scalars
//! and configs go in the safetensors metadata (JSON strings). Files are replaced
//! atomically ([`rail_std::fsutil::write_atomic`]), so a run killed while saving keeps
//! its previous checkpoint intact.

use crate::algo::{Sac, SacConfig, SacError};
use crate::buffer::sumtree::SumTree;
use crate::buffer::{Replay, ReplayConfig, ReplayError, NUM_CUES};
use crate::nn::{Adam, Mlp, ScalarAdam};
use crate::rng::RngState;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Format tag of SAC checkpoints.
pub const SAC_FORMAT: &str = "rail-train/sac/1";
/// Format tag of replay files.
pub const REPLAY_FORMAT: &str = "rail-train/replay/1";

/// An in-memory safetensors file: named little-endian tensors plus string metadata.
#[derive(Clone, Debug, Default)]
pub struct TensorFile {
    tensors: BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>,
    /// String metadata (configs as JSON).
    pub meta: HashMap<String, String>,
}

/// A failure reading or writing a [`TensorFile`], with the file and the reason.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {why}")]
pub struct FileError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub why: String,
}

impl TensorFile {
    /// Add an f32 tensor.
    pub fn put_f32(&mut self, name: &str, shape: &[usize], data: &[f32]) {
        self.put(name, Dtype::F32, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
    }

    /// Add an f64 tensor.
    pub fn put_f64(&mut self, name: &str, shape: &[usize], data: &[f64]) {
        self.put(name, Dtype::F64, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
    }

    /// Add a u8 tensor.
    pub fn put_u8(&mut self, name: &str, shape: &[usize], data: &[u8]) {
        self.put(name, Dtype::U8, shape, data.to_vec());
    }

    fn put(&mut self, name: &str, dtype: Dtype, shape: &[usize], bytes: Vec<u8>) {
        self.tensors.insert(name.to_string(), (dtype, shape.to_vec(), bytes));
    }

    /// Write to `path` atomically ([`rail_std::fsutil::write_atomic`]), creating its
    /// directory if needed.
    pub fn write(&self, path: &Path) -> Result<(), FileError> {
        let err = |why: String| FileError { path: path.display().to_string(), why };
        let views = self
            .tensors
            .iter()
            .map(|(n, (d, s, b))| {
                Ok((n.clone(), TensorView::new(*d, s.clone(), b).map_err(|e| err(format!("tensor {n}: {e}")))?))
            })
            .collect::<Result<Vec<_>, FileError>>()?;
        let bytes =
            safetensors::serialize(views, Some(self.meta.clone())).map_err(|e| err(format!("serialize: {e}")))?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(format!("create directory: {e}")))?;
        }
        rail_std::fsutil::write_atomic(path, &bytes).map_err(|e| err(format!("{}: {}", e.step, e.source)))
    }

    /// Read `path`.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let err = |why: String| FileError { path: path.display().to_string(), why };
        let bytes = std::fs::read(path).map_err(|e| err(format!("read: {e}")))?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| err(format!("header: {e}")))?;
        let mut f = TensorFile { meta: header.metadata().clone().unwrap_or_default(), ..Default::default() };
        for (name, view) in st.tensors() {
            f.put(&name, view.dtype(), view.shape(), view.data().to_vec());
        }
        Ok(f)
    }

    fn raw(&self, name: &str, dtype: Dtype, len: usize) -> Result<&[u8], String> {
        let (d, shape, bytes) = self.tensors.get(name).ok_or_else(|| format!("missing tensor {name}"))?;
        if *d != dtype {
            return Err(format!("tensor {name} has dtype {d:?}, expected {dtype:?}"));
        }
        let n: usize = shape.iter().product();
        if n != len {
            return Err(format!("tensor {name} has {n} elements (shape {shape:?}), expected {len}"));
        }
        Ok(bytes)
    }

    /// The f32 tensor `name`, which must have `len` elements.
    pub fn f32(&self, name: &str, len: usize) -> Result<Vec<f32>, String> {
        Ok(self
            .raw(name, Dtype::F32, len)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    /// The f64 tensor `name`, which must have `len` elements.
    pub fn f64(&self, name: &str, len: usize) -> Result<Vec<f64>, String> {
        Ok(self
            .raw(name, Dtype::F64, len)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }

    /// The u8 tensor `name`, which must have `len` elements.
    pub fn u8(&self, name: &str, len: usize) -> Result<Vec<u8>, String> {
        Ok(self.raw(name, Dtype::U8, len)?.to_vec())
    }

    /// Metadata entry `key` parsed from JSON.
    pub fn meta_json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, String> {
        let s = self.meta.get(key).ok_or_else(|| format!("missing metadata {key}"))?;
        serde_json::from_str(s).map_err(|e| format!("metadata {key}: {e}"))
    }

    /// Set metadata entry `key` to `value` as JSON.
    pub fn set_meta_json<T: serde::Serialize>(&mut self, key: &str, value: &T) {
        self.meta.insert(key.to_string(), serde_json::to_string(value).expect("plain data serializes"));
    }

    /// Add every parameter of `net` under `prefix`.
    pub fn put_mlp(&mut self, prefix: &str, net: &Mlp) {
        for (i, l) in net.layers.iter().enumerate() {
            self.put_f32(&format!("{prefix}.{i}.w"), &[l.in_dim, l.out_dim], &l.w);
            self.put_f32(&format!("{prefix}.{i}.b"), &[l.out_dim], &l.b);
            if let Some(n) = &l.norm {
                self.put_f32(&format!("{prefix}.{i}.ln_g"), &[l.out_dim], &n.g);
                self.put_f32(&format!("{prefix}.{i}.ln_b"), &[l.out_dim], &n.b);
            }
        }
    }

    /// Read into `net` (whose shape is the expected one) the parameters under `prefix`.
    pub fn get_mlp(&self, prefix: &str, net: &mut Mlp) -> Result<(), String> {
        for (i, l) in net.layers.iter_mut().enumerate() {
            l.w = self.f32(&format!("{prefix}.{i}.w"), l.in_dim * l.out_dim)?;
            l.b = self.f32(&format!("{prefix}.{i}.b"), l.out_dim)?;
            if let Some(n) = &mut l.norm {
                n.g = self.f32(&format!("{prefix}.{i}.ln_g"), l.out_dim)?;
                n.b = self.f32(&format!("{prefix}.{i}.ln_b"), l.out_dim)?;
            }
        }
        Ok(())
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct AdamMeta {
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    t: u64,
}

fn put_adam(f: &mut TensorFile, name: &str, a: &Adam) {
    f.put_mlp(&format!("{name}.adam_m"), &a.m);
    f.put_mlp(&format!("{name}.adam_v"), &a.v);
    f.set_meta_json(
        &format!("{name}.adam"),
        &AdamMeta { lr: a.lr, beta1: a.beta1, beta2: a.beta2, eps: a.eps, t: a.t },
    );
}

fn get_adam(f: &TensorFile, name: &str, a: &mut Adam) -> Result<(), String> {
    f.get_mlp(&format!("{name}.adam_m"), &mut a.m)?;
    f.get_mlp(&format!("{name}.adam_v"), &mut a.v)?;
    let m: AdamMeta = f.meta_json(&format!("{name}.adam"))?;
    (a.lr, a.beta1, a.beta2, a.eps, a.t) = (m.lr, m.beta1, m.beta2, m.eps, m.t);
    Ok(())
}

impl Sac {
    /// Write the complete agent state to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), SacError> {
        let mut f = TensorFile::default();
        f.meta.insert("format".into(), SAC_FORMAT.into());
        f.set_meta_json("config", self.config());
        f.set_meta_json("updates", &self.updates);
        f.set_meta_json("rng", &RngState::of(&self.rng));
        f.set_meta_json("alpha_adam", &(self.alpha_opt.lr, self.alpha_opt.t, self.alpha_opt.m, self.alpha_opt.v));
        f.put_mlp("actor", &self.actor);
        put_adam(&mut f, "actor", &self.actor_opt);
        for (j, c) in self.critics.iter().enumerate() {
            f.put_mlp(&format!("critic{j}"), &c.net);
            f.put_mlp(&format!("target{j}"), &c.target);
            put_adam(&mut f, &format!("critic{j}"), &c.opt);
        }
        for (j, c) in self.cost.iter().flat_map(|c| c.iter()).enumerate() {
            f.put_mlp(&format!("cost_critic{j}"), &c.net);
            f.put_mlp(&format!("cost_target{j}"), &c.target);
            put_adam(&mut f, &format!("cost_critic{j}"), &c.opt);
        }
        f.put_f32("log_alpha", &[1], &[self.log_alpha]);
        if self.config().lagrangian.is_some() {
            f.set_meta_json("lambda", &self.lambda);
        }
        f.write(path).map_err(|e| SacError::Checkpoint { path: e.path, why: e.why })
    }

    /// Read an agent written by [`Sac::save`]; it continues exactly where the saved one
    /// stopped.
    pub fn load(path: &Path) -> Result<Self, SacError> {
        let err = |why: String| SacError::Checkpoint { path: path.display().to_string(), why };
        let f = TensorFile::read(path).map_err(|e| SacError::Checkpoint { path: e.path, why: e.why })?;
        match f.meta.get("format") {
            Some(s) if s == SAC_FORMAT => {}
            other => return Err(err(format!("format {other:?}, expected {SAC_FORMAT:?}"))),
        }
        let cfg: SacConfig = f.meta_json("config").map_err(err)?;
        let mut sac = Sac::new(cfg)?;
        (|| -> Result<(), String> {
            f.get_mlp("actor", &mut sac.actor)?;
            get_adam(&f, "actor", &mut sac.actor_opt)?;
            for (j, c) in sac.critics.iter_mut().enumerate() {
                f.get_mlp(&format!("critic{j}"), &mut c.net)?;
                f.get_mlp(&format!("target{j}"), &mut c.target)?;
                get_adam(&f, &format!("critic{j}"), &mut c.opt)?;
            }
            for (j, c) in sac.cost.iter_mut().flat_map(|c| c.iter_mut()).enumerate() {
                f.get_mlp(&format!("cost_critic{j}"), &mut c.net)?;
                f.get_mlp(&format!("cost_target{j}"), &mut c.target)?;
                get_adam(&f, &format!("cost_critic{j}"), &mut c.opt)?;
            }
            sac.log_alpha = f.f32("log_alpha", 1)?[0];
            if sac.config().lagrangian.is_some() {
                sac.lambda = f.meta_json("lambda")?;
            }
            let (lr, t, m, v): (f32, u64, f32, f32) = f.meta_json("alpha_adam")?;
            sac.alpha_opt = ScalarAdam { lr, t, m, v };
            sac.updates = f.meta_json("updates")?;
            sac.rng = f.meta_json::<RngState>("rng")?.restore();
            Ok(())
        })()
        .map_err(err)?;
        if !(sac.actor.is_finite()
            && sac
                .critics
                .iter()
                .chain(sac.cost.iter().flat_map(|c| c.iter()))
                .all(|c| c.net.is_finite() && c.target.is_finite())
            && sac.log_alpha.is_finite())
        {
            return Err(err("non-finite parameters".into()));
        }
        Ok(sac)
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct ReplayMeta {
    len: usize,
    head: usize,
    pushed: u64,
    batches_sampled: u64,
    max_td: f32,
}

impl Replay {
    /// Write the stored transitions, annotations, priorities and sampling state to `path`.
    pub fn save(&self, path: &Path) -> Result<(), ReplayError> {
        let (n, od, ad) = (self.len, self.cfg.obs_dim, self.cfg.act_dim);
        let mut f = TensorFile::default();
        f.meta.insert("format".into(), REPLAY_FORMAT.into());
        f.set_meta_json("config", &self.cfg);
        f.set_meta_json(
            "state",
            &ReplayMeta {
                len: n,
                head: self.head,
                pushed: self.pushed,
                batches_sampled: self.batches_sampled,
                max_td: self.max_td,
            },
        );
        f.put_f32("obs", &[n, od], &self.obs[..n * od]);
        f.put_f32("next_obs", &[n, od], &self.next_obs[..n * od]);
        f.put_f32("action", &[n, ad], &self.action[..n * ad]);
        f.put_f32("policy_action", &[n, ad], &self.policy_action[..n * ad]);
        f.put_f32("shield_action", &[n, ad], &self.shield_action[..n * ad]);
        f.put_f32("reward", &[n], &self.reward[..n]);
        f.put_f32("cost", &[n], &self.cost[..n]);
        f.put_u8("terminated", &[n], &self.terminated[..n]);
        f.put_f32("irs", &[n], &self.irs[..n]);
        f.put_f32("cues", &[n, NUM_CUES], &self.cues[..n * NUM_CUES]);
        f.put_u8("dominant_cue", &[n], &self.dominant_cue[..n]);
        f.put_u8("arm", &[n], &self.arm[..n]);
        f.put_f32("alpha", &[n], &self.alpha[..n]);
        f.put_u8("flags", &[n], &self.flags[..n]);
        f.put_f32("takeover_cost", &[n], &self.takeover_cost[..n]);
        if let Some(t) = &self.tree {
            f.put_f64("priority", &[n], &t.leaves()[..n]);
        }
        f.write(path).map_err(|e| ReplayError::File { path: e.path, why: e.why })
    }

    /// Read a buffer written by [`Replay::save`].
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let err = |why: String| ReplayError::File { path: path.display().to_string(), why };
        let f = TensorFile::read(path).map_err(|e| ReplayError::File { path: e.path, why: e.why })?;
        match f.meta.get("format") {
            Some(s) if s == REPLAY_FORMAT => {}
            other => return Err(err(format!("format {other:?}, expected {REPLAY_FORMAT:?}"))),
        }
        let cfg: ReplayConfig = f.meta_json("config").map_err(err)?;
        let st: ReplayMeta = f.meta_json("state").map_err(err)?;
        if st.len > cfg.capacity
            || st.head >= cfg.capacity
            || (st.len < cfg.capacity && st.head != st.len % cfg.capacity)
        {
            return Err(err(format!("inconsistent ring: len {} head {} capacity {}", st.len, st.head, cfg.capacity)));
        }
        let mut r = Replay::new(cfg)?;
        let (n, od, ad) = (st.len, r.cfg.obs_dim, r.cfg.act_dim);
        (|| -> Result<(), String> {
            r.obs[..n * od].copy_from_slice(&f.f32("obs", n * od)?);
            r.next_obs[..n * od].copy_from_slice(&f.f32("next_obs", n * od)?);
            r.action[..n * ad].copy_from_slice(&f.f32("action", n * ad)?);
            r.policy_action[..n * ad].copy_from_slice(&f.f32("policy_action", n * ad)?);
            r.shield_action[..n * ad].copy_from_slice(&f.f32("shield_action", n * ad)?);
            r.reward[..n].copy_from_slice(&f.f32("reward", n)?);
            r.cost[..n].copy_from_slice(&f.f32("cost", n)?);
            r.terminated[..n].copy_from_slice(&f.u8("terminated", n)?);
            r.irs[..n].copy_from_slice(&f.f32("irs", n)?);
            r.cues[..n * NUM_CUES].copy_from_slice(&f.f32("cues", n * NUM_CUES)?);
            r.dominant_cue[..n].copy_from_slice(&f.u8("dominant_cue", n)?);
            r.arm[..n].copy_from_slice(&f.u8("arm", n)?);
            r.alpha[..n].copy_from_slice(&f.f32("alpha", n)?);
            r.flags[..n].copy_from_slice(&f.u8("flags", n)?);
            // Files written before the column existed hold no takeover costs (zeros).
            if f.tensors.contains_key("takeover_cost") {
                r.takeover_cost[..n].copy_from_slice(&f.f32("takeover_cost", n)?);
            }
            if let Some(t) = r.tree.as_mut() {
                let mut fresh = SumTree::new(t.capacity());
                for (i, p) in f.f64("priority", n)?.into_iter().enumerate() {
                    fresh.set(i, p);
                }
                *t = fresh;
            }
            Ok(())
        })()
        .map_err(err)?;
        (r.len, r.head, r.pushed, r.batches_sampled, r.max_td) =
            (st.len, st.head, st.pushed, st.batches_sampled, st.max_td);
        r.rebuild_human_index();
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::Batch;
    use crate::buffer::{PriorityConfig, RailAnnotation, Transition, TransitionFlags};
    use crate::rng::rng_for;
    use rand::Rng;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("rail-train-ckpt-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(format!("{name}.safetensors"))
    }

    fn batch(seed: u64) -> Batch {
        let mut r = rng_for(seed, 0);
        let mut b = Batch::with_capacity(16, 3, 1);
        for v in b.obs.iter_mut().chain(b.next_obs.iter_mut()).chain(b.actions.iter_mut()).chain(b.rewards.iter_mut()) {
            *v = r.random_range(-1.0..1.0);
        }
        b
    }

    #[test]
    fn resumed_agent_continues_bit_identically() {
        let cfg = SacConfig { hidden: vec![16, 16], seed: 3, ..SacConfig::default() };
        let mut a = Sac::new(cfg).unwrap();
        for s in 0..3 {
            a.update(&batch(s));
        }
        let p = tmp("sac");
        a.save(&p).unwrap();
        a.save(&p).unwrap();
        let dir: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(dir, ["sac.safetensors"], "saved atomically: no temporary file left");
        let mut b = Sac::load(&p).unwrap();
        for s in 3..6 {
            assert_eq!(a.update(&batch(s)), b.update(&batch(s)));
        }
        assert_eq!(a.actor(), b.actor());
        assert_eq!(a.target_critic(1), b.target_critic(1));
        assert_eq!(a.alpha(), b.alpha());
        assert_eq!(a.updates(), b.updates());
    }

    #[test]
    fn load_reports_what_is_wrong() {
        let p = tmp("garbage");
        std::fs::write(&p, b"not a checkpoint").unwrap();
        let e = Sac::load(&p).unwrap_err().to_string();
        assert!(e.contains("garbage") && e.contains("safetensors"), "{e}");
        let e = Sac::load(Path::new("/nonexistent/x.safetensors")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/x.safetensors") && e.contains("read"), "{e}");
        // A replay file is not an agent.
        let r = Replay::new(ReplayConfig::uniform(4, 3, 1)).unwrap();
        let p = tmp("replay-as-sac");
        r.save(&p).unwrap();
        let e = Sac::load(&p).unwrap_err().to_string();
        assert!(e.contains("format"), "{e}");
    }

    #[test]
    fn replay_round_trip_keeps_transitions_priorities_and_sampling() {
        let cfg = ReplayConfig { priority: Some(PriorityConfig::default()), ..ReplayConfig::uniform(5, 3, 1) };
        let mut r = Replay::new(cfg).unwrap();
        for i in 0..7 {
            let v = i as f32;
            let ann = RailAnnotation {
                policy_action: &[v],
                shield_action: &[-v],
                irs: 0.1 * v,
                cues: [v, 0.0, 1.0],
                dominant_cue: (i % 3) as u8,
                arm: if i % 2 == 0 { Some(i as u8) } else { None },
                alpha: 0.05 * v,
                flags: TransitionFlags { takeover: i == 4, takeover_start: i == 4, ..Default::default() },
                takeover_cost: if i == 4 { 0.75 } else { 0.0 },
            };
            r.push(&Transition {
                obs: &[v, v, v],
                action: &[v],
                reward: v,
                cost: 0.0,
                next_obs: &[0.0; 3],
                terminated: i == 6,
                rail: Some(ann),
            })
            .unwrap();
        }
        let mut rng = rng_for(1, 0);
        let mut b = Batch::default();
        r.sample(4, &mut b, &mut rng).unwrap();
        r.update_priorities(&b.indices.clone(), &[0.5, 2.0, 0.1, 3.0]);
        let p = tmp("replay");
        r.save(&p).unwrap();
        let mut q = Replay::load(&p).unwrap();
        assert_eq!(q, r);
        let (mut r1, mut r2) = (rng_for(2, 0), rng_for(2, 0));
        let (mut b1, mut b2) = (Batch::default(), Batch::default());
        r.sample(8, &mut b1, &mut r1).unwrap();
        q.sample(8, &mut b2, &mut r2).unwrap();
        assert_eq!(b1, b2);
        assert!(q.annotation(4).flags.takeover);
    }
}
