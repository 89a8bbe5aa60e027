//! Soft Actor-Critic on CPU: tanh-Gaussian actor, twin critics with Polyak-averaged
//! targets, automatic entropy tuning.
//!
//! The update follows Stable-Baselines3's `SAC.train` step for step, so hyperparameters
//! carry over and its results are a fair reference:
//! 1. sample `a_pi ~ pi(.|s)` with the current actor (reparameterised, noise from the
//!    agent's own seeded RNG);
//! 2. entropy coefficient: `alpha = exp(log_alpha)` is read *before* its Adam step on
//!    `-(log_alpha * (log pi(a_pi|s) + target_entropy)).mean()`;
//! 3. target `y = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s'))`
//!    with `a' ~ pi(.|s')`;
//! 4. critic loss `0.5 sum_j mean(w (Q_j(s, a) - y)^2)` (`w`: importance weights of a
//!    prioritized replay, 1 for uniform replay), one Adam step per critic;
//! 5. actor loss `mean(alpha log pi(a_pi|s) - min_j Q_j(s, a_pi))` with the *updated*
//!    critics, one Adam step;
//! 6. every `target_update_interval` updates, `Q' <- (1 - tau) Q' + tau Q`.
//!
//! # Auxiliary actor losses
//! Step 5 adds any [`ActorAuxLoss`] attached with [`Sac::add_actor_loss`] (configured
//! by the runner, outside [`SacConfig`]): e.g. [`crate::algo::aux::BehaviourCloning`] on
//! the rows the batch marks as human-driven. Each adds its value to the actor loss and
//! its gradient with respect to the actor's raw output before the actor's backward pass.
//! With none attached the update is Stable-Baselines3's SAC.
//!
//! # Observation standardisation
//! With [`SacConfig::obs_norm`], actor and critics see `(s - shift) / scale` instead of
//! `s` (fixed statistics, e.g. of an expert drive, chosen once for the run): rail-sim's
//! observations all lie in `[0, 1]`, but the informative ones (heading error, lateral
//! offset) move by hundredths, which a ReLU net with PyTorch's init barely resolves.
//! Callers always pass raw observations; [`Sac::policy_net`] is the actor with the map
//! folded in, for evaluation and export.
//!
//! The actor is the tanh-squashed Gaussian of [`crate::policy::squashed_gaussian`]
//! (log-std clamped to SB3's bounds, exact tanh correction of the density).
//!
//! Everything is written against plain slices, so any environment (rail-sim's
//! [`rail_sim::Env`], the Pendulum check, the RAIL loop) can drive it.

use super::aux::ActorAuxLoss;
use crate::buffer::Batch;
use crate::nn::gemm::Par;
use crate::nn::{Adam, Mlp, ScalarAdam, Tape};
use crate::policy::squashed_gaussian::{act_from, clamp_log_std, log_density_term, LOG_STD_MAX, LOG_STD_MIN};
use crate::policy::ObsNorm;
use crate::rng::{rng_for, RngState, TrainRng};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Hyperparameters of [`Sac`]; validated once by [`Sac::new`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length (actions live in `[-1, 1]^act_dim`).
    pub act_dim: usize,
    /// Hidden layer widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Learning rate of the log-entropy coefficient.
    pub alpha_lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// Polyak coefficient of the target critics.
    pub tau: f32,
    /// Initial entropy coefficient (SB3: 1.0 with `ent_coef="auto"`).
    pub init_alpha: f32,
    /// Tune the entropy coefficient toward `target_entropy` (otherwise it stays fixed).
    pub auto_alpha: bool,
    /// Target entropy; `None` means `-act_dim` (SB3's default).
    pub target_entropy: Option<f32>,
    /// Update the target critics every this many gradient steps.
    pub target_update_interval: u64,
    /// Compute threads: 1 runs on the calling thread, 2 runs the twin critics side by
    /// side and splits the actor's products.
    pub threads: usize,
    /// Seed of network initialisation and of the update noise.
    pub seed: u64,
    /// Standardise observations with fixed statistics before the networks (see the
    /// module docs); `None` feeds them raw.
    #[serde(default)]
    pub obs_norm: Option<ObsNorm>,
}

impl Default for SacConfig {
    /// Stable-Baselines3's SAC defaults (rl-zoo's Pendulum learning rate 1e-3), for a
    /// 3-dimensional observation and 1-dimensional action.
    fn default() -> Self {
        Self {
            obs_dim: 3,
            act_dim: 1,
            hidden: vec![256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            alpha_lr: 1e-3,
            gamma: 0.99,
            tau: 0.005,
            init_alpha: 1.0,
            auto_alpha: true,
            target_entropy: None,
            target_update_interval: 1,
            threads: 1,
            seed: 0,
            obs_norm: None,
        }
    }
}

/// Why a [`SacConfig`] was refused, or a checkpoint could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SacError {
    /// A hyperparameter is out of its valid range.
    #[error("invalid SAC config: {field} = {value} ({why})")]
    Config {
        /// The offending field.
        field: &'static str,
        /// Its value, printed.
        value: String,
        /// What is required of it.
        why: &'static str,
    },
    /// The compute thread pool could not be started.
    #[error("cannot start the SAC thread pool: {0}")]
    ThreadPool(String),
    /// A checkpoint could not be read or written.
    #[error("checkpoint {path}: {why}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What went wrong.
        why: String,
    },
}

impl SacConfig {
    /// Check every field once; the update loop then trusts them.
    pub fn validate(&self) -> Result<(), SacError> {
        fn bad(field: &'static str, value: impl core::fmt::Display, why: &'static str) -> Result<(), SacError> {
            Err(SacError::Config { field, value: value.to_string(), why })
        }
        if self.obs_dim == 0 {
            return bad("obs_dim", self.obs_dim, "must be positive");
        }
        if self.act_dim == 0 {
            return bad("act_dim", self.act_dim, "must be positive");
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", format!("{:?}", self.hidden), "needs at least one layer, all widths positive");
        }
        for (f, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr), ("alpha_lr", self.alpha_lr)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, v, "must be finite and positive");
            }
        }
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad("gamma", self.gamma, "must be in [0, 1]");
        }
        if !(self.tau.is_finite() && self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", self.tau, "must be in (0, 1]");
        }
        if !(self.init_alpha.is_finite() && self.init_alpha > 0.0) {
            return bad("init_alpha", self.init_alpha, "must be finite and positive");
        }
        if let Some(t) = self.target_entropy {
            if !t.is_finite() {
                return bad("target_entropy", t, "must be finite");
            }
        }
        if self.target_update_interval == 0 {
            return bad("target_update_interval", 0, "must be at least 1");
        }
        if let Some(n) = &self.obs_norm {
            if let Err(why) = n.check(self.obs_dim) {
                return bad("obs_norm", why, "needs obs_dim columns, shift finite, scale finite and > 0");
            }
        }
        if !(1..=64).contains(&self.threads) {
            return bad("threads", self.threads, "must be in 1..=64");
        }
        Ok(())
    }

    fn target_entropy(&self) -> f32 {
        self.target_entropy.unwrap_or(-(self.act_dim as f32))
    }
}

/// What one [`Sac::update`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SacStats {
    /// `0.5 sum_j mean(w (Q_j - y)^2)`.
    pub critic_loss: f32,
    /// `mean(alpha log pi - min_j Q_j)`.
    pub actor_loss: f32,
    /// Entropy coefficient used in this update.
    pub alpha: f32,
    /// `-(log_alpha (log pi + target_entropy)).mean()` (0 when alpha is fixed).
    pub alpha_loss: f32,
    /// Mean of `Q_1(s, a)` over the batch.
    pub mean_q: f32,
    /// `-mean(log pi(a_pi|s))`, a sample estimate of the policy entropy.
    pub entropy: f32,
    /// Each attached auxiliary actor loss by name, in the order attached (included in
    /// `actor_loss`).
    pub aux: Vec<(&'static str, f32)>,
    /// Per transition, `(|Q_1 - y| + |Q_2 - y|) / 2`: the TD error that prioritized
    /// replay turns into priorities.
    pub td_abs: Vec<f32>,
}

/// One critic with its target, optimiser and buffers, so the twin critics can run on two
/// threads without sharing anything mutable.
#[derive(Clone, Debug)]
pub(crate) struct CriticSlot {
    pub(crate) net: Mlp,
    pub(crate) target: Mlp,
    pub(crate) opt: Adam,
    tape: Tape,
    target_tape: Tape,
    grads: Mlp,
    q: Vec<f32>,
    qt: Vec<f32>,
    dq: Vec<f32>,
    da: Vec<f32>,
    sel: Vec<usize>,
    sub_in: Vec<f32>,
    sub_tape: Tape,
    sub_da: Vec<f32>,
}

impl CriticSlot {
    fn new(net: Mlp, lr: f32) -> Self {
        Self {
            target: net.clone(),
            opt: Adam::new(&net, lr),
            tape: Tape::default(),
            target_tape: Tape::default(),
            grads: net.zeros_like(),
            q: Vec::new(),
            qt: Vec::new(),
            dq: Vec::new(),
            da: Vec::new(),
            sel: Vec::new(),
            sub_in: Vec::new(),
            sub_tape: Tape::default(),
            sub_da: Vec::new(),
            net,
        }
    }

    fn target_q(&mut self, input: &[f32], rows: usize, par: Par) {
        let q = self.target.forward(input, rows, &mut self.target_tape, par);
        self.qt.clear();
        self.qt.extend_from_slice(q);
    }

    /// Forward on `(s, a)`, gradient of the weighted TD loss, one Adam step. Leaves
    /// `Q - y` in `self.q`.
    fn td_step(&mut self, input: &[f32], rows: usize, y: &[f32], w: &[f32], par: Par) -> f32 {
        let q = self.net.forward(input, rows, &mut self.tape, par);
        self.dq.resize(rows, 0.0);
        self.q.resize(rows, 0.0);
        let inv_b = 1.0 / rows as f32;
        let mut loss = 0.0f64;
        for ((((&q, &y), &w), dq), td) in q.iter().zip(y).zip(w).zip(self.dq.iter_mut()).zip(self.q.iter_mut()) {
            let d = q - y;
            *td = d;
            *dq = w * d * inv_b;
            loss += (w * d * d) as f64;
        }
        self.net.backward(input, rows, &mut self.tape, &self.dq, Some(&mut self.grads), None, par);
        self.opt.step(&mut self.net, &self.grads);
        (0.5 * loss / rows as f64) as f32
    }

    fn pi_q(&mut self, input: &[f32], rows: usize, par: Par) {
        let q = self.net.forward(input, rows, &mut self.tape, par);
        self.q.clear();
        self.q.extend_from_slice(q);
    }

    /// `dL/da` (action columns only) through this critic for the rows `sel` where it is
    /// the smaller of the two, each with `dL/dQ = dq`; the other rows get 0. Back-
    /// propagating only the selected rows halves the cost of this pass over both critics.
    #[allow(clippy::too_many_arguments)]
    fn pi_grad(
        &mut self,
        input: &[f32],
        rows: usize,
        sel: &[usize],
        dq: f32,
        obs_dim: usize,
        act_dim: usize,
        par: Par,
    ) {
        self.da.clear();
        self.da.resize(rows * act_dim, 0.0);
        let n = sel.len();
        if n == 0 {
            return;
        }
        let cd = obs_dim + act_dim;
        self.sub_in.resize(n * cd, 0.0);
        for (k, &i) in sel.iter().enumerate() {
            self.sub_in[k * cd..(k + 1) * cd].copy_from_slice(&input[i * cd..(i + 1) * cd]);
        }
        self.tape.gather_rows(&self.net, sel, &mut self.sub_tape);
        self.dq.clear();
        self.dq.resize(n, dq);
        self.sub_da.resize(n * act_dim, 0.0);
        self.net.backward(
            &self.sub_in,
            n,
            &mut self.sub_tape,
            &self.dq,
            None,
            Some((&mut self.sub_da, obs_dim..cd)),
            par,
        );
        for (k, &i) in sel.iter().enumerate() {
            self.da[i * act_dim..(i + 1) * act_dim].copy_from_slice(&self.sub_da[k * act_dim..(k + 1) * act_dim]);
        }
    }
}

/// The SAC agent: networks, optimisers, entropy coefficient, update counter and the RNG
/// of its update noise. See the module docs for the update.
#[derive(Debug)]
pub struct Sac {
    cfg: SacConfig,
    pub(crate) actor: Mlp,
    pub(crate) actor_opt: Adam,
    pub(crate) critics: [CriticSlot; 2],
    pub(crate) log_alpha: f32,
    pub(crate) alpha_opt: ScalarAdam,
    pub(crate) updates: u64,
    pub(crate) rng: TrainRng,
    pool: Option<rayon::ThreadPool>,
    ws: Workspace,
    aux: Vec<Box<dyn ActorAuxLoss>>,
}

#[derive(Clone, Debug, Default)]
struct Workspace {
    actor_in: Vec<f32>,
    actor_tape: Tape,
    act_tape: Tape,
    noise: Vec<f32>,
    pi_act: Vec<f32>,
    logp: Vec<f32>,
    critic_in: Vec<f32>,
    target_in: Vec<f32>,
    y: Vec<f32>,
    dactor: Vec<f32>,
    actor_grads: Option<Mlp>,
    norm_obs: Vec<f32>,
    norm_next: Vec<f32>,
}

/// Stream ids of the RNGs derived from `SacConfig::seed`.
const STREAM_INIT: u64 = 1;
const STREAM_UPDATE: u64 = 2;

impl Sac {
    /// A fresh agent; the same config (seed included) gives the same agent.
    pub fn new(cfg: SacConfig) -> Result<Self, SacError> {
        cfg.validate()?;
        let mut init = rng_for(cfg.seed, STREAM_INIT);
        let mut sizes = vec![cfg.obs_dim];
        sizes.extend(&cfg.hidden);
        sizes.push(2 * cfg.act_dim);
        let actor = Mlp::new(&sizes, &mut init);
        sizes[0] = cfg.obs_dim + cfg.act_dim;
        *sizes.last_mut().expect("sizes has at least two entries") = 1;
        let c0 = Mlp::new(&sizes, &mut init);
        let c1 = Mlp::new(&sizes, &mut init);
        let pool = if cfg.threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(cfg.threads).build();
            Some(pool.map_err(|e| SacError::ThreadPool(e.to_string()))?)
        } else {
            None
        };
        Ok(Self {
            actor_opt: Adam::new(&actor, cfg.actor_lr),
            critics: [CriticSlot::new(c0, cfg.critic_lr), CriticSlot::new(c1, cfg.critic_lr)],
            log_alpha: cfg.init_alpha.ln(),
            alpha_opt: ScalarAdam::new(cfg.alpha_lr),
            updates: 0,
            rng: rng_for(cfg.seed, STREAM_UPDATE),
            actor,
            pool,
            ws: Workspace::default(),
            aux: Vec::new(),
            cfg,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    /// The actor network (outputs `[mean | log_std]`, `2 * act_dim` wide).
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The actor as a network on *raw* observations: [`Sac::actor`] with the
    /// observation standardisation (if any) folded into its first layer. What evaluation
    /// and export run.
    pub fn policy_net(&self) -> Mlp {
        match &self.cfg.obs_norm {
            Some(n) => self.actor.fold_input_affine(&n.shift, &n.scale),
            None => self.actor.clone(),
        }
    }

    /// Add a term to the actor loss (module docs), applied after those already added.
    pub fn add_actor_loss(&mut self, term: Box<dyn ActorAuxLoss>) {
        self.aux.push(term);
    }

    /// The attached auxiliary actor losses.
    pub fn actor_losses(&self) -> &[Box<dyn ActorAuxLoss>] {
        &self.aux
    }

    /// Critic `j` (0 or 1).
    pub fn critic(&self, j: usize) -> &Mlp {
        &self.critics[j].net
    }

    /// Target critic `j` (0 or 1).
    pub fn target_critic(&self, j: usize) -> &Mlp {
        &self.critics[j].target
    }

    /// Current entropy coefficient.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Gradient updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Position of the update-noise RNG (saved in checkpoints).
    pub fn rng_state(&self) -> RngState {
        RngState::of(&self.rng)
    }

    fn par(&self) -> Par {
        if self.cfg.threads > 1 {
            Par::Threads(self.cfg.threads)
        } else {
            Par::Seq
        }
    }

    /// The action for one observation, written into `action` (`act_dim` long, in
    /// `[-1, 1]`): `tanh(mean)` when `deterministic`, else a sample of the tanh-Gaussian
    /// policy using `rng`.
    pub fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        let ad = self.cfg.act_dim;
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        assert_eq!(action.len(), ad, "action length");
        let obs = match &self.cfg.obs_norm {
            Some(n) => {
                n.apply(obs, &mut self.ws.norm_obs);
                &self.ws.norm_obs[..]
            }
            None => obs,
        };
        let out = self.actor.forward(obs, 1, &mut self.ws.act_tape, Par::Seq);
        act_from(out, deterministic, rng, action);
    }

    /// `log pi(action | obs)` under the current actor.
    pub fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        assert_eq!(action.len(), self.cfg.act_dim, "action length");
        let obs = match &self.cfg.obs_norm {
            Some(n) => {
                n.apply(obs, &mut self.ws.norm_obs);
                &self.ws.norm_obs[..]
            }
            None => obs,
        };
        let out = self.actor.forward(obs, 1, &mut self.ws.act_tape, Par::Seq);
        crate::policy::squashed_gaussian::log_prob_of(out, action)
    }

    /// One gradient step on `batch` (see the module docs); returns losses and the
    /// per-transition |TD error|.
    pub fn update(&mut self, batch: &Batch) -> SacStats {
        let n = 2 * batch.size * self.cfg.act_dim;
        self.ws.noise.resize(n, 0.0);
        for e in self.ws.noise.iter_mut() {
            *e = self.rng.sample(StandardNormal);
        }
        let noise = core::mem::take(&mut self.ws.noise);
        let stats = self.update_with_noise(batch, &noise);
        self.ws.noise = noise;
        stats
    }

    /// [`Sac::update`] with explicit reparameterisation noise (`[2 * size x act_dim]`:
    /// rows for `s`, then rows for `s'`), for tests against a reference implementation.
    #[doc(hidden)]
    pub fn update_with_noise(&mut self, batch: &Batch, noise: &[f32]) -> SacStats {
        match self.pool.take() {
            Some(pool) => {
                let s = pool.install(|| self.update_inner(batch, noise));
                self.pool = Some(pool);
                s
            }
            None => self.update_inner(batch, noise),
        }
    }

    fn update_inner(&mut self, batch: &Batch, noise: &[f32]) -> SacStats {
        let (od, ad, b) = (self.cfg.obs_dim, self.cfg.act_dim, batch.size);
        assert!(b > 0, "empty batch");
        assert!(
            batch.obs.len() >= b * od
                && batch.next_obs.len() >= b * od
                && batch.actions.len() >= b * ad
                && batch.rewards.len() >= b
                && batch.terminated.len() >= b
                && batch.weights.len() >= b,
            "batch buffers shorter than its size {b}"
        );
        assert_eq!(noise.len(), 2 * b * ad, "noise length");
        let par = self.par();
        let two = self.cfg.threads > 1;
        let inv_b = 1.0 / b as f32;
        let gamma = self.cfg.gamma;
        // The networks' view of s and s' (standardised when configured).
        let (mut norm_obs, mut norm_next) =
            (core::mem::take(&mut self.ws.norm_obs), core::mem::take(&mut self.ws.norm_next));
        let (obs, next_obs): (&[f32], &[f32]) = match &self.cfg.obs_norm {
            Some(n) => {
                n.apply(&batch.obs[..b * od], &mut norm_obs);
                n.apply(&batch.next_obs[..b * od], &mut norm_next);
                (&norm_obs, &norm_next)
            }
            None => (&batch.obs[..b * od], &batch.next_obs[..b * od]),
        };
        let ws = &mut self.ws;

        // 1. Policy samples for s (rows 0..b) and s' (rows b..2b) in one forward pass.
        ws.actor_in.clear();
        ws.actor_in.extend_from_slice(obs);
        ws.actor_in.extend_from_slice(next_obs);
        let out = self.actor.forward(&ws.actor_in, 2 * b, &mut ws.actor_tape, par);
        ws.pi_act.resize(2 * b * ad, 0.0);
        ws.logp.resize(2 * b, 0.0);
        for (((row, e), a), lp) in out
            .chunks_exact(2 * ad)
            .zip(noise.chunks_exact(ad))
            .zip(ws.pi_act.chunks_exact_mut(ad))
            .zip(ws.logp.iter_mut())
        {
            let (mean, log_std) = row.split_at(ad);
            let mut s = 0.0;
            for (((&m, &ls), &e), a) in mean.iter().zip(log_std).zip(e).zip(a.iter_mut()) {
                let ls = clamp_log_std(ls);
                let u = m + ls.exp() * e;
                *a = u.tanh();
                s += log_density_term(e, ls, u);
            }
            *lp = s;
        }

        // 2. Entropy coefficient: read, then step.
        let alpha = self.log_alpha.exp();
        let mean_logp = ws.logp[..b].iter().sum::<f32>() * inv_b;
        let target_entropy = self.cfg.target_entropy();
        let alpha_loss = -(self.log_alpha * (mean_logp + target_entropy));
        if self.cfg.auto_alpha {
            self.alpha_opt.step(&mut self.log_alpha, -(mean_logp + target_entropy));
        }

        // 3. TD target from the target critics on (s', a').
        let cd = od + ad;
        ws.target_in.resize(b * cd, 0.0);
        for ((row, s), a) in
            ws.target_in.chunks_exact_mut(cd).zip(next_obs.chunks_exact(od)).zip(ws.pi_act[b * ad..].chunks_exact(ad))
        {
            row[..od].copy_from_slice(s);
            row[od..].copy_from_slice(a);
        }
        let [c0, c1] = &mut self.critics;
        let target_in = &ws.target_in;
        if two {
            rayon::join(|| c0.target_q(target_in, b, Par::Seq), || c1.target_q(target_in, b, Par::Seq));
        } else {
            c0.target_q(target_in, b, par);
            c1.target_q(target_in, b, par);
        }
        ws.y.resize(b, 0.0);
        for (i, y) in ws.y.iter_mut().enumerate() {
            let next_v = c0.qt[i].min(c1.qt[i]) - alpha * ws.logp[b + i];
            *y = batch.rewards[i] + gamma * (1.0 - batch.terminated[i]) * next_v;
        }

        // 4. Critic step on (s, a).
        ws.critic_in.resize(b * cd, 0.0);
        for ((row, s), a) in
            ws.critic_in.chunks_exact_mut(cd).zip(obs.chunks_exact(od)).zip(batch.actions.chunks_exact(ad))
        {
            row[..od].copy_from_slice(s);
            row[od..].copy_from_slice(a);
        }
        let (critic_in, y, w) = (&ws.critic_in, &ws.y, &batch.weights[..b]);
        let (l0, l1) = if two {
            rayon::join(|| c0.td_step(critic_in, b, y, w, Par::Seq), || c1.td_step(critic_in, b, y, w, Par::Seq))
        } else {
            (c0.td_step(critic_in, b, y, w, par), c1.td_step(critic_in, b, y, w, par))
        };
        let mean_q = c0.q.iter().zip(y).map(|(d, y)| d + y).sum::<f32>() * inv_b;
        let td_abs: Vec<f32> = c0.q.iter().zip(&c1.q).map(|(a, b)| 0.5 * (a.abs() + b.abs())).collect();

        // 5. Actor step against the updated critics.
        for (row, a) in ws.critic_in.chunks_exact_mut(cd).zip(ws.pi_act[..b * ad].chunks_exact(ad)) {
            row[od..].copy_from_slice(a);
        }
        let critic_in = &ws.critic_in;
        if two {
            rayon::join(|| c0.pi_q(critic_in, b, Par::Seq), || c1.pi_q(critic_in, b, Par::Seq));
        } else {
            c0.pi_q(critic_in, b, par);
            c1.pi_q(critic_in, b, par);
        }
        c0.sel.clear();
        c1.sel.clear();
        let mut actor_loss = 0.0f32;
        for i in 0..b {
            // The min routes the whole gradient to the smaller critic (first on ties).
            let first = c0.q[i] <= c1.q[i];
            let qmin = if first {
                c0.sel.push(i);
                c0.q[i]
            } else {
                c1.sel.push(i);
                c1.q[i]
            };
            actor_loss += alpha * ws.logp[i] - qmin;
        }
        actor_loss *= inv_b;
        let (s0, s1) = (core::mem::take(&mut c0.sel), core::mem::take(&mut c1.sel));
        if two {
            rayon::join(
                || c0.pi_grad(critic_in, b, &s0, -inv_b, od, ad, Par::Seq),
                || c1.pi_grad(critic_in, b, &s1, -inv_b, od, ad, Par::Seq),
            );
        } else {
            c0.pi_grad(critic_in, b, &s0, -inv_b, od, ad, par);
            c1.pi_grad(critic_in, b, &s1, -inv_b, od, ad, par);
        }
        (c0.sel, c1.sel) = (s0, s1);
        // dL/d(mean, log_std) of the tanh-Gaussian sample (see the module docs).
        ws.dactor.resize(b * 2 * ad, 0.0);
        let out = ws.actor_tape.layer_output(self.actor.layers.len() - 1);
        for (i, drow) in ws.dactor.chunks_exact_mut(2 * ad).enumerate() {
            let (dmean, dls) = drow.split_at_mut(ad);
            for j in 0..ad {
                let k = i * ad + j;
                let a = ws.pi_act[k];
                let dqa = c0.da[k] + c1.da[k];
                let du = alpha * 2.0 * a * inv_b + dqa * (1.0 - a * a);
                let ls_raw = out[i * 2 * ad + ad + j];
                let inside = (LOG_STD_MIN..=LOG_STD_MAX).contains(&ls_raw);
                dmean[j] = du;
                dls[j] = if inside { du * clamp_log_std(ls_raw).exp() * noise[k] - alpha * inv_b } else { 0.0 };
            }
        }
        let mut aux = Vec::with_capacity(self.aux.len());
        for term in &self.aux {
            let l = term.add(&out[..b * 2 * ad], batch, ad, &mut ws.dactor);
            actor_loss += l;
            aux.push((term.name(), l));
        }
        let grads = ws.actor_grads.get_or_insert_with(|| self.actor.zeros_like());
        self.actor.backward(&ws.actor_in, b, &mut ws.actor_tape, &ws.dactor, Some(grads), None, par);
        self.actor_opt.step(&mut self.actor, grads);

        (self.ws.norm_obs, self.ws.norm_next) = (norm_obs, norm_next);

        // 6. Targets.
        self.updates += 1;
        if self.updates.checked_rem(self.cfg.target_update_interval) == Some(0) {
            let tau = self.cfg.tau;
            for c in self.critics.iter_mut() {
                c.target.polyak_from(&c.net, tau);
            }
        }

        SacStats {
            critic_loss: l0 + l1,
            actor_loss,
            alpha,
            alpha_loss: if self.cfg.auto_alpha { alpha_loss } else { 0.0 },
            mean_q,
            entropy: -mean_logp,
            aux,
            td_abs,
        }
    }

    /// Gradients of the last update (actor, critic 0, critic 1), for tests.
    #[doc(hidden)]
    pub fn last_grads(&self) -> (Option<&Mlp>, &Mlp, &Mlp) {
        (self.ws.actor_grads.as_ref(), &self.critics[0].grads, &self.critics[1].grads)
    }

    /// Replace the networks and entropy coefficient (e.g. to mirror another
    /// implementation in a test); optimiser moments are reset.
    #[doc(hidden)]
    pub fn set_params(&mut self, actor: Mlp, critics: [Mlp; 2], targets: [Mlp; 2], log_alpha: f32) {
        assert_eq!(actor.sizes(), self.actor.sizes(), "actor shape");
        self.actor_opt = Adam::new(&actor, self.cfg.actor_lr);
        self.actor = actor;
        for ((slot, c), t) in self.critics.iter_mut().zip(critics).zip(targets) {
            assert_eq!(c.sizes(), slot.net.sizes(), "critic shape");
            *slot = CriticSlot::new(c, self.cfg.critic_lr);
            slot.target = t;
        }
        self.log_alpha = log_alpha;
        self.alpha_opt = ScalarAdam::new(self.cfg.alpha_lr);
    }
}

impl super::UpdateStats for SacStats {
    fn scalars(&self) -> Vec<(&'static str, f32)> {
        let mut v = vec![
            ("critic_loss", self.critic_loss),
            ("actor_loss", self.actor_loss),
            ("alpha", self.alpha),
            ("alpha_loss", self.alpha_loss),
            ("mean_q", self.mean_q),
            ("entropy", self.entropy),
        ];
        v.extend_from_slice(&self.aux);
        v
    }

    fn td_abs(&self) -> &[f32] {
        &self.td_abs
    }
}

impl super::Algorithm for Sac {
    const NAME: &'static str = "sac";
    type Config = SacConfig;
    type Stats = SacStats;

    /// SB3's SAC with the run's shapes, widths, one learning rate for actor, critics and
    /// entropy coefficient, discount, Polyak coefficient, threads, seed and observation
    /// standardisation.
    fn base_config(ctx: &super::LearnerContext) -> SacConfig {
        SacConfig {
            obs_dim: ctx.obs_dim,
            act_dim: ctx.act_dim,
            hidden: ctx.hidden.clone(),
            actor_lr: ctx.lr,
            critic_lr: ctx.lr,
            alpha_lr: ctx.lr,
            gamma: ctx.gamma,
            tau: ctx.tau,
            threads: ctx.threads,
            seed: ctx.seed,
            obs_norm: ctx.obs_norm.clone(),
            ..SacConfig::default()
        }
    }

    fn build(cfg: SacConfig) -> Result<Self, super::AlgoError> {
        Ok(Sac::new(cfg)?)
    }

    fn config(&self) -> &SacConfig {
        &self.cfg
    }

    fn save(&self, path: &std::path::Path) -> Result<(), super::AlgoError> {
        Ok(Sac::save(self, path)?)
    }

    fn load(path: &std::path::Path) -> Result<Self, super::AlgoError> {
        Ok(Sac::load(path)?)
    }

    fn add_actor_loss(&mut self, term: Box<dyn ActorAuxLoss>) -> Result<(), super::AlgoError> {
        Sac::add_actor_loss(self, term);
        Ok(())
    }
}

impl crate::policy::Policy for Sac {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.cfg.act_dim
    }

    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        Sac::act(self, obs, deterministic, rng, action)
    }

    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        Sac::log_prob(self, obs, action)
    }

    fn deterministic_net(&self) -> Option<Mlp> {
        Some(self.policy_net())
    }
}

impl super::OffPolicy for Sac {
    fn update(&mut self, batch: &Batch) -> SacStats {
        Sac::update(self, batch)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn small_cfg() -> SacConfig {
        SacConfig { obs_dim: 3, act_dim: 2, hidden: vec![16, 16], seed: 5, ..SacConfig::default() }
    }

    pub(crate) fn batch(n: usize, od: usize, ad: usize, seed: u64) -> Batch {
        let mut r = rng_for(seed, 0);
        let mut b = Batch::with_capacity(n, od, ad);
        for v in b.obs.iter_mut().chain(b.next_obs.iter_mut()).chain(b.actions.iter_mut()) {
            *v = r.random_range(-1.0..1.0);
        }
        for v in b.rewards.iter_mut() {
            *v = r.random_range(-2.0..0.0);
        }
        b.terminated[0] = 1.0;
        b
    }

    #[test]
    fn config_validation_names_the_field() {
        let e = Sac::new(SacConfig { tau: 0.0, ..SacConfig::default() }).unwrap_err();
        assert!(e.to_string().contains("tau"), "{e}");
        let e = Sac::new(SacConfig { hidden: vec![], ..SacConfig::default() }).unwrap_err();
        assert!(e.to_string().contains("hidden"), "{e}");
        let e = Sac::new(SacConfig { gamma: f32::NAN, ..SacConfig::default() }).unwrap_err();
        assert!(e.to_string().contains("gamma"), "{e}");
    }

    #[test]
    fn same_seed_same_updates_and_actions_in_bounds() {
        let run = |threads: usize| {
            let mut s = Sac::new(SacConfig { threads, ..small_cfg() }).unwrap();
            let b = batch(32, 3, 2, 1);
            let mut last = SacStats::default();
            for _ in 0..5 {
                last = s.update(&b);
            }
            let mut r = rng_for(0, 9);
            let mut a = [0.0f32; 2];
            s.act(&[0.1, 0.2, 0.3], false, &mut r, &mut a);
            assert!(a.iter().all(|v| v.abs() <= 1.0));
            (last, s.actor().clone(), a)
        };
        let (s1, a1, x1) = run(1);
        let (s2, a2, x2) = run(1);
        assert_eq!(s1, s2);
        assert_eq!(a1, a2);
        assert_eq!(x1, x2);
        assert_eq!(s1.td_abs.len(), 32);
        assert!(s1.critic_loss.is_finite() && s1.actor_loss.is_finite());
        // Two threads do the same arithmetic in the same order per critic.
        let (s3, a3, _) = run(2);
        assert!((s3.critic_loss - s1.critic_loss).abs() <= 1e-4 * s1.critic_loss.abs().max(1.0));
        for (p, q) in a3.params().zip(a1.params()) {
            for (x, y) in p.iter().zip(q) {
                assert!((x - y).abs() < 1e-4, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn alpha_falls_when_entropy_is_above_target() {
        // A fresh policy has std ~ 1 per dimension: entropy far above -act_dim... so the
        // coefficient must shrink, as in SB3's first updates.
        let mut s = Sac::new(small_cfg()).unwrap();
        let b = batch(64, 3, 2, 2);
        let a0 = s.alpha();
        for _ in 0..10 {
            s.update(&b);
        }
        assert!(s.alpha() < a0, "{} !< {a0}", s.alpha());
    }

    #[test]
    fn standardised_agent_acts_like_its_folded_policy_net() {
        let norm = ObsNorm { shift: vec![0.5, -0.2, 0.1], scale: vec![0.1, 2.0, 0.02] };
        let mut s = Sac::new(SacConfig { obs_norm: Some(norm.clone()), ..small_cfg() }).unwrap();
        let mut b = batch(32, 3, 2, 8);
        // A fourth of the rows are human and behaviour cloning is on, so both paths of
        // the update run.
        b.takeover.iter_mut().step_by(4).for_each(|d| *d = 1.0);
        s.add_actor_loss(Box::new(crate::algo::aux::BehaviourCloning::new(1.0).unwrap()));
        for _ in 0..3 {
            s.update(&b);
        }
        let net = s.policy_net();
        let mut tape = Tape::default();
        let mut r = rng_for(0, 0);
        for obs in [[0.52f32, 0.0, 0.1], [0.3, 1.0, 0.13]] {
            let mut a = [0.0f32; 2];
            s.act(&obs, true, &mut r, &mut a);
            let out = net.forward(&obs, 1, &mut tape, Par::Seq);
            for j in 0..2 {
                assert!((a[j] - out[j].tanh()).abs() < 1e-5, "{a:?} vs {out:?}");
            }
        }
        // Invalid statistics are refused at construction.
        let bad_scale = ObsNorm { scale: vec![1.0, 0.0, 1.0], ..norm.clone() };
        let e = Sac::new(SacConfig { obs_norm: Some(bad_scale), ..small_cfg() }).unwrap_err();
        assert!(e.to_string().contains("obs_norm"), "{e}");
        let short = ObsNorm { shift: vec![0.0; 2], ..norm };
        assert!(Sac::new(SacConfig { obs_norm: Some(short), ..small_cfg() }).is_err());
    }

    #[test]
    fn the_policy_view_matches_the_frozen_folded_actor() {
        use crate::policy::{Policy, SquashedGaussian};
        let norm = ObsNorm { shift: vec![0.5, -0.2, 0.1], scale: vec![0.1, 2.0, 0.5] };
        let mut s = Sac::new(SacConfig { obs_norm: Some(norm), ..small_cfg() }).unwrap();
        s.update(&batch(16, 3, 2, 1));
        let mut frozen = SquashedGaussian::new(s.policy_net());
        assert_eq!((Policy::obs_dim(&s), Policy::act_dim(&s)), (3, 2));
        let mut r = rng_for(0, 1);
        for obs in [[0.52f32, 0.0, 0.1], [0.3, 1.0, 0.13], [0.9, -0.5, 0.0]] {
            let (mut a, mut f) = ([0.0f32; 2], [0.0f32; 2]);
            Policy::act(&mut s, &obs, true, &mut r, &mut a);
            frozen.act(&obs, true, &mut r, &mut f);
            for j in 0..2 {
                assert!((a[j] - f[j]).abs() < 1e-5, "{a:?} vs {f:?}");
            }
            Policy::act(&mut s, &obs, false, &mut r, &mut a);
            let (lp, lf) = (Policy::log_prob(&mut s, &obs, &a), frozen.log_prob(&obs, &a));
            assert!(lp.is_finite() && (lp - lf).abs() < 1e-3 * lp.abs().max(1.0), "{lp} vs {lf}");
        }
        assert!(Policy::deterministic_net(&s).is_some());
    }

    #[test]
    fn save_and_load_through_the_trait_continue_the_same_updates() {
        use crate::algo::{Algorithm, UpdateStats};
        let dir = std::env::temp_dir().join(format!("rail-sac-trait-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("sac.safetensors");
        let b = batch(16, 3, 2, 2);
        let mut a = <Sac as Algorithm>::build(small_cfg()).unwrap();
        a.update(&b);
        Algorithm::add_actor_loss(&mut a, Box::new(crate::algo::BehaviourCloning::new(1.0).unwrap())).unwrap();
        Algorithm::save(&a, &p).unwrap();
        let mut l = <Sac as Algorithm>::load(&p).unwrap();
        assert_eq!(Algorithm::config(&l), Algorithm::config(&a));
        // The auxiliary loss is the run's: it is not in the file.
        assert!(l.actor_losses().is_empty());
        a.aux.clear();
        assert_eq!(a.update(&b), l.update(&b));
        let st = l.update(&b);
        let names: Vec<&str> = st.scalars().iter().map(|p| p.0).collect();
        assert_eq!(names, ["critic_loss", "actor_loss", "alpha", "alpha_loss", "mean_q", "entropy"]);
        assert_eq!(UpdateStats::td_abs(&st).len(), 16);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_base_config_takes_the_shared_settings() {
        use crate::algo::{Algorithm, LearnerContext};
        let ctx = LearnerContext {
            obs_dim: 7,
            act_dim: 2,
            hidden: vec![4, 4],
            lr: 0.5,
            gamma: 0.9,
            tau: 0.1,
            threads: 2,
            seed: 9,
            obs_norm: None,
        };
        let c = Sac::base_config(&ctx);
        assert_eq!((c.obs_dim, c.act_dim, c.hidden.clone(), c.seed, c.threads), (7, 2, vec![4, 4], 9, 2));
        assert_eq!((c.actor_lr, c.critic_lr, c.alpha_lr, c.gamma, c.tau), (0.5, 0.5, 0.5, 0.9, 0.1));
        assert_eq!(
            SacConfig { obs_dim: 3, act_dim: 1, hidden: vec![256, 256], ..c.clone() },
            SacConfig {
                actor_lr: 0.5,
                critic_lr: 0.5,
                alpha_lr: 0.5,
                gamma: 0.9,
                tau: 0.1,
                threads: 2,
                seed: 9,
                ..SacConfig::default()
            },
            "everything else is SB3's default"
        );
    }

    #[test]
    fn critic_learns_a_constant_reward() {
        // Terminal transitions with reward 1: Q must approach 1 and the TD errors shrink.
        let mut s = Sac::new(SacConfig { hidden: vec![32, 32], ..small_cfg() }).unwrap();
        let mut b = batch(64, 3, 2, 3);
        b.rewards.fill(1.0);
        b.terminated.fill(1.0);
        let first = s.update(&b);
        let mut last = first.clone();
        for _ in 0..300 {
            last = s.update(&b);
        }
        assert!((last.mean_q - 1.0).abs() < 0.05, "mean Q {}", last.mean_q);
        let m0: f32 = first.td_abs.iter().sum();
        let m1: f32 = last.td_abs.iter().sum();
        assert!(m1 < 0.1 * m0, "{m1} vs {m0}");
    }
}
