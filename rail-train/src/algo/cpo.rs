//! Constrained Policy Optimization (Achiam et al. 2017), as OmniSafe's `CPO` runs it.
//!
//! The policy is PPO's diagonal Gaussian ([`super::ppo`]: a tanh MLP for the mean, a
//! state-independent log-std, the raw sample stored and clipped only for the
//! environment); a value MLP and a cost-value MLP are fitted by Adam to the GAE and
//! cost-GAE returns. Each rollout gives one trust-region step of the policy parameters
//! `theta` (the mean network's weights and the log-std, as one vector):
//!
//! 1. At `theta_k`: advantages `A` standardised and cost advantages `A_c` centred over the
//!    rollout; the gradients `g = grad mean(r A)` and `b = grad mean(r A_c)` of the
//!    surrogates at the ratio `r = 1`; `c = J_c - d`, the mean episode cost of the
//!    episodes that ended in the rollout minus the limit (the last such mean when none
//!    ended).
//! 2. The Fisher matrix `F` of the mean KL divergence `KL(pi_k || pi_theta)` is never
//!    formed: `F v = mean_i J_i^T Sigma^-1 J_i v_mu (+ 2 v_logstd)`, the Jacobian-vector
//!    product `J v` by forward mode through the mean network ([`crate::nn::Mlp::jvp`],
//!    tested against candle) and `J^T` by its backward pass; conjugate gradient
//!    (`cg_iters`, damping `cg_damping`) solves `F x = g` and `F y = b`.
//! 3. With `q = x^T F x`, `r = g^T y`, `s = b^T y`, `A = q - r^2 / s`,
//!    `B = 2 delta - c^2 / s`, the case of the paper's appendix: no cost gradient to speak
//!    of or the whole trust region feasible (`c < 0`, `B < 0`): the TRPO step
//!    `sqrt(2 delta / q) x`; partly feasible: the dual `(lambda, nu)` of the linearised
//!    problem in closed form, step `(x - nu y) / lambda`; infeasible (`c >= 0`, `B < 0`):
//!    the recovery step `-sqrt(2 delta / s) y`, which only decreases the cost.
//! 4. Backtracking line search (`backtrack_coeff^j`, `j < max_backtracks`): a step is
//!    taken where the mean KL from `pi_k` is within `target_kl`, the cost surrogate rises
//!    by at most `max(-c, 0)`, and (outside recovery) the reward surrogate does not fall;
//!    if none is found the policy stays at `theta_k`.
//!
//! OmniSafe's choice, kept: the linearised cost constraint compares the surrogate change
//! `mean(r A_c)` with `-c` directly (the paper's `1 / (1 - gamma)` factor is dropped).
//! Learning-rate schedules and the value networks' L2 penalty are not implemented.

use super::{AlgoError, Algorithm, LearnerContext, OnPolicy, UpdateStats};
use crate::buffer::{Batch, GaeConfig, RolloutBuffer};
use crate::checkpoint::TensorFile;
use crate::nn::gemm::Par;
use crate::nn::{Activation, Adam, Mlp, Tape};
use crate::policy::diag_gaussian::{folded, log_prob as gaussian_log_prob, network, GaussianScratch};
use crate::policy::obs_norm::standardised;
use crate::policy::{ObsNorm, Policy};
use crate::rng::{rng_for, RngState, TrainRng};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Hyperparameters of [`Cpo`]; the defaults are OmniSafe's CPO where it has them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CpoConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Hidden widths of the mean network.
    pub pi_hidden: Vec<usize>,
    /// Hidden widths of the value and cost-value networks.
    pub vf_hidden: Vec<usize>,
    /// Hidden nonlinearity.
    pub activation: Activation,
    /// Orthogonal initialisation as SB3's PPO ([`super::ppo`]).
    pub ortho_init: bool,
    /// Initial log-std of every action channel.
    pub log_std_init: f32,
    /// Trust-region radius `delta` on the mean KL (OmniSafe: 0.01).
    pub target_kl: f32,
    /// Conjugate-gradient iterations (OmniSafe: 15).
    pub cg_iters: usize,
    /// Damping added to the Fisher matrix (OmniSafe: 0.1).
    pub cg_damping: f32,
    /// Shrink factor of the line search (OmniSafe: 0.8).
    pub backtrack_coeff: f32,
    /// Line-search tries (OmniSafe: 15).
    pub max_backtracks: usize,
    /// Adam's learning rate of the value networks (OmniSafe: 1e-3).
    pub vf_lr: f32,
    /// Passes of the value regression over each rollout (OmniSafe: 10).
    pub vf_epochs: usize,
    /// Minibatch of the value regression.
    pub vf_batch_size: usize,
    /// Gradient-norm clip of each value network (OmniSafe: 40).
    pub max_grad_norm: f32,
    /// Discount.
    pub gamma: f32,
    /// GAE lambda.
    pub gae_lambda: f32,
    /// Cost discount.
    pub cost_gamma: f32,
    /// Cost GAE lambda.
    pub cost_lambda: f32,
    /// The limit `d` on the mean episode cost (OmniSafe: 25).
    pub cost_limit: f32,
    /// Standardise the reward advantages over the rollout.
    pub normalize_advantage: bool,
    /// Seed of initialisation and of the value minibatches.
    pub seed: u64,
    /// Fixed observation standardisation before every network.
    pub obs_norm: Option<ObsNorm>,
}

impl Default for CpoConfig {
    fn default() -> Self {
        Self {
            obs_dim: 1,
            act_dim: 1,
            pi_hidden: vec![64, 64],
            vf_hidden: vec![64, 64],
            activation: Activation::Tanh,
            ortho_init: true,
            log_std_init: 0.0,
            target_kl: 0.01,
            cg_iters: 15,
            cg_damping: 0.1,
            backtrack_coeff: 0.8,
            max_backtracks: 15,
            vf_lr: 1e-3,
            vf_epochs: 10,
            vf_batch_size: 256,
            max_grad_norm: 40.0,
            gamma: 0.99,
            gae_lambda: 0.95,
            cost_gamma: 0.99,
            cost_lambda: 0.95,
            cost_limit: 25.0,
            normalize_advantage: true,
            seed: 0,
            obs_norm: None,
        }
    }
}

impl CpoConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |field: &str, why: &str| Err(format!("cpo config: `{field}` {why}"));
        if self.obs_dim == 0 || self.act_dim == 0 {
            return bad("obs_dim/act_dim", "must be at least 1");
        }
        if self.pi_hidden.iter().chain(&self.vf_hidden).any(|&h| h == 0) {
            return bad("pi_hidden/vf_hidden", "has a zero width");
        }
        let pos = |v: f32| v.is_finite() && v > 0.0;
        for (field, v) in [
            ("target_kl", self.target_kl),
            ("vf_lr", self.vf_lr),
            ("max_grad_norm", self.max_grad_norm),
            ("cg_damping", self.cg_damping),
        ] {
            if !pos(v) {
                return bad(field, "must be finite and > 0");
            }
        }
        if !(self.backtrack_coeff > 0.0 && self.backtrack_coeff < 1.0) {
            return bad("backtrack_coeff", "must be in (0, 1)");
        }
        for (field, v) in [
            ("gamma", self.gamma),
            ("gae_lambda", self.gae_lambda),
            ("cost_gamma", self.cost_gamma),
            ("cost_lambda", self.cost_lambda),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, "must be in [0, 1]");
            }
        }
        if !(self.cost_limit.is_finite() && self.cost_limit >= 0.0) {
            return bad("cost_limit", "must be finite and >= 0");
        }
        if !self.log_std_init.is_finite() {
            return bad("log_std_init", "must be finite");
        }
        if self.cg_iters == 0 || self.max_backtracks == 0 || self.vf_epochs == 0 || self.vf_batch_size == 0 {
            return bad("cg_iters/max_backtracks/vf_epochs/vf_batch_size", "must be at least 1");
        }
        if let Some(n) = &self.obs_norm {
            n.check(self.obs_dim).map_err(|e| format!("cpo config: `obs_norm` {e}"))?;
        }
        Ok(())
    }
}

/// Which branch of the step a CPO update took (module docs, step 3).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepCase {
    /// Infeasible: the recovery step on the cost alone.
    Recovery,
    /// The dual of the linearised problem, the current policy infeasible.
    InfeasibleDual,
    /// The dual of the linearised problem, the current policy feasible.
    FeasibleDual,
    /// The whole trust region satisfies the linearised constraint: a TRPO step.
    #[default]
    Feasible,
    /// No cost gradient to speak of and within the limit: a TRPO step.
    NoCost,
}

/// What one [`Cpo`] update did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CpoStats {
    /// The branch taken.
    pub case: StepCase,
    /// The mean KL from the rollout's policy after the step (0 when none was taken).
    pub kl: f32,
    /// The accepted fraction of the full step (0: none accepted).
    pub step_frac: f32,
    /// Line-search tries before acceptance (`max_backtracks` when none was accepted).
    pub backtracks: usize,
    /// The dual variables.
    pub lambda: f32,
    /// The cost constraint's multiplier.
    pub nu: f32,
    /// `J_c - d` this update used.
    pub c: f32,
    /// The mean episode cost of the episodes that ended in the rollout (`None`: none did).
    pub episode_cost: Option<f32>,
    /// Reward surrogate gain of the accepted step.
    pub surrogate_gain: f32,
    /// Cost surrogate change of the accepted step.
    pub cost_change: f32,
    /// Mean value loss over the regression's minibatches.
    pub value_loss: f32,
    /// Mean cost-value loss.
    pub cost_value_loss: f32,
    /// Mean policy standard deviation after the update.
    pub std: f32,
}

impl UpdateStats for CpoStats {
    fn scalars(&self) -> Vec<(&'static str, f32)> {
        let mut v = vec![
            ("case", self.case as u8 as f32),
            ("kl", self.kl),
            ("step_frac", self.step_frac),
            ("backtracks", self.backtracks as f32),
            ("lambda", self.lambda),
            ("nu", self.nu),
            ("c", self.c),
            ("surrogate_gain", self.surrogate_gain),
            ("cost_change", self.cost_change),
            ("value_loss", self.value_loss),
            ("cost_value_loss", self.cost_value_loss),
            ("std", self.std),
        ];
        if let Some(c) = self.episode_cost {
            v.push(("episode_cost", c));
        }
        v
    }
}

/// Reused buffers.
#[derive(Debug, Default)]
struct Workspace {
    batch: Batch,
    norm_obs: Vec<f32>,
    obs: Vec<f32>,
    single: GaussianScratch,
    pi_tape: Tape,
    probe_tape: Tape,
    vf_tape: Tape,
    jv: Vec<f32>,
    dy: Vec<f32>,
}

/// The CPO agent; see the module docs.
#[derive(Debug)]
pub struct Cpo {
    cfg: CpoConfig,
    pi: Mlp,
    log_std: Vec<f32>,
    vf: Mlp,
    cvf: Mlp,
    vf_opt: Adam,
    cvf_opt: Adam,
    grad: Mlp,
    last_cost: Option<f32>,
    rng: TrainRng,
    updates: u64,
    ws: Workspace,
}

const STREAM_INIT: u64 = 41;
const STREAM_SHUFFLE: u64 = 42;
const CPO_FORMAT: &str = "rail-cpo-1";

/// `a . b` in f64.
fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
}

impl Cpo {
    /// A fresh agent; fails on an invalid config.
    pub fn new(cfg: CpoConfig) -> Result<Self, AlgoError> {
        cfg.validate()?;
        let mut init = rng_for(cfg.seed, STREAM_INIT);
        let mut build = |hidden: &[usize], out: usize, out_gain: f32| {
            network(cfg.obs_dim, hidden, out, cfg.activation, cfg.ortho_init, out_gain, &mut init)
        };
        let pi = build(&cfg.pi_hidden, cfg.act_dim, 0.01);
        let vf = build(&cfg.vf_hidden, 1, 1.0);
        let cvf = build(&cfg.vf_hidden, 1, 1.0);
        Ok(Self {
            vf_opt: Adam { eps: 1e-5, ..Adam::new(&vf, cfg.vf_lr) },
            cvf_opt: Adam { eps: 1e-5, ..Adam::new(&cvf, cfg.vf_lr) },
            grad: pi.zeros_like(),
            log_std: vec![cfg.log_std_init; cfg.act_dim],
            last_cost: None,
            rng: rng_for(cfg.seed, STREAM_SHUFFLE),
            updates: 0,
            ws: Workspace::default(),
            pi,
            vf,
            cvf,
            cfg,
        })
    }

    /// The policy's mean network on *raw* observations (the config's standardisation
    /// folded in): what evaluation runs, clipped to `[-1, 1]`.
    pub fn policy_net(&self) -> Mlp {
        folded(&self.pi, &self.cfg.obs_norm)
    }

    /// The state-independent log-std per action channel.
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }

    /// Updates (rollouts) done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The policy parameters as one vector: the mean network's tensors, then the log-std.
    fn theta(&self) -> Vec<f32> {
        self.pi.params().flat_map(|p| p.iter().copied()).chain(self.log_std.iter().copied()).collect()
    }

    fn set_theta(&mut self, theta: &[f32]) {
        let mut k = 0;
        for p in self.pi.params_mut() {
            let n = p.len();
            p.copy_from_slice(&theta[k..k + n]);
            k += n;
        }
        self.log_std.copy_from_slice(&theta[k..]);
    }

    /// `grad_theta mean_i(w_i log pi(a_i | s_i))` at the current parameters, the forward
    /// pass of the rollout's `rows` observations `o` on `ws.pi_tape` with means `mu`.
    fn weighted_score(&mut self, o: &[f32], rows: usize, mu: &[f32], actions: &[f32], w: &[f32]) -> Vec<f32> {
        let ad = self.cfg.act_dim;
        let inv_var: Vec<f32> = self.log_std.iter().map(|l| (-2.0 * l).exp()).collect();
        let inv_n = 1.0 / rows as f32;
        self.ws.dy.resize(rows * ad, 0.0);
        let mut g_std = vec![0.0f32; ad];
        for i in 0..rows {
            for k in 0..ad {
                let d = actions[i * ad + k] - mu[i * ad + k];
                // The backward pass takes d(loss)/d(output): here the score itself.
                self.ws.dy[i * ad + k] = w[i] * d * inv_var[k] * inv_n;
                g_std[k] += w[i] * (d * d * inv_var[k] - 1.0) * inv_n;
            }
        }
        self.pi.backward(o, rows, &mut self.ws.pi_tape, &self.ws.dy, Some(&mut self.grad), None, Par::Seq);
        self.grad.params().flat_map(|p| p.iter().copied()).chain(g_std).collect()
    }

    /// `(F + damping) v` at the parameters of the last forward on `ws.pi_tape`.
    fn fisher_vector(&mut self, o: &[f32], rows: usize, v: &[f32]) -> Vec<f32> {
        let ad = self.cfg.act_dim;
        let mut dir = self.pi.zeros_like();
        let mut k = 0;
        for p in dir.params_mut() {
            let n = p.len();
            p.copy_from_slice(&v[k..k + n]);
            k += n;
        }
        self.pi.jvp(o, rows, &self.ws.pi_tape, &dir, &mut self.ws.jv, Par::Seq);
        let inv_var: Vec<f32> = self.log_std.iter().map(|l| (-2.0 * l).exp()).collect();
        let inv_n = 1.0 / rows as f32;
        self.ws.dy.clear();
        self.ws.dy.extend(self.ws.jv.iter().enumerate().map(|(j, &u)| u * inv_var[j % ad] * inv_n));
        self.pi.backward(o, rows, &mut self.ws.pi_tape, &self.ws.dy, Some(&mut self.grad), None, Par::Seq);
        let damp = self.cfg.cg_damping;
        let mut out: Vec<f32> = self.grad.params().flat_map(|p| p.iter().copied()).collect();
        // The KL's curvature in each log-std is 2 at the old policy.
        out.extend(v[k..].iter().map(|&x| 2.0 * x));
        out.iter_mut().zip(v).for_each(|(o, &x)| *o += damp * x);
        out
    }

    /// Conjugate gradient on `(F + damping) x = b`.
    fn conjugate_gradient(&mut self, o: &[f32], rows: usize, b: &[f32]) -> Vec<f32> {
        let mut x = vec![0.0f32; b.len()];
        let mut r = b.to_vec();
        let mut p = b.to_vec();
        let mut rs = dot(&r, &r);
        for _ in 0..self.cfg.cg_iters {
            if rs < 1e-20 {
                break;
            }
            let ap = self.fisher_vector(o, rows, &p);
            let alpha = rs / (dot(&p, &ap) + 1e-12);
            for ((xi, ri), (&pi, &api)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(&ap)) {
                *xi += (alpha * pi as f64) as f32;
                *ri -= (alpha * api as f64) as f32;
            }
            let rs_new = dot(&r, &r);
            let beta = rs_new / rs;
            p.iter_mut().zip(&r).for_each(|(pi, &ri)| *pi = ri + (beta * *pi as f64) as f32);
            rs = rs_new;
        }
        x
    }

    /// Surrogates `(mean(r A), mean(r A_c))` and the mean `KL(old || current)` at the
    /// current parameters, on a separate tape (the Fisher products keep `pi_tape`).
    fn probe(&mut self, o: &[f32], rows: usize, b: &Batch, old: &(Vec<f32>, Vec<f32>, Vec<f32>)) -> (f64, f64, f64) {
        let ad = self.cfg.act_dim;
        let (mu_old, ls_old, logp_old) = old;
        let mu = self.pi.forward(o, rows, &mut self.ws.probe_tape, Par::Seq);
        let (adv, cadv) = (&b.on_policy.advantages, &b.on_policy.cost_advantages);
        let (mut sr, mut sc, mut kl) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..rows {
            let m = &mu[i * ad..(i + 1) * ad];
            let ratio =
                ((gaussian_log_prob(m, &self.log_std, &b.actions[i * ad..(i + 1) * ad]) - logp_old[i]) as f64).exp();
            sr += ratio * adv[i] as f64;
            sc += ratio * cadv[i] as f64;
            for k in 0..ad {
                let (ls, lo) = (self.log_std[k] as f64, ls_old[k] as f64);
                let dm = (mu_old[i * ad + k] - m[k]) as f64;
                kl += ls - lo + ((2.0 * lo).exp() + dm * dm) / (2.0 * (2.0 * ls).exp()) - 0.5;
            }
        }
        let n = rows as f64;
        (sr / n, sc / n, kl / n)
    }

    /// One update on a finished rollout (module docs).
    pub fn update(&mut self, r: &RolloutBuffer) -> CpoStats {
        let n = r.len();
        let mut stats = CpoStats::default();
        if n == 0 {
            return stats;
        }
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut b = core::mem::take(&mut self.ws.batch);
        r.fill(&(0..n).collect::<Vec<_>>(), &mut b);
        if self.cfg.normalize_advantage && n > 1 {
            let a = &mut b.on_policy.advantages[..n];
            let mean = a.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            let var = a.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let sd = var.sqrt() as f32;
            a.iter_mut().for_each(|v| *v = (*v - mean as f32) / (sd + 1e-8));
        }
        let ca = &mut b.on_policy.cost_advantages[..n];
        let cmean = (ca.iter().map(|&v| v as f64).sum::<f64>() / n as f64) as f32;
        ca.iter_mut().for_each(|v| *v -= cmean);
        stats.episode_cost = (!r.finished.is_empty())
            .then(|| (r.finished.iter().map(|&(_, c)| c as f64).sum::<f64>() / r.finished.len() as f64) as f32);
        if stats.episode_cost.is_some() {
            self.last_cost = stats.episode_cost;
        }
        let c = self.last_cost.unwrap_or(0.0) - self.cfg.cost_limit;
        stats.c = c;
        let mut obs = core::mem::take(&mut self.ws.obs);
        obs.clear();
        obs.extend_from_slice(standardised(&self.cfg.obs_norm, &b.obs[..n * od], &mut self.ws.norm_obs));
        // The old policy, and the gradients and Fisher products at it.
        let mu_old = self.pi.forward(&obs, n, &mut self.ws.pi_tape, Par::Seq).to_vec();
        let logp_old: Vec<f32> = (0..n)
            .map(|i| gaussian_log_prob(&mu_old[i * ad..(i + 1) * ad], &self.log_std, &b.actions[i * ad..(i + 1) * ad]))
            .collect();
        let actions = b.actions[..n * ad].to_vec();
        let g = self.weighted_score(&obs, n, &mu_old, &actions, &b.on_policy.advantages[..n]);
        let bc = self.weighted_score(&obs, n, &mu_old, &actions, &b.on_policy.cost_advantages[..n]);
        let delta = self.cfg.target_kl as f64;
        let x = self.conjugate_gradient(&obs, n, &g);
        let q = dot(&x, &self.fisher_vector(&obs, n, &x)).max(1e-12);
        let c64 = c as f64;
        let (case, lambda, nu, y) = if dot(&bc, &bc) <= 1e-8 && c < 0.0 {
            (StepCase::NoCost, (q / (2.0 * delta)).sqrt(), 0.0, None)
        } else {
            let y = self.conjugate_gradient(&obs, n, &bc);
            let rr = dot(&g, &y);
            let s = dot(&bc, &y).max(1e-12);
            let big_a = q - rr * rr / s;
            let big_b = 2.0 * delta - c64 * c64 / s;
            let case = match (c < 0.0, big_b < 0.0) {
                (true, true) => StepCase::Feasible,
                (true, false) => StepCase::FeasibleDual,
                (false, false) => StepCase::InfeasibleDual,
                (false, true) => StepCase::Recovery,
            };
            let (lambda, nu) = match case {
                StepCase::Feasible | StepCase::NoCost => ((q / (2.0 * delta)).sqrt(), 0.0),
                StepCase::Recovery => (0.0, (2.0 * delta / s).sqrt()),
                StepCase::FeasibleDual | StepCase::InfeasibleDual => {
                    let (la, lb) = ((big_a.max(0.0) / big_b).sqrt(), (q / (2.0 * delta)).sqrt());
                    let edge = rr / (c64 + 1e-8);
                    let (la, lb) = if c < 0.0 {
                        (la.clamp(0.0, edge.max(0.0)), lb.max(edge))
                    } else {
                        (la.max(edge.max(0.0)), lb.clamp(0.0, edge.max(0.0)))
                    };
                    let fa = -0.5 * (big_a / (la + 1e-8) + big_b * la) - rr * c64 / s;
                    let fb = -0.5 * (q / (lb + 1e-8) + 2.0 * delta * lb);
                    let lambda = if fa >= fb { la } else { lb };
                    (lambda, ((lambda * c64 - rr) / s).max(0.0))
                }
            };
            (case, lambda, nu, Some(y))
        };
        stats.case = case;
        (stats.lambda, stats.nu) = (lambda as f32, nu as f32);
        let dir: Vec<f32> = match (&y, case) {
            (Some(y), StepCase::Recovery) => y.iter().map(|&v| (-nu * v as f64) as f32).collect(),
            (Some(y), _) => {
                x.iter().zip(y).map(|(&a, &b)| ((a as f64 - nu * b as f64) / (lambda + 1e-8)) as f32).collect()
            }
            (None, _) => x.iter().map(|&a| (a as f64 / (lambda + 1e-8)) as f32).collect(),
        };
        // Line search.
        let theta0 = self.theta();
        let old = (mu_old, self.log_std.clone(), logp_old);
        let (r0, c0, _) = self.probe(&obs, n, &b, &old);
        let mut frac = 1.0f32;
        let mut accepted = None;
        let dir_ok = dir.iter().all(|v| v.is_finite());
        for j in 0..self.cfg.max_backtracks {
            if !dir_ok {
                break;
            }
            let theta: Vec<f32> = theta0.iter().zip(&dir).map(|(&t, &d)| t + frac * d).collect();
            self.set_theta(&theta);
            let (r1, c1, kl) = self.probe(&obs, n, &b, &old);
            let (gain, dc) = (r1 - r0, c1 - c0);
            let ok = r1.is_finite()
                && c1.is_finite()
                && kl.is_finite()
                && !(case != StepCase::Recovery && gain < 0.0)
                && dc <= (-c64).max(0.0)
                && kl <= delta;
            if ok {
                accepted = Some((j, gain, dc, kl));
                break;
            }
            frac *= self.cfg.backtrack_coeff;
        }
        match accepted {
            Some((j, gain, dc, kl)) => {
                stats.backtracks = j;
                stats.step_frac = frac;
                (stats.surrogate_gain, stats.cost_change, stats.kl) = (gain as f32, dc as f32, kl as f32);
            }
            None => {
                self.set_theta(&theta0);
                stats.backtracks = self.cfg.max_backtracks;
            }
        }
        (stats.value_loss, stats.cost_value_loss) = self.fit_values(&obs, n, &b);
        stats.std = self.log_std.iter().map(|l| l.exp()).sum::<f32>() / ad as f32;
        self.ws.obs = obs;
        self.ws.batch = b;
        self.updates += 1;
        stats
    }

    /// The value and cost-value regressions on the rollout's returns: `vf_epochs` passes
    /// of shuffled minibatches, mean squared error, gradient-norm clip, Adam. Returns the
    /// mean losses.
    fn fit_values(&mut self, obs: &[f32], n: usize, b: &Batch) -> (f32, f32) {
        let od = self.cfg.obs_dim;
        let mut idx: Vec<usize> = (0..n).collect();
        let (mut lv, mut lc, mut steps) = (0.0f64, 0.0f64, 0usize);
        let mut x = Vec::new();
        let (mut tv, mut tc) = (Vec::new(), Vec::new());
        let mut grad = self.vf.zeros_like();
        let mut cgrad = self.cvf.zeros_like();
        for _ in 0..self.cfg.vf_epochs {
            for i in (1..n).rev() {
                idx.swap(i, self.rng.random_range(0..=i));
            }
            for mb in idx.chunks(self.cfg.vf_batch_size) {
                x.clear();
                tv.clear();
                tc.clear();
                for &i in mb {
                    x.extend_from_slice(&obs[i * od..(i + 1) * od]);
                    tv.push(b.on_policy.returns[i]);
                    tc.push(b.on_policy.cost_returns[i]);
                }
                let m = mb.len();
                let clip = self.cfg.max_grad_norm;
                let tape = &mut self.ws.vf_tape;
                lv += regress(&mut self.vf, &mut self.vf_opt, &mut grad, &x, &tv, m, clip, tape);
                lc += regress(&mut self.cvf, &mut self.cvf_opt, &mut cgrad, &x, &tc, m, clip, tape);
                steps += 1;
            }
        }
        let s = steps.max(1) as f64;
        ((lv / s) as f32, (lc / s) as f32)
    }
}

/// One Adam step of `net` on `mean((t - net(x))^2)` over `m` rows, the gradient's norm
/// clipped to `clip`; returns the loss before the step.
#[allow(clippy::too_many_arguments)]
fn regress(
    net: &mut Mlp,
    opt: &mut Adam,
    grad: &mut Mlp,
    x: &[f32],
    t: &[f32],
    m: usize,
    clip: f32,
    tape: &mut Tape,
) -> f64 {
    let v = net.forward(x, m, tape, Par::Seq);
    let inv = 1.0 / m as f32;
    let mut loss = 0.0f64;
    let dy: Vec<f32> = v
        .iter()
        .zip(t)
        .map(|(&v, &t)| {
            let e = v - t;
            loss += (e * e) as f64;
            2.0 * e * inv
        })
        .collect();
    net.backward(x, m, tape, &dy, Some(grad), None, Par::Seq);
    let norm = grad.params().flat_map(|p| p.iter()).map(|&g| (g as f64).powi(2)).sum::<f64>().sqrt() as f32;
    let coef = clip / (norm + 1e-6);
    if coef < 1.0 {
        grad.params_mut().for_each(|p| p.iter_mut().for_each(|g| *g *= coef));
    }
    opt.step(net, grad);
    loss / m as f64
}

impl Cpo {
    /// Write the complete agent (networks, log-std, optimisers, RNG, last episode cost).
    pub fn save(&self, path: &Path) -> Result<(), AlgoError> {
        let mut f = TensorFile::default();
        f.meta.insert("format".into(), CPO_FORMAT.into());
        f.set_meta_json("config", &self.cfg);
        f.set_meta_json("updates", &self.updates);
        f.set_meta_json("rng", &RngState::of(&self.rng));
        f.set_meta_json("last_cost", &self.last_cost);
        f.put_mlp("pi", &self.pi);
        f.put_f32("log_std", &[self.cfg.act_dim], &self.log_std);
        for (name, net, opt) in [("vf", &self.vf, &self.vf_opt), ("cvf", &self.cvf, &self.cvf_opt)] {
            f.put_mlp(name, net);
            f.put_mlp(&format!("{name}.adam_m"), &opt.m);
            f.put_mlp(&format!("{name}.adam_v"), &opt.v);
            f.set_meta_json(&format!("{name}.adam_t"), &opt.t);
        }
        f.write(path).map_err(|e| format!("{}: {}", e.path, e.why).into())
    }

    /// Read an agent written by [`Cpo::save`]; it continues exactly where it stopped.
    pub fn load(path: &Path) -> Result<Self, AlgoError> {
        let err = |why: String| -> AlgoError { format!("{}: {why}", path.display()).into() };
        let f = TensorFile::read(path).map_err(|e| err(e.why))?;
        match f.meta.get("format") {
            Some(s) if s == CPO_FORMAT => {}
            other => return Err(err(format!("format {other:?}, expected {CPO_FORMAT:?}"))),
        }
        let cfg: CpoConfig = f.meta_json("config").map_err(err)?;
        let mut p = Cpo::new(cfg)?;
        let ad = p.cfg.act_dim;
        (|| -> Result<(), String> {
            f.get_mlp("pi", &mut p.pi)?;
            p.log_std = f.f32("log_std", ad)?;
            for (name, net, opt) in [("vf", &mut p.vf, &mut p.vf_opt), ("cvf", &mut p.cvf, &mut p.cvf_opt)] {
                f.get_mlp(name, net)?;
                f.get_mlp(&format!("{name}.adam_m"), &mut opt.m)?;
                f.get_mlp(&format!("{name}.adam_v"), &mut opt.v)?;
                opt.t = f.meta_json(&format!("{name}.adam_t"))?;
            }
            p.updates = f.meta_json("updates")?;
            p.last_cost = f.meta_json("last_cost")?;
            p.rng = f.meta_json::<RngState>("rng")?.restore();
            Ok(())
        })()
        .map_err(err)?;
        if !(p.pi.is_finite() && p.vf.is_finite() && p.cvf.is_finite() && p.log_std.iter().all(|v| v.is_finite())) {
            return Err(err("non-finite parameters".into()));
        }
        Ok(p)
    }
}

impl Algorithm for Cpo {
    const NAME: &'static str = "cpo";
    type Config = CpoConfig;
    type Stats = CpoStats;

    /// OmniSafe's CPO with the run's shapes, hidden widths, discount, seed and
    /// observation standardisation (the value networks' learning rate is CPO's own).
    fn base_config(ctx: &LearnerContext) -> CpoConfig {
        CpoConfig {
            obs_dim: ctx.obs_dim,
            act_dim: ctx.act_dim,
            pi_hidden: ctx.hidden.clone(),
            vf_hidden: ctx.hidden.clone(),
            gamma: ctx.gamma,
            cost_gamma: ctx.gamma,
            seed: ctx.seed,
            obs_norm: ctx.obs_norm.clone(),
            ..CpoConfig::default()
        }
    }

    fn build(cfg: CpoConfig) -> Result<Self, AlgoError> {
        Cpo::new(cfg)
    }

    fn config(&self) -> &CpoConfig {
        &self.cfg
    }

    fn save(&self, path: &Path) -> Result<(), AlgoError> {
        Cpo::save(self, path)
    }

    fn load(path: &Path) -> Result<Self, AlgoError> {
        Cpo::load(path)
    }
}

impl Policy for Cpo {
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

    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        self.ws.single.log_prob(&self.pi, &self.log_std, &self.cfg.obs_norm, obs, action)
    }
}

impl OnPolicy for Cpo {
    fn values(&mut self, obs: &[f32]) -> (f32, f32) {
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        let o = standardised(&self.cfg.obs_norm, obs, &mut self.ws.norm_obs);
        let v = self.vf.forward(o, 1, &mut self.ws.vf_tape, Par::Seq)[0];
        let vc = self.cvf.forward(o, 1, &mut self.ws.vf_tape, Par::Seq)[0];
        (v, vc)
    }

    fn gae(&self) -> GaeConfig {
        let c = &self.cfg;
        GaeConfig { gamma: c.gamma, lambda: c.gae_lambda, cost_gamma: c.cost_gamma, cost_lambda: c.cost_lambda }
    }

    /// The raw Gaussian sample `mean + std * N(0, 1)`.
    fn explore<R: Rng + ?Sized>(&mut self, obs: &[f32], rng: &mut R, action: &mut [f32]) -> f32 {
        self.ws.single.sample(&self.pi, &self.log_std, &self.cfg.obs_norm, obs, rng, action)
    }

    fn update(&mut self, rollout: &RolloutBuffer) -> CpoStats {
        Cpo::update(self, rollout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::RolloutStep;
    use crate::runner::on_policy::{train_vec, OnPolicyConfig};

    fn small() -> Cpo {
        Cpo::new(CpoConfig {
            obs_dim: 3,
            act_dim: 2,
            pi_hidden: vec![6],
            vf_hidden: vec![6],
            ortho_init: false,
            log_std_init: -0.3,
            seed: 3,
            ..CpoConfig::default()
        })
        .unwrap()
    }

    /// The mean KL gradient at `theta` against the old policy `(mu_old, ls_old)`.
    fn kl_grad(p: &mut Cpo, o: &[f32], n: usize, mu_old: &[f32], ls_old: &[f32]) -> Vec<f32> {
        let ad = p.cfg.act_dim;
        let mu = p.pi.forward(o, n, &mut p.ws.pi_tape, Par::Seq).to_vec();
        let mut dy = vec![0.0f32; n * ad];
        let mut g_ls = vec![0.0f32; ad];
        for i in 0..n {
            for k in 0..ad {
                let var = (2.0 * p.log_std[k]).exp();
                let dm = mu[i * ad + k] - mu_old[i * ad + k];
                dy[i * ad + k] = dm / var / n as f32;
                g_ls[k] += (1.0 - ((2.0 * ls_old[k]).exp() + dm * dm) / var) / n as f32;
            }
        }
        p.pi.backward(o, n, &mut p.ws.pi_tape, &dy, Some(&mut p.grad), None, Par::Seq);
        p.grad.params().flat_map(|q| q.iter().copied()).chain(g_ls).collect()
    }

    #[test]
    fn fisher_vector_products_are_the_curvature_of_the_kl() {
        // F v = d/dh grad KL(old || theta + h v) at h = 0, by central differences.
        let mut p = small();
        let mut rng = rng_for(9, 0);
        let n = 16;
        let o: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let theta0 = p.theta();
        let v: Vec<f32> = theta0.iter().map(|_| rng.random_range(-1.0..1.0)).collect();
        let mu_old = p.pi.forward(&o, n, &mut p.ws.pi_tape, Par::Seq).to_vec();
        let ls_old = p.log_std.clone();
        let fv = p.fisher_vector(&o, n, &v);
        let h = 1e-3f32;
        let at = |p: &mut Cpo, s: f32| {
            let t: Vec<f32> = theta0.iter().zip(&v).map(|(&a, &b)| a + s * b).collect();
            p.set_theta(&t);
            kl_grad(p, &o, n, &mu_old, &ls_old)
        };
        let (up, down) = (at(&mut p, h), at(&mut p, -h));
        let damp = p.cfg.cg_damping;
        for (j, ((&a, &b), (&f, &vj))) in up.iter().zip(&down).zip(fv.iter().zip(&v)).enumerate() {
            let fd = (a - b) / (2.0 * h) + damp * vj;
            assert!((fd - f).abs() <= 2e-3 + 2e-2 * fd.abs(), "entry {j}: F v {f} vs finite difference {fd}");
        }
        // CG inverts it: F (F^-1 g) = g.
        p.set_theta(&theta0);
        p.pi.forward(&o, n, &mut p.ws.pi_tape, Par::Seq);
        p.cfg.cg_iters = 60;
        let x = p.conjugate_gradient(&o, n, &v);
        let back = p.fisher_vector(&o, n, &x);
        let err = back.iter().zip(&v).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(err < 1e-3, "residual {err}");
    }

    /// CPO on [`crate::envs::Budget`] (20 steps, limit 10): every update's stats.
    fn budget(limit: f32) -> Vec<CpoStats> {
        let cfg = CpoConfig {
            obs_dim: 1,
            act_dim: 1,
            gamma: 1.0,
            cost_gamma: 1.0,
            log_std_init: -1.0,
            cost_limit: limit,
            target_kl: 0.02,
            seed: 2,
            ..CpoConfig::default()
        };
        let mut p = Cpo::new(cfg).unwrap();
        let mut envs: Vec<crate::envs::Budget> = (0..4).map(|_| crate::envs::Budget::new(20)).collect();
        let rc = OnPolicyConfig { total_steps: 40_000, rollout_steps: 100, n_envs: 4, seed: 1, normalize: None };
        let mut all = Vec::new();
        train_vec(&mut envs, &mut p, &rc, |_, s, _| all.push(s.clone()));
        all
    }

    #[test]
    fn cpo_holds_the_episode_cost_at_its_limit_within_the_trust_region() {
        let stats = budget(10.0);
        assert_eq!(stats.len(), 100);
        // Every step's KL within the radius; most updates take one.
        assert!(stats.iter().all(|s| s.kl <= 0.02 + 1e-6), "a step outside the trust region");
        let taken = stats.iter().filter(|s| s.step_frac > 0.0).count();
        assert!(taken > 60, "{taken} of 100 updates stepped");
        let tail: Vec<f32> = stats[70..].iter().filter_map(|s| s.episode_cost).collect();
        let mean = tail.iter().sum::<f32>() / tail.len() as f32;
        assert!((mean - 10.0).abs() < 1.0, "episode cost {mean}, limit 10");
        // The constraint was binding: the dual or recovery branches were used.
        assert!(stats
            .iter()
            .any(|s| matches!(s.case, StepCase::FeasibleDual | StepCase::InfeasibleDual | StepCase::Recovery)));
        // Without a binding limit CPO is TRPO and goes for the reward.
        let free = budget(25.0);
        let tail: Vec<f32> = free[70..].iter().filter_map(|s| s.episode_cost).collect();
        assert!(tail.iter().sum::<f32>() / tail.len() as f32 > 17.0);
    }

    #[test]
    fn an_infeasible_start_recovers_by_the_cost_alone() {
        // A rollout whose cost advantage follows the action and whose episode cost is
        // far over the limit: the recovery step lowers the cost surrogate.
        let mut p =
            Cpo::new(CpoConfig { obs_dim: 1, act_dim: 1, cost_limit: 0.0, seed: 1, ..CpoConfig::default() }).unwrap();
        let mut rng = rng_for(4, 0);
        let mut r = RolloutBuffer::new(200, 1, 1);
        for t in 0..200 {
            let mut a = [0.0f32];
            let log_prob = p.explore(&[1.0], &mut rng, &mut a);
            r.push(&RolloutStep {
                obs: &[1.0],
                action: &a,
                log_prob,
                reward: rng.random_range(-1.0..1.0),
                cost: (a[0] + 1.0).max(0.0),
                value: 0.0,
                cost_value: 0.0,
                terminated: t % 20 == 19,
                truncated: false,
                bootstrap: (0.0, 0.0),
            })
            .unwrap();
        }
        r.finish(&p.gae(), &[(0.0, 0.0)]);
        r.end_episode(0.0, 20.0);
        let s = p.update(&r);
        assert_eq!(s.case, StepCase::Recovery, "{s:?}");
        assert!(s.step_frac > 0.0 && s.cost_change < 0.0 && s.kl <= 0.01 + 1e-6, "{s:?}");
        let mut a = [0.0f32];
        p.act(&[1.0], true, &mut rng, &mut a);
        assert!(a[0] < 0.0, "the mean moved towards lower cost: {}", a[0]);
    }

    #[test]
    fn save_and_load_continue_exactly() {
        let dir = std::env::temp_dir().join(format!("rail-cpo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut p = Cpo::new(CpoConfig { obs_dim: 1, act_dim: 1, cost_limit: 5.0, ..CpoConfig::default() }).unwrap();
        let mut envs = vec![crate::envs::Budget::new(10)];
        let rc = OnPolicyConfig { total_steps: 300, rollout_steps: 100, n_envs: 1, seed: 1, normalize: None };
        train_vec(&mut envs, &mut p, &rc, |_, _, _| {});
        let path = dir.join("cpo.safetensors");
        p.save(&path).unwrap();
        let mut q = Cpo::load(&path).unwrap();
        let rc = OnPolicyConfig { seed: 2, ..rc };
        let a = train_vec(&mut [crate::envs::Budget::new(10)], &mut p, &rc, |_, _, _| {});
        let b = train_vec(&mut [crate::envs::Budget::new(10)], &mut q, &rc, |_, _, _| {});
        assert_eq!(a.episode_returns, b.episode_returns);
        assert_eq!((p.pi, p.vf, p.cvf, p.log_std), (q.pi, q.vf, q.cvf, q.log_std));
        assert!(Cpo::new(CpoConfig { backtrack_coeff: 1.0, ..CpoConfig::default() })
            .unwrap_err()
            .to_string()
            .contains("backtrack_coeff"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
