//! Behaviour cloning (Bain and Sammut 1995): supervised learning of SAC's squashed-Gaussian
//! actor ([`crate::policy::squashed_gaussian`]: an MLP giving `[mean | log_std]`, the
//! action `tanh(mean + std e)`) on demonstrations, from an offline dataset
//! ([`crate::runner::offline`]).
//!
//! The loss is [`BcLoss::Nll`] by default, the tanh-Gaussian's negative log-likelihood of
//! the demonstrated action (`u = atanh(clip(a, 1 - 1e-3))`, `sum_j (u_j - mu_j)^2 /
//! (2 sigma_j^2) + log sigma_j`), which also fits the spread, or [`BcLoss::Mse`], the
//! squared error of the deterministic action `tanh(mu)`: the one definition of both terms
//! is [`crate::algo::aux`]'s, which SAC's behaviour-cloning term uses too. Every row of
//! the batch is a demonstration unless [`BcLearnerConfig::demonstrations_only`] restricts
//! the loss to the rows flagged as the human's or the expert's (HG-DAgger's aggregate).
//! One Adam step per batch; the deterministic policy is `tanh(mean)`, evaluated and
//! exported exactly as SAC's actor.

use super::aux::{bc_nll_term, bc_term, BcLoss};
use super::{AlgoError, Algorithm, LearnerContext, OffPolicy, UpdateStats};
use crate::buffer::Batch;
use crate::checkpoint::TensorFile;
use crate::nn::gemm::Par;
use crate::nn::{Adam, Mlp, Tape};
use crate::policy::diag_gaussian::folded;
use crate::policy::obs_norm::standardised;
use crate::policy::squashed_gaussian::{act_from, log_prob_of};
use crate::policy::{ObsNorm, Policy};
use crate::rng::rng_for;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Hyperparameters of [`Bc`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcLearnerConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Hidden widths of the actor.
    pub hidden: Vec<usize>,
    /// Adam's learning rate.
    pub lr: f32,
    /// The loss (module docs).
    pub loss: BcLoss,
    /// Learn only from rows flagged as demonstrations ([`Batch::takeover`]); otherwise
    /// from every row.
    pub demonstrations_only: bool,
    /// Seed of the initialisation.
    pub seed: u64,
    /// Fixed observation standardisation before the actor.
    pub obs_norm: Option<ObsNorm>,
}

impl Default for BcLearnerConfig {
    fn default() -> Self {
        Self {
            obs_dim: 1,
            act_dim: 1,
            hidden: vec![256, 256],
            lr: 1e-3,
            loss: BcLoss::Nll,
            demonstrations_only: false,
            seed: 0,
            obs_norm: None,
        }
    }
}

impl BcLearnerConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        if self.obs_dim == 0 || self.act_dim == 0 {
            return Err("bc config: `obs_dim/act_dim` must be at least 1".into());
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err("bc config: `hidden` needs at least one layer, every width >= 1".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(format!("bc config: `lr` = {}: must be finite and > 0", self.lr));
        }
        if let Some(n) = &self.obs_norm {
            n.check(self.obs_dim).map_err(|e| format!("bc config: `obs_norm` {e}"))?;
        }
        Ok(())
    }
}

/// What one update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BcStats {
    /// The loss on the batch before the step.
    pub loss: f32,
    /// Rows the loss was taken over.
    pub rows: usize,
}

impl UpdateStats for BcStats {
    fn scalars(&self) -> Vec<(&'static str, f32)> {
        vec![("bc_loss", self.loss), ("bc_rows", self.rows as f32)]
    }
}

/// The behaviour-cloning learner; see the module docs.
#[derive(Debug)]
pub struct Bc {
    cfg: BcLearnerConfig,
    actor: Mlp,
    opt: Adam,
    grad: Mlp,
    tape: Tape,
    norm_obs: Vec<f32>,
    dout: Vec<f32>,
    flags: Vec<f32>,
    updates: u64,
}

const STREAM_INIT: u64 = 51;
const BC_FORMAT: &str = "rail-bc-1";

impl Bc {
    /// A fresh learner; fails on an invalid config.
    pub fn new(cfg: BcLearnerConfig) -> Result<Self, AlgoError> {
        cfg.validate()?;
        let mut sizes = vec![cfg.obs_dim];
        sizes.extend_from_slice(&cfg.hidden);
        sizes.push(2 * cfg.act_dim);
        let actor = Mlp::new(&sizes, &mut rng_for(cfg.seed, STREAM_INIT));
        Ok(Self {
            opt: Adam::new(&actor, cfg.lr),
            grad: actor.zeros_like(),
            tape: Tape::default(),
            norm_obs: Vec::new(),
            dout: Vec::new(),
            flags: Vec::new(),
            updates: 0,
            actor,
            cfg,
        })
    }

    /// The actor on raw observations (the standardisation folded in): `[mean | log_std]`.
    pub fn policy_net(&self) -> Mlp {
        folded(&self.actor, &self.cfg.obs_norm)
    }

    /// Updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// One Adam step on `batch` (module docs).
    pub fn update(&mut self, batch: &Batch) -> BcStats {
        let (b, od, ad) = (batch.size, self.cfg.obs_dim, self.cfg.act_dim);
        let o = standardised(&self.cfg.obs_norm, &batch.obs[..b * od], &mut self.norm_obs);
        let out = self.actor.forward(o, b, &mut self.tape, Par::Seq);
        self.flags.clear();
        if self.cfg.demonstrations_only {
            self.flags.extend_from_slice(&batch.takeover[..b]);
        } else {
            self.flags.resize(b, 1.0);
        }
        self.dout.clear();
        self.dout.resize(b * 2 * ad, 0.0);
        let actions = &batch.actions[..b * ad];
        let (loss, rows) = match self.cfg.loss {
            BcLoss::Mse => bc_term(1.0, out, actions, &self.flags, ad, &mut self.dout),
            BcLoss::Nll => bc_nll_term(1.0, out, actions, &self.flags, ad, &mut self.dout),
        };
        if rows > 0 {
            self.actor.backward(o, b, &mut self.tape, &self.dout, Some(&mut self.grad), None, Par::Seq);
            self.opt.step(&mut self.actor, &self.grad);
        }
        self.updates += 1;
        BcStats { loss, rows }
    }

    /// Write the learner (actor, optimiser) to `path`.
    pub fn save(&self, path: &Path) -> Result<(), AlgoError> {
        let mut f = TensorFile::default();
        f.meta.insert("format".into(), BC_FORMAT.into());
        f.set_meta_json("config", &self.cfg);
        f.set_meta_json("updates", &self.updates);
        f.put_mlp("actor", &self.actor);
        f.put_mlp("actor.adam_m", &self.opt.m);
        f.put_mlp("actor.adam_v", &self.opt.v);
        f.set_meta_json("actor.adam_t", &self.opt.t);
        f.write(path).map_err(|e| format!("{}: {}", e.path, e.why).into())
    }

    /// Read a learner written by [`Bc::save`]; it continues exactly where it stopped.
    pub fn load(path: &Path) -> Result<Self, AlgoError> {
        let err = |why: String| -> AlgoError { format!("{}: {why}", path.display()).into() };
        let f = TensorFile::read(path).map_err(|e| err(e.why))?;
        match f.meta.get("format") {
            Some(s) if s == BC_FORMAT => {}
            other => return Err(err(format!("format {other:?}, expected {BC_FORMAT:?}"))),
        }
        let mut p = Bc::new(f.meta_json("config").map_err(err)?)?;
        (|| -> Result<(), String> {
            f.get_mlp("actor", &mut p.actor)?;
            f.get_mlp("actor.adam_m", &mut p.opt.m)?;
            f.get_mlp("actor.adam_v", &mut p.opt.v)?;
            p.opt.t = f.meta_json("actor.adam_t")?;
            p.updates = f.meta_json("updates")?;
            Ok(())
        })()
        .map_err(err)?;
        if !p.actor.is_finite() {
            return Err(err("non-finite parameters".into()));
        }
        Ok(p)
    }
}

impl Algorithm for Bc {
    const NAME: &'static str = "bc";
    type Config = BcLearnerConfig;
    type Stats = BcStats;

    /// The run's shapes, hidden widths, learning rate, seed and standardisation.
    fn base_config(ctx: &LearnerContext) -> BcLearnerConfig {
        BcLearnerConfig {
            obs_dim: ctx.obs_dim,
            act_dim: ctx.act_dim,
            hidden: ctx.hidden.clone(),
            lr: ctx.lr,
            seed: ctx.seed,
            obs_norm: ctx.obs_norm.clone(),
            ..BcLearnerConfig::default()
        }
    }

    fn build(cfg: BcLearnerConfig) -> Result<Self, AlgoError> {
        Bc::new(cfg)
    }

    fn config(&self) -> &BcLearnerConfig {
        &self.cfg
    }

    fn save(&self, path: &Path) -> Result<(), AlgoError> {
        Bc::save(self, path)
    }

    fn load(path: &Path) -> Result<Self, AlgoError> {
        Bc::load(path)
    }
}

impl Policy for Bc {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.cfg.act_dim
    }

    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        let o = standardised(&self.cfg.obs_norm, obs, &mut self.norm_obs);
        let out = self.actor.forward(o, 1, &mut self.tape, Par::Seq);
        act_from(out, deterministic, rng, action);
    }

    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        let o = standardised(&self.cfg.obs_norm, obs, &mut self.norm_obs);
        let out = self.actor.forward(o, 1, &mut self.tape, Par::Seq);
        log_prob_of(out, action)
    }

    fn deterministic_net(&self) -> Option<Mlp> {
        Some(self.policy_net())
    }
}

impl OffPolicy for Bc {
    fn update(&mut self, batch: &Batch) -> BcStats {
        Bc::update(self, batch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::dataset::{Dataset, DatasetRow};
    use crate::envs::Pendulum;
    use crate::runner::offline::{train, OfflineConfig};
    use rail_sim::Env;

    /// A known, continuous Pendulum controller: torque `-2 sin(theta) - 0.5 omega`
    /// (saturated), as the normalised action `torque / 2`.
    fn teacher(obs: &[f32]) -> f32 {
        let (s, w) = (obs[1], obs[2]);
        (-(2.0 * s + 0.5 * w) / 2.0).clamp(-1.0, 1.0)
    }

    fn record(episodes: u64) -> Dataset {
        let mut env = Pendulum::new();
        let mut d = Dataset::new(3, 1);
        let (mut obs, mut next) = ([0.0f32; 3], [0.0f32; 3]);
        for e in 0..episodes {
            env.reset(e, &mut obs);
            loop {
                let a = [teacher(&obs)];
                let out = env.step(&a, &mut next);
                d.push(DatasetRow {
                    obs: obs.to_vec(),
                    action: a.to_vec(),
                    agent_action: None,
                    reward: out.reward,
                    cost: 0.0,
                    next_obs: next.to_vec(),
                    terminated: out.terminated,
                    truncated: out.truncated,
                    takeover: true,
                })
                .unwrap();
                obs = next;
                if out.done() {
                    break;
                }
            }
        }
        d
    }

    #[test]
    fn bc_recovers_a_known_controller_on_pendulum() {
        let data = record(20);
        for loss in [BcLoss::Nll, BcLoss::Mse] {
            let cfg =
                BcLearnerConfig { obs_dim: 3, act_dim: 1, hidden: vec![64, 64], loss, seed: 1, ..Default::default() };
            let mut bc = Bc::new(cfg).unwrap();
            let oc = OfflineConfig { updates: 3_000, batch_size: 128, seed: 2 };
            train(&mut bc, &data, &oc, |_, _| {}).unwrap();
            // Its deterministic action against the teacher's on fresh states, and the
            // return of both on new episodes.
            let mut env = Pendulum::new();
            let (mut obs, mut next) = ([0.0f32; 3], [0.0f32; 3]);
            let mut rng = rng_for(0, 0);
            let (mut err, mut n, mut ret_bc, mut ret_teacher) = (0.0f32, 0, 0.0f32, 0.0f32);
            for e in 100..105 {
                env.reset(e, &mut obs);
                loop {
                    let mut a = [0.0f32];
                    bc.act(&obs, true, &mut rng, &mut a);
                    err += (a[0] - teacher(&obs)).abs();
                    n += 1;
                    let out = env.step(&a, &mut next);
                    ret_bc += out.reward;
                    obs = next;
                    if out.done() {
                        break;
                    }
                }
                env.reset(e, &mut obs);
                loop {
                    let out = env.step(&[teacher(&obs)], &mut next);
                    ret_teacher += out.reward;
                    obs = next;
                    if out.done() {
                        break;
                    }
                }
            }
            let mae = err / n as f32;
            assert!(mae < 0.08, "{loss:?}: mean |a - teacher| {mae}");
            assert!(ret_bc > ret_teacher * 1.1 - 50.0, "{loss:?}: return {ret_bc} vs the teacher's {ret_teacher}");
        }
    }

    #[test]
    fn only_demonstrations_train_when_asked_and_save_load_continue_exactly() {
        let data = record(2);
        let cfg = BcLearnerConfig {
            obs_dim: 3,
            act_dim: 1,
            hidden: vec![8],
            demonstrations_only: true,
            ..Default::default()
        };
        let mut bc = Bc::new(cfg).unwrap();
        let mut batch = Batch::default();
        data.fill(&[0, 1, 2], &mut batch);
        batch.takeover.iter_mut().for_each(|t| *t = 0.0);
        let before = bc.actor.clone();
        let s = bc.update(&batch);
        assert_eq!((s.rows, s.loss), (0, 0.0));
        assert_eq!(bc.actor, before, "no demonstration, no step");
        batch.takeover[1] = 1.0;
        assert_eq!(bc.update(&batch).rows, 1);
        let dir = std::env::temp_dir().join(format!("rail-bc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bc.safetensors");
        bc.save(&p).unwrap();
        let mut back = Bc::load(&p).unwrap();
        assert_eq!(bc.update(&batch), back.update(&batch));
        assert_eq!(bc.actor, back.actor);
        std::fs::remove_dir_all(&dir).ok();
        let e = Bc::new(BcLearnerConfig { lr: 0.0, ..Default::default() }).unwrap_err().to_string();
        assert!(e.contains("`lr`"), "{e}");
    }
}
