//! Soft Actor-Critic on CPU: tanh-Gaussian actor, twin critics with Polyak-averaged
//! targets, automatic entropy tuning.
//!
//! The update follows Stable-Baselines3's `SAC.train` step for step, so hyperparameters
//! carry over and its results are a fair reference:
//! 1. sample `a_pi ~ pi(.|s)` with the current actor (reparameterised, noise from the
//!    agent's own seeded RNG);
//! 2. entropy coefficient: `alpha = exp(log_alpha)` is read *before* its Adam step on
//!    `-(log_alpha * (log pi(a_pi|s) + target_entropy)).mean()`;
//! 3. target `y = r + gamma^m (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s'))`
//!    with `a' ~ pi(.|s')` and `m` the row's [`Batch::bootstrap_steps`] (1 but for an
//!    n-step replay, whose `r` is then the discounted sum);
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
//! # Human-in-the-loop terms
//! [`SacConfig::hitl`] ([`HitlConfig`]) adds what HACO, PVP and RAIL's learner need on
//! top of that update, each off by default (then the update is SB3's bit for bit):
//! - `reward = false` trains the critics with the reward set to 0 (HACO's `no_reward`);
//!   `reward_scale` multiplies it otherwise (1: SAC's);
//! - a **proxy term** on the batch's takeover rows ([`Proxy`]): the critic input gets
//!   one extra row `(s, a_agent)` per takeover row, and each critic's loss adds HACO's
//!   `-beta mean[I (Q(s, a_human) - Q(s, a_agent))]` or PVP's bounded
//!   `(beta / 2) mean[I ((Q(s, a_human) - B)^2 + (Q(s, a_agent) + B)^2)]` (means over
//!   the whole batch, not importance-weighted);
//! - a twin **cost critic on the agent's action** `Q_c(s, a_agent)` with target
//!   `c + gamma (1 - d) min_j Qbar_c,j(s', a')` (no entropy term; `c` the takeover cost
//!   or the environment's cost, [`CostSignal`]), and `+ cost_weight min_j Q_c,j(s, a~)`
//!   in the actor loss: the takeover is charged to the action that caused it, not to
//!   the human's correction;
//! - SAC-Lag ([`SacConfig::lagrangian`], [`SacLagrange`]): the cost term's weight is a
//!   learned multiplier `lambda >= 0` instead of `cost_weight`, updated after each actor
//!   step by projected gradient ascent on `lambda (E[max_j Q_c,j(s, a~)] - d_Q)`,
//!   `lambda <- max(0, lambda + lambda_lr (mean Q_c - d_Q))` (Ha et al. 2020's
//!   constrained SAC; the limit `d_Q` on the discounted cost to go); with the
//!   environment's cost ([`CostSignal::Environment`]) this is safe RL's SAC-Lag. Its cost
//!   critics are pessimistic: the larger of the twin, in the target and the actor term
//!   (the twin minimum underestimates a cost as it does a value, and a constraint checked
//!   on an underestimate is met while it is broken: measured on the driving world, the
//!   minimum's mean cost value sat at -0.09 with 71 % of training episodes ending in a
//!   collision, and the multiplier never left 0);
//! - `human_fraction`, which the runner reads ([`crate::algo::OffPolicy::human_fraction`])
//!   to sample balanced batches.
//!
//! # Critic layer normalisation
//! With [`SacConfig::critic_layer_norm`] every hidden layer of each critic (reward and
//! cost) is layer-normalised before its ReLU ([`crate::nn::LayerNorm`]), as RLPD's and
//! DroQ's critics are: it bounds how far a critic extrapolates to actions it has not
//! seen, which is what breaks SAC when it takes more than one update per sample. The
//! actor is not normalised (rail-core's exported actor has no such layer).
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
use crate::policy::obs_norm::standardised;
use crate::policy::squashed_gaussian::{act_from, clamp_log_std, log_density_term, LOG_STD_MAX, LOG_STD_MIN};
use crate::rng::{rng_for, RngState, TrainRng};
use rand::Rng;
use rand_distr::StandardNormal;

mod config;
mod critic;
#[cfg(test)]
pub(crate) mod tests;
mod traits;

pub use config::{CostSignal, HitlConfig, Proxy, SacConfig, SacError, SacLagrange};
use critic::{CriticSlot, ProxyRows, Twin};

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
    /// The proxy term of the critic loss on takeover rows (summed over the twin
    /// critics; `None` without one).
    pub proxy_loss: Option<f32>,
    /// `0.5 sum_j mean(w (Q_c,j(s, a_agent) - y_c)^2)` of the cost critics (`None`
    /// without them).
    pub cost_critic_loss: Option<f32>,
    /// `mean(min_j Q_c,j(s, a~))` under the current policy, the cost term of the actor
    /// loss before its weight (`None` without cost critics).
    pub mean_cost_q: Option<f32>,
    /// SAC-Lag's multiplier after this update (`None` without one).
    pub lambda: Option<f32>,
    /// Each attached auxiliary actor loss by name, in the order attached (included in
    /// `actor_loss`).
    pub aux: Vec<(&'static str, f32)>,
    /// Per transition, `(|Q_1 - y| + |Q_2 - y|) / 2`: the TD error that prioritized
    /// replay turns into priorities.
    pub td_abs: Vec<f32>,
}

/// The SAC agent: networks, optimisers, entropy coefficient, update counter and the RNG
/// of its update noise. See the module docs for the update.
#[derive(Debug)]
pub struct Sac {
    cfg: SacConfig,
    pub(crate) actor: Mlp,
    pub(crate) actor_opt: Adam,
    pub(crate) critics: [CriticSlot; 2],
    /// The twin cost critics on the agent's action ([`HitlConfig::cost_critic`]).
    pub(crate) cost: Option<Box<[CriticSlot; 2]>>,
    pub(crate) log_alpha: f32,
    pub(crate) alpha_opt: ScalarAdam,
    /// SAC-Lag's multiplier (unused without [`SacConfig::lagrangian`]).
    pub(crate) lambda: f32,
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
    agent_in: Vec<f32>,
    yc: Vec<f32>,
    human_rows: Vec<usize>,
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
        let ln = cfg.critic_layer_norm;
        let c0 = Mlp::with_norm(&sizes, ln, &mut init);
        let c1 = Mlp::with_norm(&sizes, ln, &mut init);
        // Drawn after the reward critics, so plain SAC's initialisation is unchanged.
        let cost = cfg.hitl.cost_critic.map(|_| {
            let q0 = Mlp::with_norm(&sizes, ln, &mut init);
            let q1 = Mlp::with_norm(&sizes, ln, &mut init);
            Box::new([CriticSlot::new(q0, cfg.critic_lr), CriticSlot::new(q1, cfg.critic_lr)])
        });
        let pool = if cfg.threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(cfg.threads).build();
            Some(pool.map_err(|e| SacError::ThreadPool(e.to_string()))?)
        } else {
            None
        };
        Ok(Self {
            actor_opt: Adam::new(&actor, cfg.actor_lr),
            critics: [CriticSlot::new(c0, cfg.critic_lr), CriticSlot::new(c1, cfg.critic_lr)],
            cost,
            log_alpha: cfg.init_alpha.ln(),
            alpha_opt: ScalarAdam::new(cfg.alpha_lr),
            lambda: cfg.lagrangian.as_ref().map_or(0.0, |l| l.lambda_init),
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

    /// SAC-Lag's multiplier (`None` without [`SacConfig::lagrangian`]).
    pub fn lambda(&self) -> Option<f32> {
        self.cfg.lagrangian.as_ref().map(|_| self.lambda)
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
        let obs = standardised(&self.cfg.obs_norm, obs, &mut self.ws.norm_obs);
        let out = self.actor.forward(obs, 1, &mut self.ws.act_tape, Par::Seq);
        act_from(out, deterministic, rng, action);
    }

    /// [`Sac::act`] with `deterministic = false`, also writing `tanh(mean)` into `mean`
    /// and `exp(log_std)` (clamped as in the policy) into `std`, from the one forward
    /// pass.
    pub fn act_with_stats<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) {
        let ad = self.cfg.act_dim;
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        assert!(action.len() == ad && mean.len() == ad && std.len() == ad, "action lengths");
        let obs = standardised(&self.cfg.obs_norm, obs, &mut self.ws.norm_obs);
        let out = self.actor.forward(obs, 1, &mut self.ws.act_tape, Par::Seq);
        for j in 0..ad {
            mean[j] = out[j].tanh();
            std[j] = clamp_log_std(out[ad + j]).exp();
        }
        act_from(out, false, rng, action);
    }

    /// `log pi(action | obs)` under the current actor.
    pub fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        assert_eq!(obs.len(), self.cfg.obs_dim, "observation length");
        assert_eq!(action.len(), self.cfg.act_dim, "action length");
        let obs = standardised(&self.cfg.obs_norm, obs, &mut self.ws.norm_obs);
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
                && batch.bootstrap_steps.len() >= b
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
        let twin = Twin { two, par };
        let target_in = &ws.target_in;
        twin.both(&mut self.critics, |c, par| c.target_q(target_in, b, par));
        let [c0, c1] = &self.critics;
        ws.y.resize(b, 0.0);
        let reward_scale = if self.cfg.hitl.reward { self.cfg.hitl.reward_scale } else { 0.0 };
        // `gamma^1` is `gamma` exactly, so one-step rows train as before.
        let discount = |i: usize| gamma.powi(batch.bootstrap_steps[i] as i32);
        for (i, y) in ws.y.iter_mut().enumerate() {
            let next_v = c0.qt[i].min(c1.qt[i]) - alpha * ws.logp[b + i];
            let r = reward_scale * batch.rewards[i];
            *y = r + discount(i) * (1.0 - batch.terminated[i]) * next_v;
        }
        // Cost target `c + gamma^m (1 - d) min_j Qbar_c,j(s', a')` (no entropy term, as
        // HACO's), on the agent's action; SAC-Lag's takes the larger of the two, so that the
        // constraint it checks is not met by the twin minimum's underestimate.
        let pessimistic = self.cfg.lagrangian.is_some();
        if let (Some(cc), Some(signal)) = (self.cost.as_deref_mut(), self.cfg.hitl.cost_critic) {
            twin.both(cc, |c, par| c.target_q(target_in, b, par));
            let c = match signal {
                CostSignal::Takeover => &batch.takeover_cost,
                CostSignal::Environment => &batch.costs,
            };
            let [k0, k1] = &*cc;
            ws.yc.resize(b, 0.0);
            for (i, y) in ws.yc.iter_mut().enumerate() {
                let next = if pessimistic { k0.qt[i].max(k1.qt[i]) } else { k0.qt[i].min(k1.qt[i]) };
                *y = c[i] + discount(i) * (1.0 - batch.terminated[i]) * next;
            }
            ws.agent_in.resize(b * cd, 0.0);
            for ((row, s), a) in
                ws.agent_in.chunks_exact_mut(cd).zip(obs.chunks_exact(od)).zip(batch.agent_actions.chunks_exact(ad))
            {
                row[..od].copy_from_slice(s);
                row[od..].copy_from_slice(a);
            }
        }

        // 4. Critic step on (s, a), with the proxy rows (s, a_agent) of the takeover rows
        // after the batch's rows.
        let hitl = &self.cfg.hitl;
        ws.human_rows.clear();
        if hitl.proxy != Proxy::None {
            ws.human_rows.extend((0..b).filter(|&i| batch.takeover[i] > 0.0));
        }
        let h = ws.human_rows.len();
        ws.critic_in.resize((b + h) * cd, 0.0);
        for ((row, s), a) in
            ws.critic_in.chunks_exact_mut(cd).zip(obs.chunks_exact(od)).zip(batch.actions.chunks_exact(ad))
        {
            row[..od].copy_from_slice(s);
            row[od..].copy_from_slice(a);
        }
        for (k, &i) in ws.human_rows.iter().enumerate() {
            let row = &mut ws.critic_in[(b + k) * cd..(b + k + 1) * cd];
            row[..od].copy_from_slice(&obs[i * od..(i + 1) * od]);
            row[od..].copy_from_slice(&batch.agent_actions[i * ad..(i + 1) * ad]);
        }
        let proxy = (hitl.proxy != Proxy::None).then_some(ProxyRows {
            kind: hitl.proxy,
            weight: hitl.proxy_weight,
            bound: hitl.proxy_bound,
            human: &ws.human_rows,
        });
        let has_proxy = proxy.is_some();
        let (critic_in, y, w, p) = (&ws.critic_in, &ws.y, &batch.weights[..b], proxy.as_ref());
        let ((l0, p0), (l1, p1)) = twin.both(&mut self.critics, |c, par| c.td_step(critic_in, b, y, w, p, par));
        let cost_critic_loss = self.cost.as_deref_mut().map(|cc| {
            let (agent_in, yc) = (&ws.agent_in, &ws.yc);
            let ((m0, _), (m1, _)) = twin.both(cc, |c, par| c.td_step(agent_in, b, yc, w, None, par));
            m0 + m1
        });
        let [c0, c1] = &self.critics;
        let mean_q = c0.q.iter().zip(y).map(|(d, y)| d + y).sum::<f32>() * inv_b;
        let td_abs: Vec<f32> = c0.q.iter().zip(&c1.q).map(|(a, b)| 0.5 * (a.abs() + b.abs())).collect();

        // 5. Actor step against the updated critics: `alpha log pi - min_j Q_j` (the min
        // routes the whole gradient to the smaller critic, the first on ties), plus
        // `cost_weight min_j Q_c,j` with cost critics.
        for (row, a) in ws.critic_in.chunks_exact_mut(cd).zip(ws.pi_act[..b * ad].chunks_exact(ad)) {
            row[od..].copy_from_slice(a);
        }
        let critic_in = &ws.critic_in[..b * cd];
        let mut actor_loss = 0.0f32;
        let logp = &ws.logp;
        twin.select_term(&mut self.critics, critic_in, b, -inv_b, od, ad, false, |i, q| {
            actor_loss += alpha * logp[i] - q
        });
        actor_loss *= inv_b;
        let mut mean_cost_q = None;
        if let Some(cc) = self.cost.as_deref_mut() {
            let wc = if self.cfg.lagrangian.is_some() { self.lambda } else { self.cfg.hitl.cost_weight };
            let mut sum = 0.0f32;
            twin.select_term(cc, critic_in, b, wc * inv_b, od, ad, pessimistic, |_, q| sum += q);
            actor_loss += wc * sum * inv_b;
            mean_cost_q = Some(sum * inv_b);
            let [k0, k1] = &*cc;
            for (d, (&e0, &e1)) in self.critics[0].da.iter_mut().zip(k0.da.iter().zip(&k1.da)) {
                *d += e0 + e1;
            }
        }
        let [c0, c1] = &self.critics;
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

        // SAC-Lag: the multiplier's ascent step on the constraint the actor just saw.
        let lambda = match (&self.cfg.lagrangian, mean_cost_q) {
            (Some(l), Some(q)) => {
                self.lambda = (self.lambda + l.lambda_lr * (q - l.cost_limit)).max(0.0);
                Some(self.lambda)
            }
            _ => None,
        };

        // 6. Targets.
        self.updates += 1;
        if self.updates.checked_rem(self.cfg.target_update_interval) == Some(0) {
            let tau = self.cfg.tau;
            let cost = self.cost.as_deref_mut().into_iter().flatten();
            for c in self.critics.iter_mut().chain(cost) {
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
            proxy_loss: has_proxy.then_some(p0 + p1),
            cost_critic_loss,
            mean_cost_q,
            lambda,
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
