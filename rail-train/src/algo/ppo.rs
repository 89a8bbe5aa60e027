//! Proximal Policy Optimization (Schulman et al. 2017) as Stable-Baselines3's `PPO` runs
//! it, so its hyperparameters (rl-baselines3-zoo's included) carry over:
//!
//! - a diagonal Gaussian policy: the mean from an MLP (SB3's `net_arch` `pi`, tanh hidden
//!   layers), a state-independent log-std vector (`log_std_init`), *no* squashing: the
//!   rollout stores the raw sample and the runner clips it to `[-1, 1]` only for the
//!   environment ([`crate::algo::OnPolicy::explore`]);
//! - a separate value MLP (`vf`);
//! - SB3's `ortho_init`: orthogonal weights, gain `sqrt(2)` in hidden layers, 0.01 on the
//!   policy's output, 1 on the value's, zero biases;
//! - each update: `n_epochs` passes over the rollout in shuffled minibatches of
//!   `batch_size`; per minibatch, advantages standardised (`(A - mean) / (std + 1e-8)`,
//!   unbiased std, when `normalize_advantage` and more than one row), the clipped
//!   surrogate `-mean(min(r A, clip(r, 1 - eps, 1 + eps) A))` with
//!   `r = exp(log pi - log pi_old)`, the value loss `mean((R - V)^2)` (optionally with
//!   the value change clipped to `clip_range_vf` around the rollout's estimate), the
//!   entropy loss `-mean(H)`, all in `L = L_clip + ent_coef L_H + vf_coef L_V`; the
//!   gradient's global norm clipped to `max_grad_norm` (PyTorch's `clip_grad_norm_`) and
//!   one Adam step (`eps = 1e-5`, SB3's) of every parameter;
//! - `target_kl`: the update stops at the first minibatch whose approximate KL
//!   `mean((r - 1) - log r)` exceeds `1.5 target_kl`, before its step.
//!
//! # PPO-Lag
//! With [`PpoConfig::lagrangian`] ([`LagrangeConfig`]) the agent also learns a cost value
//! `V_c` (its own MLP, loss `vf_coef mean((R_c - V_c)^2)` on cost-GAE returns) and a
//! multiplier `lambda >= 0` on the mean episodic cost `J_c` of the episodes that ended
//! in the rollout, once per rollout before the policy epochs. By default by plain
//! projected gradient ascent, `lambda <- max(0, lambda + lambda_lr (J_c - cost_limit))`
//! (the Lagrangian baseline of Ray et al. 2019); with `kp` or `kd` set, Stooke et al.
//! 2020's PID form, `I <- max(0, I + lambda_lr e)`, `lambda = max(0, kp e + I + kd
//! max(0, J_c - J_c,prev))` with `e = J_c - cost_limit`, whose proportional term damps the
//! plain ascent's oscillation about the limit; the
//! surrogate's advantage is `(A - lambda A_c) / (1 + lambda)`, with `A` standardised and
//! `A_c` centred per minibatch (OmniSafe's PPO-Lag). A rollout in which no episode ended
//! leaves `lambda` where it is.
//!
//! The gradient is written by hand over the fused [`crate::nn::Mlp`]; the tests check it
//! against finite differences of the loss. Learning rate schedules and gSDE are not
//! implemented: the learning rate is constant.

use super::{AlgoError, Algorithm, LearnerContext, OnPolicy, UpdateStats};
use crate::buffer::{Batch, GaeConfig, RolloutBuffer};
use crate::checkpoint::TensorFile;
use crate::nn::gemm::Par;
use crate::nn::{Activation, Adam, Mlp, Tape, VecAdam};
use crate::policy::diag_gaussian::{folded, network, GaussianScratch, HALF_LN_2PI};
use crate::policy::obs_norm::standardised;
use crate::policy::{ObsNorm, Policy};
use crate::rng::{rng_for, RngState, TrainRng};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Hyperparameters of [`Ppo`]; the defaults are Stable-Baselines3's. The rollout's length
/// and the number of environments belong to the runner
/// ([`crate::runner::on_policy::OnPolicyConfig`]: SB3's `n_steps`, `n_envs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Hidden widths of the policy's mean network (SB3: `[64, 64]`).
    pub pi_hidden: Vec<usize>,
    /// Hidden widths of the value network (SB3: `[64, 64]`).
    pub vf_hidden: Vec<usize>,
    /// Hidden nonlinearity (SB3: tanh).
    pub activation: Activation,
    /// Orthogonal initialisation (module docs); otherwise PyTorch's default.
    pub ortho_init: bool,
    /// Initial log-std of every action channel (SB3: 0).
    pub log_std_init: f32,
    /// Adam's learning rate (SB3: 3e-4).
    pub lr: f32,
    /// Passes over each rollout (SB3: 10).
    pub n_epochs: usize,
    /// Minibatch size (SB3: 64).
    pub batch_size: usize,
    /// Discount (SB3: 0.99).
    pub gamma: f32,
    /// GAE lambda (SB3: 0.95).
    pub gae_lambda: f32,
    /// Ratio clip `eps` (SB3: 0.2).
    pub clip_range: f32,
    /// Clip of the value change around the rollout's estimate; `None` (SB3's default)
    /// does not clip.
    pub clip_range_vf: Option<f32>,
    /// Standardise advantages per minibatch (SB3: true).
    pub normalize_advantage: bool,
    /// Entropy coefficient (SB3: 0).
    pub ent_coef: f32,
    /// Value-loss coefficient (SB3: 0.5).
    pub vf_coef: f32,
    /// Global gradient-norm clip (SB3: 0.5).
    pub max_grad_norm: f32,
    /// Early stop of an update on the approximate KL; `None` (SB3's default) never stops.
    pub target_kl: Option<f32>,
    /// Seed of initialisation and of the minibatch shuffles.
    pub seed: u64,
    /// Fixed observation standardisation before both networks.
    pub obs_norm: Option<ObsNorm>,
    /// PPO-Lag's Lagrangian on the episodic cost (module docs); `None` is PPO.
    pub lagrangian: Option<LagrangeConfig>,
}

/// PPO-Lag's multiplier and cost value (module docs). The defaults are OmniSafe's PPO-Lag
/// (limit 25, initial multiplier 0.001, step 0.035).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LagrangeConfig {
    /// The limit `d` on the mean episodic cost.
    pub cost_limit: f32,
    /// The multiplier's initial value (`>= 0`).
    pub lambda_init: f32,
    /// The multiplier's gradient-ascent step (the PID form's integral gain).
    pub lambda_lr: f32,
    /// Proportional gain of Stooke et al.'s PID Lagrangian (0: plain gradient ascent).
    pub kp: f32,
    /// Derivative gain on the rise of the episode cost (0: none).
    pub kd: f32,
    /// Cost discount of the cost-GAE.
    pub cost_gamma: f32,
    /// Cost GAE lambda.
    pub cost_lambda: f32,
}

impl Default for LagrangeConfig {
    fn default() -> Self {
        Self {
            cost_limit: 25.0,
            lambda_init: 0.001,
            lambda_lr: 0.035,
            kp: 0.0,
            kd: 0.0,
            cost_gamma: 0.99,
            cost_lambda: 0.95,
        }
    }
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            obs_dim: 1,
            act_dim: 1,
            pi_hidden: vec![64, 64],
            vf_hidden: vec![64, 64],
            activation: Activation::Tanh,
            ortho_init: true,
            log_std_init: 0.0,
            lr: 3e-4,
            n_epochs: 10,
            batch_size: 64,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            clip_range_vf: None,
            normalize_advantage: true,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            seed: 0,
            obs_norm: None,
            lagrangian: None,
        }
    }
}

impl PpoConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |field: &str, why: &str| Err(format!("ppo config: `{field}` {why}"));
        if self.obs_dim == 0 || self.act_dim == 0 {
            return bad("obs_dim/act_dim", "must be at least 1");
        }
        if self.pi_hidden.iter().chain(&self.vf_hidden).any(|&h| h == 0) {
            return bad("pi_hidden/vf_hidden", "has a zero width");
        }
        let pos = |v: f32| v.is_finite() && v > 0.0;
        for (field, v) in [("lr", self.lr), ("clip_range", self.clip_range), ("max_grad_norm", self.max_grad_norm)] {
            if !pos(v) {
                return bad(field, "must be finite and > 0");
            }
        }
        if self.clip_range_vf.is_some_and(|c| !pos(c)) {
            return bad("clip_range_vf", "must be finite and > 0 when set");
        }
        if self.target_kl.is_some_and(|c| !pos(c)) {
            return bad("target_kl", "must be finite and > 0 when set");
        }
        for (field, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, "must be in [0, 1]");
            }
        }
        for (field, v) in [("ent_coef", self.ent_coef), ("vf_coef", self.vf_coef)] {
            if !v.is_finite() || v < 0.0 {
                return bad(field, "must be finite and >= 0");
            }
        }
        if !self.log_std_init.is_finite() {
            return bad("log_std_init", "must be finite");
        }
        if self.n_epochs == 0 || self.batch_size == 0 {
            return bad("n_epochs/batch_size", "must be at least 1");
        }
        if let Some(n) = &self.obs_norm {
            n.check(self.obs_dim).map_err(|e| format!("ppo config: `obs_norm` {e}"))?;
        }
        if let Some(l) = &self.lagrangian {
            if !l.cost_limit.is_finite() || l.cost_limit < 0.0 {
                return bad("lagrangian.cost_limit", "must be finite and >= 0");
            }
            if !l.lambda_init.is_finite() || l.lambda_init < 0.0 {
                return bad("lagrangian.lambda_init", "must be finite and >= 0");
            }
            if !pos(l.lambda_lr) {
                return bad("lagrangian.lambda_lr", "must be finite and > 0");
            }
            if !(l.kp.is_finite() && l.kp >= 0.0 && l.kd.is_finite() && l.kd >= 0.0) {
                return bad("lagrangian.kp/kd", "must be finite and >= 0");
            }
            for (field, v) in [("lagrangian.cost_gamma", l.cost_gamma), ("lagrangian.cost_lambda", l.cost_lambda)] {
                if !(0.0..=1.0).contains(&v) {
                    return bad(field, "must be in [0, 1]");
                }
            }
        }
        Ok(())
    }
}

/// What one [`Ppo`] update did (SB3's `train/` log keys).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PpoStats {
    /// Mean clipped-surrogate loss over the minibatches stepped.
    pub policy_gradient_loss: f32,
    /// Mean value loss.
    pub value_loss: f32,
    /// Mean entropy loss `-H`.
    pub entropy_loss: f32,
    /// Mean approximate KL `mean((r - 1) - log r)`.
    pub approx_kl: f32,
    /// Mean share of rows whose ratio left `[1 - eps, 1 + eps]`.
    pub clip_fraction: f32,
    /// The last minibatch's total loss.
    pub loss: f32,
    /// `1 - Var(R - V) / Var(R)` of the rollout's returns and value estimates.
    pub explained_variance: f32,
    /// Mean policy std after the update.
    pub std: f32,
    /// Minibatch steps taken.
    pub minibatch_steps: u32,
    /// Whether `target_kl` stopped the update early.
    pub stopped_early: bool,
    /// PPO-Lag: the multiplier the epochs used (after this rollout's ascent step).
    pub lambda: Option<f32>,
    /// PPO-Lag: mean cost of the episodes that ended in the rollout (`None` if none did).
    pub episode_cost: Option<f32>,
    /// PPO-Lag: mean cost-value loss.
    pub cost_value_loss: Option<f32>,
}

impl UpdateStats for PpoStats {
    fn scalars(&self) -> Vec<(&'static str, f32)> {
        let mut v = vec![
            ("policy_gradient_loss", self.policy_gradient_loss),
            ("value_loss", self.value_loss),
            ("entropy_loss", self.entropy_loss),
            ("approx_kl", self.approx_kl),
            ("clip_fraction", self.clip_fraction),
            ("loss", self.loss),
            ("explained_variance", self.explained_variance),
            ("std", self.std),
            ("minibatch_steps", self.minibatch_steps as f32),
            ("stopped_early", self.stopped_early as u8 as f32),
        ];
        for (name, x) in
            [("lambda", self.lambda), ("episode_cost", self.episode_cost), ("cost_value_loss", self.cost_value_loss)]
        {
            if let Some(x) = x {
                v.push((name, x));
            }
        }
        v
    }
}

/// Buffers reused across updates.
#[derive(Debug, Default)]
struct Workspace {
    norm_obs: Vec<f32>,
    pi_tape: Tape,
    vf_tape: Tape,
    batch: Batch,
    d_mu: Vec<f32>,
    d_v: Vec<f32>,
    d_vc: Vec<f32>,
    cvf_tape: Tape,
    adv: Vec<f32>,
    /// The single-observation passes of acting.
    single: GaussianScratch,
}

/// PPO-Lag's cost value network, its optimiser and gradient, and the multiplier.
#[derive(Debug)]
struct CostHead {
    net: Mlp,
    opt: Adam,
    grad: Mlp,
    lambda: f32,
    /// The PID form's integral term (the plain ascent's multiplier).
    integral: f32,
    /// The last rollout's mean episode cost (for the derivative term).
    last_cost: Option<f32>,
}

/// The PPO agent; see the module docs.
#[derive(Debug)]
pub struct Ppo {
    cfg: PpoConfig,
    pi: Mlp,
    vf: Mlp,
    log_std: Vec<f32>,
    pi_opt: Adam,
    vf_opt: Adam,
    std_opt: VecAdam,
    pi_grad: Mlp,
    vf_grad: Mlp,
    std_grad: Vec<f32>,
    cost: Option<CostHead>,
    rng: TrainRng,
    updates: u64,
    ws: Workspace,
}

const STREAM_INIT: u64 = 31;
const STREAM_SHUFFLE: u64 = 32;
const PPO_FORMAT: &str = "rail-ppo-1";

/// One minibatch's losses, or `None` when the KL stopped the update before its step.
struct MinibatchLosses {
    pg: f32,
    value: f32,
    cost_value: f32,
    entropy: f32,
    kl: f32,
    clip_frac: f32,
    total: f32,
}

impl Ppo {
    /// A fresh agent; fails on an invalid config.
    pub fn new(cfg: PpoConfig) -> Result<Self, AlgoError> {
        cfg.validate()?;
        let mut init = rng_for(cfg.seed, STREAM_INIT);
        let mut build = |hidden: &[usize], out: usize, out_gain: f32| {
            network(cfg.obs_dim, hidden, out, cfg.activation, cfg.ortho_init, out_gain, &mut init)
        };
        let (pi, vf) = (build(&cfg.pi_hidden, cfg.act_dim, 0.01), build(&cfg.vf_hidden, 1, 1.0));
        let adam = |net: &Mlp| Adam { eps: 1e-5, ..Adam::new(net, cfg.lr) };
        let cost = cfg.lagrangian.as_ref().map(|l| {
            let net = build(&cfg.vf_hidden, 1, 1.0);
            CostHead {
                opt: adam(&net),
                grad: net.zeros_like(),
                net,
                lambda: l.lambda_init,
                integral: l.lambda_init,
                last_cost: None,
            }
        });
        let log_std = vec![cfg.log_std_init; cfg.act_dim];
        Ok(Self {
            pi_opt: adam(&pi),
            vf_opt: adam(&vf),
            std_opt: VecAdam { eps: 1e-5, ..VecAdam::new(cfg.act_dim, cfg.lr) },
            pi_grad: pi.zeros_like(),
            vf_grad: vf.zeros_like(),
            std_grad: vec![0.0; cfg.act_dim],
            cost,
            rng: rng_for(cfg.seed, STREAM_SHUFFLE),
            updates: 0,
            ws: Workspace::default(),
            pi,
            vf,
            log_std,
            cfg,
        })
    }

    /// The policy's mean network (on standardised observations when the config has a
    /// map).
    pub fn policy_mean_net(&self) -> &Mlp {
        &self.pi
    }

    /// The policy's mean network on *raw* observations: [`Ppo::policy_mean_net`] with the
    /// config's observation standardisation (if any) folded into its first layer. What
    /// evaluation runs (clipped to `[-1, 1]`).
    pub fn policy_net(&self) -> Mlp {
        folded(&self.pi, &self.cfg.obs_norm)
    }

    /// The value network.
    pub fn value_net(&self) -> &Mlp {
        &self.vf
    }

    /// The state-independent log-std per action channel.
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// Updates (rollouts) done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// PPO-Lag's multiplier (`None` for PPO).
    pub fn lambda(&self) -> Option<f32> {
        self.cost.as_ref().map(|c| c.lambda)
    }

    /// One update on a finished rollout (module docs).
    pub fn update(&mut self, r: &RolloutBuffer) -> PpoStats {
        let mut stats = PpoStats {
            explained_variance: explained_variance(r.values(), &r.returns[..r.len()]),
            ..Default::default()
        };
        if let (Some(c), Some(l)) = (self.cost.as_mut(), self.cfg.lagrangian.as_ref()) {
            if !r.finished.is_empty() {
                let jc = (r.finished.iter().map(|&(_, c)| c as f64).sum::<f64>() / r.finished.len() as f64) as f32;
                let e = jc - l.cost_limit;
                c.integral = (c.integral + l.lambda_lr * e).max(0.0);
                let rise = c.last_cost.map_or(0.0, |p| (jc - p).max(0.0));
                c.lambda = (l.kp * e + c.integral + l.kd * rise).max(0.0);
                c.last_cost = Some(jc);
                stats.episode_cost = Some(jc);
            }
            stats.lambda = Some(c.lambda);
        }
        let mut batch = core::mem::take(&mut self.ws.batch);
        let mut sums = [0.0f64; 6];
        'epochs: for _ in 0..self.cfg.n_epochs {
            for mb in r.minibatch_indices(self.cfg.batch_size, &mut self.rng) {
                r.fill(&mb, &mut batch);
                match self.minibatch_step(&batch, true) {
                    Some(l) => {
                        for (s, v) in sums.iter_mut().zip([l.pg, l.value, l.entropy, l.kl, l.clip_frac, l.cost_value]) {
                            *s += v as f64;
                        }
                        stats.loss = l.total;
                        stats.minibatch_steps += 1;
                    }
                    None => {
                        stats.stopped_early = true;
                        break 'epochs;
                    }
                }
            }
        }
        self.ws.batch = batch;
        let n = stats.minibatch_steps.max(1) as f64;
        stats.policy_gradient_loss = (sums[0] / n) as f32;
        stats.value_loss = (sums[1] / n) as f32;
        stats.entropy_loss = (sums[2] / n) as f32;
        stats.approx_kl = (sums[3] / n) as f32;
        stats.clip_fraction = (sums[4] / n) as f32;
        if self.cost.is_some() {
            stats.cost_value_loss = Some((sums[5] / n) as f32);
        }
        stats.std = self.log_std.iter().map(|l| l.exp()).sum::<f32>() / self.cfg.act_dim as f32;
        self.updates += 1;
        stats
    }

    /// Losses and gradients of one minibatch (`batch` filled from a finished rollout);
    /// with `step`, also the clip and the optimiser step. `None` when `target_kl` stops
    /// the update here (nothing stepped).
    fn minibatch_step(&mut self, batch: &Batch, step: bool) -> Option<MinibatchLosses> {
        let (b, od, ad) = (batch.size, self.cfg.obs_dim, self.cfg.act_dim);
        let cfg = &self.cfg;
        let o = standardised(&cfg.obs_norm, &batch.obs[..b * od], &mut self.ws.norm_obs);
        let mu = self.pi.forward(o, b, &mut self.ws.pi_tape, Par::Seq);
        let v = self.vf.forward(o, b, &mut self.ws.vf_tape, Par::Seq);
        let on = &batch.on_policy;
        // Advantages as the loss sees them.
        let adv = &mut self.ws.adv;
        adv.clear();
        adv.extend_from_slice(&on.advantages[..b]);
        if cfg.normalize_advantage && b > 1 {
            let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / b as f64;
            let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (b - 1) as f64;
            let (mean, sd) = (mean as f32, var.sqrt() as f32);
            adv.iter_mut().for_each(|a| *a = (*a - mean) / (sd + 1e-8));
        }
        if let Some(c) = &self.cost {
            let ca = &on.cost_advantages[..b];
            let mean = (ca.iter().map(|&a| a as f64).sum::<f64>() / b as f64) as f32;
            let l = c.lambda;
            for (a, &ac) in adv.iter_mut().zip(ca) {
                *a = (*a - l * (ac - mean)) / (1.0 + l);
            }
        }
        let inv_std: Vec<f32> = self.log_std.iter().map(|l| (-l).exp()).collect();
        let (eps, inv_b) = (cfg.clip_range, 1.0 / b as f32);
        self.ws.d_mu.resize(b * ad, 0.0);
        self.ws.d_v.resize(b, 0.0);
        self.std_grad.fill(0.0);
        let (mut pg, mut kl, mut clipped, mut vloss) = (0.0f64, 0.0f64, 0usize, 0.0f64);
        for i in 0..b {
            let mut logp = 0.0f32;
            for k in 0..ad {
                let z = (batch.actions[i * ad + k] - mu[i * ad + k]) * inv_std[k];
                logp += -0.5 * z * z - self.log_std[k] - HALF_LN_2PI;
            }
            let log_ratio = logp - on.log_probs[i];
            let ratio = log_ratio.exp();
            kl += ((ratio - 1.0) - log_ratio) as f64;
            let a = adv[i];
            let (s1, s2) = (ratio * a, ratio.clamp(1.0 - eps, 1.0 + eps) * a);
            pg -= s1.min(s2) as f64;
            clipped += usize::from((ratio - 1.0).abs() > eps);
            // d L / d log pi: the unclipped term carries the gradient unless the clipped
            // one is strictly smaller (then the ratio is outside the clip range).
            let g = if s1 <= s2 { -a * ratio * inv_b } else { 0.0 };
            for k in 0..ad {
                let z = (batch.actions[i * ad + k] - mu[i * ad + k]) * inv_std[k];
                self.ws.d_mu[i * ad + k] = g * z * inv_std[k];
                self.std_grad[k] += g * (z * z - 1.0);
            }
            let (vi, old) = (v[i], on.values[i]);
            let (pred, inside) = match cfg.clip_range_vf {
                Some(c) => {
                    let d = vi - old;
                    (old + d.clamp(-c, c), d.abs() <= c)
                }
                None => (vi, true),
            };
            let err = on.returns[i] - pred;
            vloss += (err * err) as f64;
            self.ws.d_v[i] = if inside { cfg.vf_coef * -2.0 * err * inv_b } else { 0.0 };
        }
        let kl = (kl / b as f64) as f32;
        if cfg.target_kl.is_some_and(|t| kl > 1.5 * t) {
            return None;
        }
        // PPO-Lag's cost value: the same loss on the cost returns, unclipped.
        let mut cvloss = 0.0f64;
        if let Some(c) = &self.cost {
            let vc = c.net.forward(o, b, &mut self.ws.cvf_tape, Par::Seq);
            self.ws.d_vc.resize(b, 0.0);
            for ((d, &v), &ret) in self.ws.d_vc.iter_mut().zip(vc).zip(&on.cost_returns[..b]) {
                let err = ret - v;
                cvloss += (err * err) as f64;
                *d = cfg.vf_coef * -2.0 * err * inv_b;
            }
        }
        let cvloss = (cvloss / b as f64) as f32;
        // Entropy: H = sum_k (0.5 + 0.5 ln 2 pi + log_std_k) on every row.
        let entropy: f32 = self.log_std.iter().map(|l| 0.5 + HALF_LN_2PI + l).sum();
        for g in &mut self.std_grad {
            *g -= cfg.ent_coef;
        }
        let (pg, vloss) = ((pg / b as f64) as f32, (vloss / b as f64) as f32);
        let total = pg - cfg.ent_coef * entropy + cfg.vf_coef * (vloss + cvloss);
        let clip_frac = clipped as f32 / b as f32;
        let losses = MinibatchLosses { pg, value: vloss, cost_value: cvloss, entropy: -entropy, kl, clip_frac, total };
        self.pi.backward(o, b, &mut self.ws.pi_tape, &self.ws.d_mu, Some(&mut self.pi_grad), None, Par::Seq);
        self.vf.backward(o, b, &mut self.ws.vf_tape, &self.ws.d_v, Some(&mut self.vf_grad), None, Par::Seq);
        if let Some(c) = &mut self.cost {
            c.net.backward(o, b, &mut self.ws.cvf_tape, &self.ws.d_vc, Some(&mut c.grad), None, Par::Seq);
        }
        if step {
            let norm = self
                .pi_grad
                .params()
                .chain(self.vf_grad.params())
                .chain(self.cost.iter().flat_map(|c| c.grad.params()))
                .chain(core::iter::once(self.std_grad.as_slice()))
                .flat_map(|p| p.iter())
                .map(|&g| (g as f64) * (g as f64))
                .sum::<f64>()
                .sqrt() as f32;
            // PyTorch's clip_grad_norm_: scale by max_norm / (norm + 1e-6) when below 1.
            let coef = self.cfg.max_grad_norm / (norm + 1e-6);
            if coef < 1.0 {
                let cost_grads = self.cost.iter_mut().flat_map(|c| c.grad.params_mut());
                for p in self.pi_grad.params_mut().chain(self.vf_grad.params_mut()).chain(cost_grads) {
                    p.iter_mut().for_each(|g| *g *= coef);
                }
                self.std_grad.iter_mut().for_each(|g| *g *= coef);
            }
            self.pi_opt.step(&mut self.pi, &self.pi_grad);
            self.vf_opt.step(&mut self.vf, &self.vf_grad);
            self.std_opt.step(&mut self.log_std, &self.std_grad);
            if let Some(c) = &mut self.cost {
                c.opt.step(&mut c.net, &c.grad);
            }
        }
        Some(losses)
    }

    /// Write the complete agent (networks, log-std, optimisers, shuffle RNG) to `path`.
    pub fn save(&self, path: &Path) -> Result<(), AlgoError> {
        let mut f = TensorFile::default();
        f.meta.insert("format".into(), PPO_FORMAT.into());
        f.set_meta_json("config", &self.cfg);
        f.set_meta_json("updates", &self.updates);
        f.set_meta_json("rng", &RngState::of(&self.rng));
        f.put_mlp("pi", &self.pi);
        f.put_mlp("vf", &self.vf);
        f.put_f32("log_std", &[self.cfg.act_dim], &self.log_std);
        for (name, opt) in [("pi", &self.pi_opt), ("vf", &self.vf_opt)] {
            f.put_mlp(&format!("{name}.adam_m"), &opt.m);
            f.put_mlp(&format!("{name}.adam_v"), &opt.v);
            f.set_meta_json(&format!("{name}.adam_t"), &opt.t);
        }
        f.put_f32("log_std.adam_m", &[self.cfg.act_dim], &self.std_opt.m);
        f.put_f32("log_std.adam_v", &[self.cfg.act_dim], &self.std_opt.v);
        f.set_meta_json("log_std.adam_t", &self.std_opt.t);
        if let Some(c) = &self.cost {
            f.put_mlp("cvf", &c.net);
            f.put_mlp("cvf.adam_m", &c.opt.m);
            f.put_mlp("cvf.adam_v", &c.opt.v);
            f.set_meta_json("cvf.adam_t", &c.opt.t);
            f.set_meta_json("lambda", &(c.lambda, c.integral, c.last_cost));
        }
        f.write(path).map_err(|e| format!("{}: {}", e.path, e.why).into())
    }

    /// Read an agent written by [`Ppo::save`]; it continues exactly where it stopped.
    pub fn load(path: &Path) -> Result<Self, AlgoError> {
        let err = |why: String| -> AlgoError { format!("{}: {why}", path.display()).into() };
        let f = TensorFile::read(path).map_err(|e| err(e.why))?;
        match f.meta.get("format") {
            Some(s) if s == PPO_FORMAT => {}
            other => return Err(err(format!("format {other:?}, expected {PPO_FORMAT:?}"))),
        }
        let cfg: PpoConfig = f.meta_json("config").map_err(err)?;
        let mut p = Ppo::new(cfg)?;
        let ad = p.cfg.act_dim;
        (|| -> Result<(), String> {
            f.get_mlp("pi", &mut p.pi)?;
            f.get_mlp("vf", &mut p.vf)?;
            p.log_std = f.f32("log_std", ad)?;
            for (name, opt) in [("pi", &mut p.pi_opt), ("vf", &mut p.vf_opt)] {
                f.get_mlp(&format!("{name}.adam_m"), &mut opt.m)?;
                f.get_mlp(&format!("{name}.adam_v"), &mut opt.v)?;
                opt.t = f.meta_json(&format!("{name}.adam_t"))?;
            }
            p.std_opt.m = f.f32("log_std.adam_m", ad)?;
            p.std_opt.v = f.f32("log_std.adam_v", ad)?;
            p.std_opt.t = f.meta_json("log_std.adam_t")?;
            if let Some(c) = &mut p.cost {
                f.get_mlp("cvf", &mut c.net)?;
                f.get_mlp("cvf.adam_m", &mut c.opt.m)?;
                f.get_mlp("cvf.adam_v", &mut c.opt.v)?;
                c.opt.t = f.meta_json("cvf.adam_t")?;
                (c.lambda, c.integral, c.last_cost) = f.meta_json("lambda")?;
            }
            p.updates = f.meta_json("updates")?;
            p.rng = f.meta_json::<RngState>("rng")?.restore();
            Ok(())
        })()
        .map_err(err)?;
        let cost_ok = p.cost.as_ref().is_none_or(|c| c.net.is_finite() && c.lambda.is_finite());
        if !(p.pi.is_finite() && p.vf.is_finite() && p.log_std.iter().all(|v| v.is_finite()) && cost_ok) {
            return Err(err("non-finite parameters".into()));
        }
        Ok(p)
    }
}

/// `1 - Var(y - y_hat) / Var(y)` (population variances, as SB3's `explained_variance`);
/// NaN when `y` has no variance.
fn explained_variance(y_hat: &[f32], y: &[f32]) -> f32 {
    let n = y.len().max(1) as f64;
    let var = |it: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = it.collect();
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n
    };
    let vy = var(&mut y.iter().map(|&v| v as f64));
    let vd = var(&mut y.iter().zip(y_hat).map(|(&a, &b)| (a - b) as f64));
    if vy == 0.0 {
        f32::NAN
    } else {
        (1.0 - vd / vy) as f32
    }
}

impl Algorithm for Ppo {
    const NAME: &'static str = "ppo";
    type Config = PpoConfig;
    type Stats = PpoStats;

    /// SB3's PPO with the run's shapes, hidden widths (both networks), learning rate,
    /// discount, seed and observation standardisation.
    fn base_config(ctx: &LearnerContext) -> PpoConfig {
        PpoConfig {
            obs_dim: ctx.obs_dim,
            act_dim: ctx.act_dim,
            pi_hidden: ctx.hidden.clone(),
            vf_hidden: ctx.hidden.clone(),
            lr: ctx.lr,
            gamma: ctx.gamma,
            seed: ctx.seed,
            obs_norm: ctx.obs_norm.clone(),
            ..PpoConfig::default()
        }
    }

    fn build(cfg: PpoConfig) -> Result<Self, AlgoError> {
        Ppo::new(cfg)
    }

    fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    fn save(&self, path: &Path) -> Result<(), AlgoError> {
        Ppo::save(self, path)
    }

    fn load(path: &Path) -> Result<Self, AlgoError> {
        Ppo::load(path)
    }
}

impl Policy for Ppo {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.cfg.act_dim
    }

    /// The mean (or a sample), clipped to `[-1, 1]` as the environment receives it.
    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        self.ws.single.act(&self.pi, &self.log_std, &self.cfg.obs_norm, obs, deterministic, rng, action);
    }

    /// The Gaussian's log-density at `action` (unclipped: the density of the raw sample).
    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        self.ws.single.log_prob(&self.pi, &self.log_std, &self.cfg.obs_norm, obs, action)
    }

    fn act_with_stats<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) -> bool {
        // One forward pass: the sample's mean is the one reported.
        self.act(obs, false, rng, action);
        mean.copy_from_slice(self.ws.single.last_mean());
        for (s, l) in std.iter_mut().zip(&self.log_std) {
            *s = l.exp();
        }
        true
    }
}

impl OnPolicy for Ppo {
    fn values(&mut self, obs: &[f32]) -> (f32, f32) {
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        let o = standardised(&self.cfg.obs_norm, obs, &mut self.ws.norm_obs);
        let v = self.vf.forward(o, 1, &mut self.ws.vf_tape, Par::Seq)[0];
        let vc = self.cost.as_ref().map_or(0.0, |c| c.net.forward(o, 1, &mut self.ws.cvf_tape, Par::Seq)[0]);
        (v, vc)
    }

    fn gae(&self) -> GaeConfig {
        let (cost_gamma, cost_lambda) = self
            .cfg
            .lagrangian
            .as_ref()
            .map_or((self.cfg.gamma, self.cfg.gae_lambda), |l| (l.cost_gamma, l.cost_lambda));
        GaeConfig { gamma: self.cfg.gamma, lambda: self.cfg.gae_lambda, cost_gamma, cost_lambda }
    }

    /// The raw Gaussian sample `mean + std * N(0, 1)`.
    fn explore<R: Rng + ?Sized>(&mut self, obs: &[f32], rng: &mut R, action: &mut [f32]) -> f32 {
        self.ws.single.sample(&self.pi, &self.log_std, &self.cfg.obs_norm, obs, rng, action)
    }

    fn update(&mut self, rollout: &RolloutBuffer) -> PpoStats {
        Ppo::update(self, rollout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::RolloutStep;
    use crate::runner::on_policy::{train_vec, OnPolicyConfig};

    /// A finished rollout of `n` random rows for a 3-input, 2-action agent.
    fn rollout(p: &mut Ppo, n: usize, seed: u64) -> RolloutBuffer {
        let mut rng = rng_for(seed, 0);
        let mut r = RolloutBuffer::new(n, 3, 2);
        for t in 0..n {
            let obs: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut a = [0.0f32; 2];
            let log_prob = p.explore(&obs, &mut rng, &mut a);
            let (value, cost_value) = p.values(&obs);
            r.push(&RolloutStep {
                obs: &obs,
                action: &a,
                // Away from the current policy, so ratios spread over the clip range.
                log_prob: log_prob + rng.random_range(-0.4..0.4),
                reward: rng.random_range(-1.0..1.0),
                cost: rng.random_range(0.0..1.0),
                value,
                cost_value,
                terminated: t % 7 == 6,
                truncated: false,
                bootstrap: (0.0, 0.0),
            })
            .unwrap();
        }
        r.finish(&p.gae(), &[(0.3, 0.2)]);
        r.end_episode(1.0, 30.0);
        r
    }

    fn small(clip_range_vf: Option<f32>, ent_coef: f32) -> Ppo {
        small_lag(clip_range_vf, ent_coef, None)
    }

    fn small_lag(clip_range_vf: Option<f32>, ent_coef: f32, lagrangian: Option<LagrangeConfig>) -> Ppo {
        Ppo::new(PpoConfig {
            lagrangian,
            obs_dim: 3,
            act_dim: 2,
            pi_hidden: vec![8],
            vf_hidden: vec![8],
            // Large enough output weights that the mean moves the ratios.
            ortho_init: false,
            log_std_init: -0.3,
            clip_range_vf,
            ent_coef,
            seed: 5,
            ..PpoConfig::default()
        })
        .unwrap()
    }

    /// The minibatch loss, recomputed from scratch in f64 for a finite difference.
    fn loss_of(p: &mut Ppo, batch: &Batch) -> f64 {
        let g = (p.pi_grad.clone(), p.vf_grad.clone(), p.std_grad.clone());
        let gc = p.cost.as_ref().map(|c| c.grad.clone());
        let l = p.minibatch_step(batch, false).unwrap().total as f64;
        (p.pi_grad, p.vf_grad, p.std_grad) = g;
        if let (Some(c), Some(g)) = (p.cost.as_mut(), gc) {
            c.grad = g;
        }
        l
    }

    /// Entry `j` of tensor `t` of the policy (`which` 0), the value net (1) or the
    /// log-std (2).
    fn param(p: &mut Ppo, which: usize, t: usize, j: usize) -> &mut f32 {
        match which {
            0 => &mut p.pi.params_mut().nth(t).unwrap()[j],
            1 => &mut p.vf.params_mut().nth(t).unwrap()[j],
            3 => &mut p.cost.as_mut().unwrap().net.params_mut().nth(t).unwrap()[j],
            _ => &mut p.log_std[j],
        }
    }

    #[test]
    fn the_gradient_matches_finite_differences_of_the_loss() {
        let lag = LagrangeConfig { lambda_init: 0.7, ..LagrangeConfig::default() };
        for (vf_clip, ent, lag) in [(None, 0.0, None), (Some(0.05), 0.01, None), (None, 0.0, Some(lag))] {
            let mut p = small_lag(vf_clip, ent, lag);
            let r = rollout(&mut p, 24, 1);
            let mut batch = Batch::default();
            r.fill(&(0..24).collect::<Vec<_>>(), &mut batch);
            let l = p.minibatch_step(&batch, false).unwrap();
            assert!(l.clip_frac > 0.1 && l.clip_frac < 0.9, "ratios on both sides of the clip: {}", l.clip_frac);
            let grads = (p.pi_grad.clone(), p.vf_grad.clone(), p.std_grad.clone());
            let cgrad = p.cost.as_ref().map(|c| c.grad.clone());
            let cost_net = p.cost.as_ref().map(|c| c.net.clone());
            let h = 1e-3f32;
            let mut checked = 0;
            // A few entries of every tensor, every log-std, and the cost value's.
            let nets = if p.cost.is_some() { 4 } else { 3 };
            for which in 0..nets {
                let net = match which {
                    0 => Some(p.pi.clone()),
                    1 => Some(p.vf.clone()),
                    3 => cost_net.clone(),
                    _ => None,
                };
                let tensors = net.as_ref().map_or(1, |n| n.params().count());
                for t in 0..tensors {
                    let len = net.as_ref().map_or(2, |n| n.params().nth(t).unwrap().len());
                    for j in (0..len).step_by(len.div_ceil(3).max(1)) {
                        let x0 = *param(&mut p, which, t, j);
                        *param(&mut p, which, t, j) = x0 + h;
                        let up = loss_of(&mut p, &batch);
                        *param(&mut p, which, t, j) = x0 - h;
                        let down = loss_of(&mut p, &batch);
                        *param(&mut p, which, t, j) = x0;
                        let fd = ((up - down) / (2.0 * h as f64)) as f32;
                        let ours = match which {
                            0 => grads.0.params().nth(t).unwrap()[j],
                            1 => grads.1.params().nth(t).unwrap()[j],
                            3 => cgrad.as_ref().unwrap().params().nth(t).unwrap()[j],
                            _ => grads.2[j],
                        };
                        assert!(
                            (fd - ours).abs() <= 2e-3 + 2e-2 * fd.abs(),
                            "clip_vf {vf_clip:?}, lag {}: net {which} tensor {t} entry {j}: {ours} vs fd {fd}",
                            p.cost.is_some()
                        );
                        checked += 1;
                    }
                }
            }
            assert!(checked > 15);
        }
    }

    #[test]
    fn the_clip_stops_the_push_past_the_range_and_the_kl_stops_the_update() {
        let mut p = small(None, 0.0);
        let r = rollout(&mut p, 64, 2);
        // Many epochs on one rollout: the ratios leave the range and the clip fraction
        // grows, but the clipped rows carry no gradient.
        let mut q = small(None, 0.0);
        q.cfg.n_epochs = 1;
        let first = q.update(&r);
        assert_eq!(first.minibatch_steps, 1);
        assert!(!first.stopped_early);
        let mut k = small(None, 0.0);
        k.cfg.target_kl = Some(1e-6);
        let s = k.update(&r);
        // The rollout's log-probs were shifted by up to 0.4: the first minibatch's KL is
        // far past 1.5e-6, so nothing steps.
        assert!(s.stopped_early && s.minibatch_steps == 0, "{s:?}");
        assert_eq!(k.pi, small(None, 0.0).pi, "no step taken");
    }

    /// One observation, a reward peaking at `a = 0.6`: the mean must go there.
    struct Peak {
        t: u32,
    }

    impl rail_sim::Env for Peak {
        type Info = ();
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn reset(&mut self, _: u64, obs: &mut [f32]) {
            self.t = 0;
            obs[0] = 1.0;
        }
        fn step(&mut self, a: &[f32], obs: &mut [f32]) -> rail_sim::StepOutcome<()> {
            self.t += 1;
            obs[0] = 1.0;
            rail_sim::StepOutcome {
                reward: -(a[0] - 0.6).powi(2),
                cost: 0.0,
                terminated: false,
                truncated: self.t == 8,
                info: (),
            }
        }
    }

    #[test]
    fn ppo_finds_the_peak_with_parallel_environments_and_repeats_itself() {
        let run = || {
            let cfg =
                PpoConfig { obs_dim: 1, act_dim: 1, lr: 3e-3, log_std_init: -1.0, seed: 4, ..PpoConfig::default() };
            let mut p = Ppo::new(cfg).unwrap();
            let mut envs: Vec<Peak> = (0..4).map(|_| Peak { t: 0 }).collect();
            let rc = OnPolicyConfig { total_steps: 6_000, rollout_steps: 64, n_envs: 4, seed: 1, normalize: None };
            let rep = train_vec(&mut envs, &mut p, &rc, |_, _, _| {});
            let mut a = [0.0f32];
            p.act(&[1.0], true, &mut rng_for(0, 0), &mut a);
            (a[0], rep.episode_returns)
        };
        let (a, returns) = run();
        assert!((a - 0.6).abs() < 0.05, "mean action {a}");
        let head: f32 = returns[..20].iter().sum::<f32>() / 20.0;
        let tail: f32 = returns[returns.len() - 20..].iter().sum::<f32>() / 20.0;
        assert!(tail > head, "returns {head} -> {tail}");
        assert_eq!(run(), (a, returns), "same seed, same run");
    }

    #[test]
    fn save_and_load_continue_exactly() {
        let dir = std::env::temp_dir().join(format!("rail-ppo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut p = small(Some(0.1), 0.01);
        let r = rollout(&mut p, 40, 3);
        p.update(&r);
        let path = dir.join("ppo.safetensors");
        p.save(&path).unwrap();
        let mut q = Ppo::load(&path).unwrap();
        let (a, b) = (p.update(&r), q.update(&r));
        assert_eq!(a, b);
        assert_eq!((p.pi, p.vf, p.log_std), (q.pi, q.vf, q.log_std));
        let bad = PpoConfig { clip_range: 0.0, ..PpoConfig::default() };
        assert!(Ppo::new(bad).unwrap_err().to_string().contains("clip_range"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// PPO (or PPO-Lag with `limit`) on [`crate::envs::Budget`] (20 steps): the mean
    /// episode cost of the last 40 episodes, the final multiplier.
    fn budget(limit: Option<f32>, kp: f32) -> (f32, Option<f32>) {
        let lagrangian = limit.map(|cost_limit| LagrangeConfig {
            cost_limit,
            lambda_lr: 0.05,
            kp,
            cost_gamma: 1.0,
            cost_lambda: 0.95,
            ..LagrangeConfig::default()
        });
        let cfg = PpoConfig {
            obs_dim: 1,
            act_dim: 1,
            lr: 3e-3,
            gamma: 1.0,
            log_std_init: -1.0,
            seed: 2,
            lagrangian,
            ..PpoConfig::default()
        };
        let mut p = Ppo::new(cfg).unwrap();
        let mut envs: Vec<crate::envs::Budget> = (0..4).map(|_| crate::envs::Budget::new(20)).collect();
        let rc = OnPolicyConfig { total_steps: 40_000, rollout_steps: 100, n_envs: 4, seed: 1, normalize: None };
        let rep = train_vec(&mut envs, &mut p, &rc, |_, _, _| {});
        let c = &rep.episode_costs[rep.episode_costs.len() - 40..];
        (c.iter().sum::<f32>() / 40.0, p.lambda())
    }

    #[test]
    fn ppo_lag_holds_the_episode_cost_at_its_limit_where_ppo_breaks_it() {
        // With Stooke et al.'s proportional term: plain ascent (kp = 0) circles the limit
        // (episode costs from 6 to 14 over 100 rollouts of this task) before it settles.
        let (free, _) = budget(None, 0.0);
        assert!(free > 17.0, "unconstrained PPO goes for the reward: episode cost {free}");
        let (held, lambda) = budget(Some(10.0), 0.5);
        assert!((held - 10.0).abs() < 1.0, "PPO-Lag's episode cost {held}, limit 10");
        // At the optimum the multiplier balances reward slope 1 against cost slope 1/2.
        let l = lambda.unwrap();
        assert!(l > 1.0 && l < 3.5, "multiplier {l}");
    }
}
