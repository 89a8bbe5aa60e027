//! Replay buffer with RAIL's per-transition annotations and risk-prioritized sampling.
//!
//! A fixed-capacity ring (struct of arrays, allocated once) holds, per transition,
//! `(s, u, r, c, s', terminated)` where `u` is the action the environment executed, plus
//! the annotations of the RAIL loop: the policy's proposal `a`, the
//! shield's action `a~`, the IRS, the cue vector `c`, the dominant cue `i*`, the bandit
//! arm `k`, the authority `alpha`, and flags (takeover, first step of a takeover, shield
//! active, safety event, attack active, input flagged by the core, time-limit cut).
//!
//! # Risk-prioritized sampling
//! With [`PriorityConfig`], slot `i` is drawn with probability `P(i) = p_i / sum_j p_j`,
//!
//! ```text
//! p_i = (|delta_i| + c_irs * IRS_i + c_to * takeover_i + eps) ^ a
//! ```
//!
//! `|delta_i|` is the last TD error SAC reported for it (a new transition gets the
//! largest TD error seen so far, so it is replayed at least about once), `takeover_i` is 1
//! on steps where the human drove. With the defaults (`c_to = 2`, `c_irs = 1`, IRS at most
//! ~0.71 with the paper's cue weights, `eps = 0.01`, `a = 0.6`) and equal TD errors a
//! takeover step outranks any non-takeover step, a high-IRS near miss outranks a calm
//! step, and a calm step with zero TD error keeps priority `eps^a ~ 0.063`, small but not
//! zero. Draws are stratified (one per equal-mass segment of the total), and each sample
//! carries the importance weight `w_i = (N P(i))^-beta / max_batch w` with `beta`
//! annealed linearly from `beta0` to 1 over `beta_steps` sampled batches, which the
//! critic loss multiplies in. Without a priority config sampling is uniform with weight 1.
//!
//! # Balanced sampling
//! [`Replay::sample_balanced`] draws `min(max_human, human rows)` rows uniformly from the
//! rows where the human drove and the rest uniformly from the agent's rows, as HACO's
//! two-buffer sampler does, with weight 1 (priorities are not used). The human rows are
//! tracked in a [`CountTree`], a function of the stored flags alone.
//!
//! With [`ReplayConfig::balanced_priority`] it splits the batch the same way but draws
//! each part by the risk priorities above, within its own group: with `p_i` the priority
//! and `G` the group (the human's rows or the agent's) of slot `i`, `P(i | G) = p_i /
//! sum_{j in G} p_j`, stratified per part, with the weight `(N_G P(i | G))^-beta`
//! normalised by the batch's largest. Each group's priorities then sit in a sum tree of
//! their own (the other group's slots at 0), kept beside the one over all slots.
//!
//! # n-step returns
//! With [`ReplayConfig::n_step`] a sampled row `t` reaches up to `n` steps ahead along
//! its episode: with `m` the steps taken (it stops after a terminal step, at the
//! episode's end, and at the newest stored step), the batch holds
//! `r_t + gamma r_{t+1} + ... + gamma^{m-1} r_{t+m-1}` (the safety cost and the takeover
//! cost summed the same way), `s_{t+m}` as the next observation, the last step's
//! `terminated`, and `m` in [`Batch::bootstrap_steps`]; the action, the flags and the
//! priorities stay row `t`'s. A stored step continues the one before it when it sits in
//! the next slot and its observation is that step's next observation, so nothing about
//! episodes needs storing. The sums use no off-policy correction (as Rainbow's and
//! DrQ-v2's n-step targets).

use super::count_tree::CountTree;
use super::sumtree::SumTree;
use super::Batch;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Number of risk cues (curvature, TTC, OOD), as in rail-core.
pub const NUM_CUES: usize = 3;

/// Marks "no arm chosen" (authority 0) in [`RailAnnotation::arm`] storage.
const NO_ARM: u8 = u8::MAX;

/// The longest n-step sum [`NStep`] allows.
pub const MAX_N_STEP: usize = 64;

/// Boolean facts about one transition.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransitionFlags {
    /// The human drove this step (the executed action is the human's).
    pub takeover: bool,
    /// This step is the first of a takeover (where HACO charges the takeover cost).
    pub takeover_start: bool,
    /// The shield had authority (`alpha > 0`).
    pub shield_active: bool,
    /// A safety event happened (crash or out of road, `cost > 0`).
    pub safety_event: bool,
    /// An attack burst was active.
    pub attack_active: bool,
    /// rail-core flagged an input of this step as invalid.
    pub input_flagged: bool,
    /// The episode was cut by a time limit after this step (not a terminal state).
    pub truncated: bool,
}

impl TransitionFlags {
    /// Packed into one byte.
    pub fn to_bits(self) -> u8 {
        [
            self.takeover,
            self.takeover_start,
            self.shield_active,
            self.safety_event,
            self.attack_active,
            self.input_flagged,
            self.truncated,
        ]
        .iter()
        .enumerate()
        .fold(0u8, |acc, (i, &f)| acc | ((f as u8) << i))
    }

    /// Unpacked from [`TransitionFlags::to_bits`].
    pub fn from_bits(b: u8) -> Self {
        let f = |i: u8| b & (1 << i) != 0;
        Self {
            takeover: f(0),
            takeover_start: f(1),
            shield_active: f(2),
            safety_event: f(3),
            attack_active: f(4),
            input_flagged: f(5),
            truncated: f(6),
        }
    }
}

/// What the RAIL loop knows about a step besides `(s, u, r, s')`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RailAnnotation<'a> {
    /// The policy's proposed action `a_t`.
    pub policy_action: &'a [f32],
    /// The shield's action `a~_t` (equal to `a_t` when no shield acted).
    pub shield_action: &'a [f32],
    /// Intrusion risk score `IRS_t` in `[0, 1]`.
    pub irs: f32,
    /// Cue vector `c_t = [r_curv, r_ttc, r_ood]`.
    pub cues: [f32; NUM_CUES],
    /// Dominant cue `i* = argmax_i w_i r_i`.
    pub dominant_cue: u8,
    /// Bandit arm `k_t`, `None` when the shield had no authority.
    pub arm: Option<u8>,
    /// Authority `alpha_t` in `[0, 1]`.
    pub alpha: f32,
    /// Flags of the step.
    pub flags: TransitionFlags,
    /// Takeover cost charged on this step (HACO's; non-zero only on a takeover's first
    /// step).
    pub takeover_cost: f32,
}

/// One transition to store.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// Observation `s_t`.
    pub obs: &'a [f32],
    /// Executed action `u_t` (what SAC's critics learn from).
    pub action: &'a [f32],
    /// Reward.
    pub reward: f32,
    /// Safety cost.
    pub cost: f32,
    /// Next observation `s_{t+1}`.
    pub next_obs: &'a [f32],
    /// `s_{t+1}` is terminal (not a time-limit cut).
    pub terminated: bool,
    /// RAIL annotations; `None` for plain RL (policy and shield action = `u`, risk 0).
    pub rail: Option<RailAnnotation<'a>>,
}

/// An owned copy of a stored transition's annotations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoredAnnotation {
    /// Policy action `a`.
    pub policy_action: Vec<f32>,
    /// Shield action `a~`.
    pub shield_action: Vec<f32>,
    /// IRS.
    pub irs: f32,
    /// Cues.
    pub cues: [f32; NUM_CUES],
    /// Dominant cue.
    pub dominant_cue: u8,
    /// Arm, if any.
    pub arm: Option<u8>,
    /// Authority.
    pub alpha: f32,
    /// Flags.
    pub flags: TransitionFlags,
    /// Safety cost.
    pub cost: f32,
    /// Takeover cost.
    pub takeover_cost: f32,
}

/// Settings of risk-prioritized sampling (see the module docs for the formula).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriorityConfig {
    /// Priority exponent `a` (0 = uniform, 1 = fully proportional).
    pub exponent: f32,
    /// Weight `c_irs` of the IRS term.
    pub irs_weight: f32,
    /// Weight `c_to` of the takeover term.
    pub takeover_weight: f32,
    /// Floor `eps` that keeps every priority positive.
    pub eps: f32,
    /// Initial importance-sampling exponent `beta0`.
    pub beta0: f32,
    /// Number of sampled batches over which `beta` rises linearly to 1.
    pub beta_steps: u64,
}

impl Default for PriorityConfig {
    fn default() -> Self {
        Self { exponent: 0.6, irs_weight: 1.0, takeover_weight: 2.0, eps: 0.01, beta0: 0.4, beta_steps: 30_000 }
    }
}

/// Shape and sampling mode of a [`Replay`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayConfig {
    /// Maximum number of transitions; the oldest is overwritten past it.
    pub capacity: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Risk-prioritized sampling; `None` samples uniformly.
    pub priority: Option<PriorityConfig>,
    /// [`Replay::sample_balanced`] draws each part by the priorities within its group
    /// instead of uniformly (module docs). Needs `priority`.
    #[serde(default)]
    pub balanced_priority: bool,
    /// n-step returns in sampled batches (module docs); `None`: one step.
    #[serde(default)]
    pub n_step: Option<NStep>,
}

/// How far a sampled row reaches ahead ([`ReplayConfig::n_step`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NStep {
    /// The most steps a row sums over (`n`, at least 1).
    pub steps: usize,
    /// The discount of the sums: the learner's.
    pub gamma: f32,
}

/// Why a replay config, a transition or a saved buffer was refused.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A config field is out of range.
    #[error("invalid replay config: {field} = {value} ({why})")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is required.
        why: &'static str,
    },
    /// A transition's slice has the wrong length.
    #[error("transition field {field} has length {got}, expected {want}")]
    Shape {
        /// The field.
        field: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        want: usize,
    },
    /// The buffer has fewer transitions than asked for.
    #[error("cannot sample {want} transitions from a buffer holding {have}")]
    NotEnough {
        /// Requested batch size.
        want: usize,
        /// Stored transitions.
        have: usize,
    },
    /// Saving or loading failed.
    #[error("replay file {path}: {why}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        why: String,
    },
}

impl ReplayConfig {
    /// A uniformly sampled one-step buffer of `capacity` transitions.
    pub fn uniform(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self { capacity, obs_dim, act_dim, priority: None, balanced_priority: false, n_step: None }
    }

    /// Check every field once.
    pub fn validate(&self) -> Result<(), ReplayError> {
        let bad = |field, value: String, why| Err(ReplayError::Config { field, value, why });
        if self.capacity == 0 {
            return bad("capacity", "0".into(), "must be positive");
        }
        if self.obs_dim == 0 || self.act_dim == 0 {
            return bad("obs_dim/act_dim", format!("{}/{}", self.obs_dim, self.act_dim), "must be positive");
        }
        if let Some(n) = &self.n_step {
            if !(1..=MAX_N_STEP).contains(&n.steps) {
                return bad("n_step.steps", n.steps.to_string(), "must be in 1..=64");
            }
            if !(n.gamma.is_finite() && (0.0..=1.0).contains(&n.gamma)) {
                return bad("n_step.gamma", n.gamma.to_string(), "must be in [0, 1]");
            }
        }
        if self.balanced_priority && self.priority.is_none() {
            return bad("balanced_priority", "true".into(), "needs priority (risk-prioritized replay)");
        }
        if let Some(p) = &self.priority {
            let nonneg = |v: f32| v.is_finite() && v >= 0.0;
            if !(nonneg(p.exponent) && p.exponent <= 1.0) {
                return bad("priority.exponent", p.exponent.to_string(), "must be in [0, 1]");
            }
            if !nonneg(p.irs_weight) {
                return bad("priority.irs_weight", p.irs_weight.to_string(), "must be finite and >= 0");
            }
            if !nonneg(p.takeover_weight) {
                return bad("priority.takeover_weight", p.takeover_weight.to_string(), "must be finite and >= 0");
            }
            if !(p.eps.is_finite() && p.eps > 0.0) {
                return bad("priority.eps", p.eps.to_string(), "must be finite and > 0");
            }
            if !(nonneg(p.beta0) && p.beta0 <= 1.0) {
                return bad("priority.beta0", p.beta0.to_string(), "must be in [0, 1]");
            }
        }
        Ok(())
    }
}

/// The replay buffer. See the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    pub(crate) cfg: ReplayConfig,
    pub(crate) len: usize,
    pub(crate) head: usize,
    pub(crate) pushed: u64,
    pub(crate) batches_sampled: u64,
    pub(crate) max_td: f32,
    pub(crate) obs: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) action: Vec<f32>,
    pub(crate) policy_action: Vec<f32>,
    pub(crate) shield_action: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    pub(crate) cost: Vec<f32>,
    pub(crate) terminated: Vec<u8>,
    pub(crate) irs: Vec<f32>,
    pub(crate) cues: Vec<f32>,
    pub(crate) dominant_cue: Vec<u8>,
    pub(crate) arm: Vec<u8>,
    pub(crate) alpha: Vec<f32>,
    pub(crate) flags: Vec<u8>,
    pub(crate) takeover_cost: Vec<f32>,
    pub(crate) tree: Option<SumTree>,
    /// With priorities: the agent's rows' priorities (`[0]`) and the human's (`[1]`).
    groups: Option<[SumTree; 2]>,
    human: CountTree,
}

impl Replay {
    /// An empty buffer; all storage is allocated here, once.
    pub fn new(cfg: ReplayConfig) -> Result<Self, ReplayError> {
        cfg.validate()?;
        let (n, od, ad) = (cfg.capacity, cfg.obs_dim, cfg.act_dim);
        Ok(Self {
            len: 0,
            head: 0,
            pushed: 0,
            batches_sampled: 0,
            max_td: 1.0,
            obs: vec![0.0; n * od],
            next_obs: vec![0.0; n * od],
            action: vec![0.0; n * ad],
            policy_action: vec![0.0; n * ad],
            shield_action: vec![0.0; n * ad],
            reward: vec![0.0; n],
            cost: vec![0.0; n],
            terminated: vec![0; n],
            irs: vec![0.0; n],
            cues: vec![0.0; n * NUM_CUES],
            dominant_cue: vec![0; n],
            arm: vec![NO_ARM; n],
            alpha: vec![0.0; n],
            flags: vec![0; n],
            takeover_cost: vec![0.0; n],
            tree: cfg.priority.as_ref().map(|_| SumTree::new(n)),
            groups: cfg.balanced_priority.then(|| [SumTree::new(n), SumTree::new(n)]),
            human: CountTree::new(n),
            cfg,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &ReplayConfig {
        &self.cfg
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Transitions pushed since creation (including overwritten ones): the training data
    /// usage.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Current importance-sampling exponent.
    pub fn beta(&self) -> f32 {
        match &self.cfg.priority {
            Some(p) => {
                let frac = if p.beta_steps == 0 {
                    1.0
                } else {
                    (self.batches_sampled as f64 / p.beta_steps as f64).min(1.0) as f32
                };
                p.beta0 + (1.0 - p.beta0) * frac
            }
            None => 1.0,
        }
    }

    /// Store one transition (overwriting the oldest when full); returns its slot.
    pub fn push(&mut self, t: &Transition<'_>) -> Result<usize, ReplayError> {
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        let check = |field, got: usize, want| {
            if got == want {
                Ok(())
            } else {
                Err(ReplayError::Shape { field, got, want })
            }
        };
        check("obs", t.obs.len(), od)?;
        check("next_obs", t.next_obs.len(), od)?;
        check("action", t.action.len(), ad)?;
        if let Some(r) = &t.rail {
            check("policy_action", r.policy_action.len(), ad)?;
            check("shield_action", r.shield_action.len(), ad)?;
        }
        let i = self.head;
        self.obs[i * od..(i + 1) * od].copy_from_slice(t.obs);
        self.next_obs[i * od..(i + 1) * od].copy_from_slice(t.next_obs);
        self.action[i * ad..(i + 1) * ad].copy_from_slice(t.action);
        self.reward[i] = t.reward;
        self.cost[i] = t.cost;
        self.terminated[i] = t.terminated as u8;
        match &t.rail {
            Some(r) => {
                self.policy_action[i * ad..(i + 1) * ad].copy_from_slice(r.policy_action);
                self.shield_action[i * ad..(i + 1) * ad].copy_from_slice(r.shield_action);
                // Risk is stored saturated to [0, 1]: a NaN IRS counts as maximal risk.
                self.irs[i] = if r.irs.is_nan() { 1.0 } else { r.irs.clamp(0.0, 1.0) };
                self.cues[i * NUM_CUES..(i + 1) * NUM_CUES].copy_from_slice(&r.cues);
                self.dominant_cue[i] = r.dominant_cue;
                self.arm[i] = r.arm.unwrap_or(NO_ARM);
                self.alpha[i] = r.alpha;
                self.flags[i] = r.flags.to_bits();
                self.takeover_cost[i] = r.takeover_cost;
            }
            None => {
                self.policy_action[i * ad..(i + 1) * ad].copy_from_slice(t.action);
                self.shield_action[i * ad..(i + 1) * ad].copy_from_slice(t.action);
                self.irs[i] = 0.0;
                self.cues[i * NUM_CUES..(i + 1) * NUM_CUES].fill(0.0);
                self.dominant_cue[i] = 0;
                self.arm[i] = NO_ARM;
                self.alpha[i] = 0.0;
                self.flags[i] = TransitionFlags { safety_event: t.cost > 0.0, ..Default::default() }.to_bits();
                self.takeover_cost[i] = 0.0;
            }
        }
        self.human.set(i, TransitionFlags::from_bits(self.flags[i]).takeover);
        if let Some(c) = self.cfg.priority.as_ref() {
            let p = priority(c, self.max_td, self.irs[i], self.flags[i]);
            self.set_priority(i, p);
        }
        self.head = (self.head + 1) % self.cfg.capacity;
        self.len = (self.len + 1).min(self.cfg.capacity);
        self.pushed += 1;
        Ok(i)
    }

    /// Fill `batch` with `size` transitions drawn with `rng` (uniform or prioritized),
    /// with their importance weights and slots.
    pub fn sample<R: Rng + ?Sized>(&mut self, size: usize, batch: &mut Batch, rng: &mut R) -> Result<(), ReplayError> {
        if self.len == 0 || size == 0 {
            return Err(ReplayError::NotEnough { want: size, have: self.len });
        }
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        batch.resize(size, od, ad);
        match (&self.tree, &self.cfg.priority) {
            (Some(tree), Some(_)) => {
                let beta = self.beta() as f64;
                let total = tree.total();
                let seg = total / size as f64;
                let n = self.len as f64;
                let mut max_w = 0.0f64;
                for k in 0..size {
                    let m = (k as f64 + rng.random::<f64>()) * seg;
                    let i = tree.find(m).unwrap_or(0);
                    batch.indices[k] = i;
                    let p = tree.get(i) / total;
                    let w = (n * p).powf(-beta);
                    batch.weights[k] = w as f32;
                    max_w = max_w.max(w);
                }
                for w in batch.weights.iter_mut() {
                    *w = (*w as f64 / max_w) as f32;
                }
            }
            _ => {
                for k in 0..size {
                    batch.indices[k] = rng.random_range(0..self.len);
                }
                batch.weights.fill(1.0);
            }
        }
        self.fill(batch);
        self.batches_sampled += 1;
        Ok(())
    }

    /// Rows where the human drove.
    pub fn human_len(&self) -> usize {
        self.human.ones()
    }

    /// Fill `batch` with `size` rows: `min(max_human, human rows)` drawn from the human's
    /// rows, the rest from the agent's (from the human's when there are none); uniformly
    /// with weight 1, or with [`ReplayConfig::balanced_priority`] by the priorities within
    /// each group with importance weights; see the module docs.
    pub fn sample_balanced<R: Rng + ?Sized>(
        &mut self,
        size: usize,
        max_human: usize,
        batch: &mut Batch,
        rng: &mut R,
    ) -> Result<(), ReplayError> {
        if self.len == 0 || size == 0 {
            return Err(ReplayError::NotEnough { want: size, have: self.len });
        }
        let (human, agent) = (self.human.ones(), self.len - self.human.ones());
        let n_human = if agent == 0 { size } else { max_human.min(human).min(size) };
        batch.resize(size, self.cfg.obs_dim, self.cfg.act_dim);
        match self.groups.as_ref() {
            Some(groups) => self.draw_by_priority(groups, n_human, [agent, human], batch, rng),
            None => {
                for k in 0..size {
                    let (tree_k, from_human) = if k < n_human {
                        (rng.random_range(0..human), true)
                    } else {
                        (rng.random_range(0..agent), false)
                    };
                    let slot = if from_human { self.human.kth_one(tree_k) } else { self.human.kth_zero(tree_k) };
                    batch.indices[k] = slot.unwrap_or(0);
                }
                batch.weights.fill(1.0);
            }
        }
        self.fill(batch);
        self.batches_sampled += 1;
        Ok(())
    }

    /// The slots and importance weights of a balanced batch drawn by the priorities within
    /// each group (`groups`, `rows`: agent `[0]`, human `[1]`), the first `n_human` rows
    /// from the human's group (module docs).
    fn draw_by_priority<R: Rng + ?Sized>(
        &self,
        groups: &[SumTree; 2],
        n_human: usize,
        rows: [usize; 2],
        batch: &mut Batch,
        rng: &mut R,
    ) {
        let beta = self.beta() as f64;
        let mut max_w = 0.0f64;
        for (g, range) in [(1usize, 0..n_human), (0, n_human..batch.size)] {
            let (tree, n_g) = (&groups[g], rows[g]);
            let (total, parts) = (tree.total(), range.len());
            for (j, k) in range.enumerate() {
                let m = (j as f64 + rng.random::<f64>()) * total / parts as f64;
                // A group whose priorities are all 0 (or a rounding miss) draws uniformly.
                let slot = tree.find(m).filter(|&i| tree.get(i) > 0.0).unwrap_or_else(|| {
                    let r = rng.random_range(0..n_g.max(1));
                    let pick = if g == 1 { self.human.kth_one(r) } else { self.human.kth_zero(r) };
                    pick.unwrap_or(0)
                });
                batch.indices[k] = slot;
                let p = if total > 0.0 { tree.get(slot) / total } else { 0.0 };
                let w = if p > 0.0 { (n_g as f64 * p).powf(-beta) } else { 1.0 };
                batch.weights[k] = w as f32;
                max_w = max_w.max(w);
            }
        }
        for w in batch.weights.iter_mut() {
            *w = (*w as f64 / max_w) as f32;
        }
    }

    /// Rebuild the human-row index from the stored flags (after the columns were
    /// written directly, as loading a checkpoint does).
    pub(crate) fn rebuild_human_index(&mut self) {
        let mut h = CountTree::new(self.cfg.capacity);
        for i in 0..self.len {
            h.set(i, TransitionFlags::from_bits(self.flags[i]).takeover);
        }
        self.human = h;
        if let (Some(t), Some(g)) = (self.tree.as_ref(), self.groups.as_mut()) {
            let n = self.cfg.capacity;
            *g = [SumTree::new(n), SumTree::new(n)];
            for i in 0..self.len {
                let human = TransitionFlags::from_bits(self.flags[i]).takeover;
                g[usize::from(human)].set(i, t.get(i));
            }
        }
    }

    /// Copy the rows `batch.indices` names into the batch's columns.
    fn fill(&self, batch: &mut Batch) {
        let (od, ad) = (self.cfg.obs_dim, self.cfg.act_dim);
        for k in 0..batch.size {
            let i = batch.indices[k];
            batch.obs[k * od..(k + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.next_obs[k * od..(k + 1) * od].copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.actions[k * ad..(k + 1) * ad].copy_from_slice(&self.action[i * ad..(i + 1) * ad]);
            batch.agent_actions[k * ad..(k + 1) * ad].copy_from_slice(&self.policy_action[i * ad..(i + 1) * ad]);
            batch.rewards[k] = self.reward[i];
            batch.costs[k] = self.cost[i];
            batch.terminated[k] = self.terminated[i] as f32;
            let flags = TransitionFlags::from_bits(self.flags[i]);
            batch.takeover[k] = if flags.takeover { 1.0 } else { 0.0 };
            batch.takeover_start[k] = if flags.takeover_start { 1.0 } else { 0.0 };
            batch.takeover_cost[k] = self.takeover_cost[i];
            batch.bootstrap_steps[k] = 1.0;
            if let Some(n) = self.cfg.n_step.filter(|n| n.steps > 1) {
                self.extend_row(k, i, n, batch);
            }
        }
    }

    /// Row `k` (slot `i`, already filled as one step) summed over up to `n.steps` steps
    /// of its episode (module docs).
    fn extend_row(&self, k: usize, i: usize, n: NStep, batch: &mut Batch) {
        let od = self.cfg.obs_dim;
        let (mut last, mut m, mut disc) = (i, 1usize, 1.0f32);
        while m < n.steps && self.terminated[last] == 0 {
            // The slot after the newest is `head` (the oldest, or unwritten).
            let next = (last + 1) % self.cfg.capacity;
            let continues =
                next != self.head && self.obs[next * od..(next + 1) * od] == self.next_obs[last * od..(last + 1) * od];
            if !continues {
                break;
            }
            disc *= n.gamma;
            batch.rewards[k] += disc * self.reward[next];
            batch.costs[k] += disc * self.cost[next];
            batch.takeover_cost[k] += disc * self.takeover_cost[next];
            (last, m) = (next, m + 1);
        }
        if last != i {
            batch.next_obs[k * od..(k + 1) * od].copy_from_slice(&self.next_obs[last * od..(last + 1) * od]);
            batch.terminated[k] = self.terminated[last] as f32;
            batch.bootstrap_steps[k] = m as f32;
        }
    }

    /// Feed back the |TD errors| SAC reported for a sampled batch (`Sac::update`'s
    /// `td_abs`, in the order of `indices`). No-op for uniform replay.
    pub fn update_priorities(&mut self, indices: &[usize], td_abs: &[f32]) {
        let Some(cfg) = self.cfg.priority.clone() else {
            return;
        };
        for (&i, &d) in indices.iter().zip(td_abs) {
            if i >= self.len {
                continue;
            }
            let d = if d.is_finite() { d.abs() } else { self.max_td };
            self.max_td = self.max_td.max(d);
            self.set_priority(i, priority(&cfg, d, self.irs[i], self.flags[i]));
        }
    }

    /// Slot `i`'s priority, in the tree over all slots and in its group's.
    fn set_priority(&mut self, i: usize, p: f64) {
        if let Some(t) = self.tree.as_mut() {
            t.set(i, p);
        }
        if let Some(g) = self.groups.as_mut() {
            let human = TransitionFlags::from_bits(self.flags[i]).takeover;
            g[usize::from(human)].set(i, p);
            g[usize::from(!human)].set(i, 0.0);
        }
    }

    /// Sampling probability of slot `i` (uniform: `1 / len`).
    pub fn probability(&self, i: usize) -> f64 {
        match &self.tree {
            Some(t) if t.total() > 0.0 => t.get(i) / t.total(),
            _ => 1.0 / self.len.max(1) as f64,
        }
    }

    /// The annotations stored in slot `i`.
    pub fn annotation(&self, i: usize) -> StoredAnnotation {
        let ad = self.cfg.act_dim;
        StoredAnnotation {
            policy_action: self.policy_action[i * ad..(i + 1) * ad].to_vec(),
            shield_action: self.shield_action[i * ad..(i + 1) * ad].to_vec(),
            irs: self.irs[i],
            cues: core::array::from_fn(|c| self.cues[i * NUM_CUES + c]),
            dominant_cue: self.dominant_cue[i],
            arm: (self.arm[i] != NO_ARM).then_some(self.arm[i]),
            alpha: self.alpha[i],
            flags: TransitionFlags::from_bits(self.flags[i]),
            cost: self.cost[i],
            takeover_cost: self.takeover_cost[i],
        }
    }
}

fn priority(cfg: &PriorityConfig, td: f32, irs: f32, flags: u8) -> f64 {
    let takeover = TransitionFlags::from_bits(flags).takeover as u8 as f64;
    let base = td as f64 + cfg.irs_weight as f64 * irs as f64 + cfg.takeover_weight as f64 * takeover + cfg.eps as f64;
    base.powf(cfg.exponent as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    fn cfg(cap: usize, prio: bool) -> ReplayConfig {
        ReplayConfig { priority: prio.then(PriorityConfig::default), ..ReplayConfig::uniform(cap, 2, 1) }
    }

    fn push_plain(r: &mut Replay, v: f32) -> usize {
        r.push(&Transition {
            obs: &[v, -v],
            action: &[v / 10.0],
            reward: v,
            cost: 0.0,
            next_obs: &[v + 1.0, 0.0],
            terminated: false,
            rail: None,
        })
        .unwrap()
    }

    #[test]
    fn ring_overwrites_the_oldest_and_batches_copy_rows() {
        let mut r = Replay::new(cfg(3, false)).unwrap();
        for v in 0..5 {
            push_plain(&mut r, v as f32);
        }
        assert_eq!((r.len(), r.pushed()), (3, 5));
        let mut b = Batch::default();
        let mut rng = rng_for(0, 0);
        r.sample(64, &mut b, &mut rng).unwrap();
        for k in 0..64 {
            let v = b.rewards[k];
            assert!([2.0, 3.0, 4.0].contains(&v), "{v}");
            assert_eq!(&b.obs[2 * k..2 * k + 2], &[v, -v]);
            assert_eq!(b.actions[k], v / 10.0);
            // Plain RL: the agent's action is the executed one, no takeover.
            assert_eq!(b.agent_actions[k], v / 10.0);
            assert_eq!((b.takeover[k], b.takeover_cost[k]), (0.0, 0.0));
            assert_eq!(b.next_obs[2 * k], v + 1.0);
            assert_eq!(b.weights[k], 1.0);
        }
    }

    /// A step from `[o, 0]` to `[next, 0]` with reward `reward` and cost `reward / 4`.
    fn push_step(r: &mut Replay, o: f32, next: f32, reward: f32, terminated: bool) {
        r.push(&Transition {
            obs: &[o, 0.0],
            action: &[0.0],
            reward,
            cost: reward / 4.0,
            next_obs: &[next, 0.0],
            terminated,
            rail: None,
        })
        .unwrap();
    }

    /// Per stored first observation: (reward sum, cost sum, next obs, terminated, steps).
    fn n_step_rows(r: &mut Replay) -> std::collections::BTreeMap<i32, (f32, f32, f32, f32, f32)> {
        let mut b = Batch::default();
        r.sample(256, &mut b, &mut rng_for(1, 0)).unwrap();
        (0..b.size)
            .map(|k| {
                let row = (b.rewards[k], b.costs[k], b.next_obs[2 * k], b.terminated[k], b.bootstrap_steps[k]);
                (b.obs[2 * k] as i32, row)
            })
            .collect()
    }

    #[test]
    fn n_step_rows_sum_along_their_episode_and_stop_at_its_end() {
        let mut c = cfg(8, false);
        c.n_step = Some(NStep { steps: 3, gamma: 0.5 });
        let mut r = Replay::new(c).unwrap();
        // Episode A ends in a terminal state; B is cut by a time limit after two steps
        // (the next stored step is C's first, from a reset); C's step is the newest.
        for t in 0..4 {
            push_step(&mut r, t as f32, t as f32 + 1.0, t as f32 + 1.0, t == 3);
        }
        push_step(&mut r, 10.0, 11.0, 10.0, false);
        push_step(&mut r, 11.0, 12.0, 11.0, false);
        push_step(&mut r, 20.0, 21.0, 20.0, false);
        let rows = n_step_rows(&mut r);
        let want = [
            (0, (1.0 + 0.5 * 2.0 + 0.25 * 3.0, 2.75 / 4.0, 3.0, 0.0, 3.0)),
            (1, (2.0 + 0.5 * 3.0 + 0.25 * 4.0, 4.5 / 4.0, 4.0, 1.0, 3.0)),
            (2, (3.0 + 0.5 * 4.0, 5.0 / 4.0, 4.0, 1.0, 2.0)),
            (3, (4.0, 1.0, 4.0, 1.0, 1.0)),
            (10, (10.0 + 0.5 * 11.0, 15.5 / 4.0, 12.0, 0.0, 2.0)),
            (11, (11.0, 11.0 / 4.0, 12.0, 0.0, 1.0)),
            (20, (20.0, 5.0, 21.0, 0.0, 1.0)),
        ];
        assert_eq!(rows.len(), want.len(), "{rows:?}");
        for (o, w) in want {
            assert_eq!(rows[&o], w, "row from obs {o}");
        }
        // One step is the plain replay, bit for bit.
        let mut plain = cfg(8, false);
        plain.n_step = Some(NStep { steps: 1, gamma: 0.5 });
        let mut r1 = Replay::new(plain).unwrap();
        let mut r0 = Replay::new(cfg(8, false)).unwrap();
        for t in 0..5 {
            push_step(&mut r1, t as f32, t as f32 + 1.0, 1.0, false);
            push_step(&mut r0, t as f32, t as f32 + 1.0, 1.0, false);
        }
        assert_eq!(n_step_rows(&mut r1), n_step_rows(&mut r0));
        assert!(n_step_rows(&mut r0).values().all(|row| row.4 == 1.0));
    }

    #[test]
    fn n_step_rows_stop_at_the_newest_step_across_the_ring_wrap() {
        let mut c = cfg(4, false);
        c.n_step = Some(NStep { steps: 3, gamma: 1.0 });
        let mut r = Replay::new(c).unwrap();
        // Six steps of one episode in four slots: steps 2..=5 remain, step 5 newest.
        for t in 0..6 {
            push_step(&mut r, t as f32, t as f32 + 1.0, 1.0, false);
        }
        let rows = n_step_rows(&mut r);
        let steps: Vec<(i32, f32)> = rows.iter().map(|(&o, row)| (o, row.4)).collect();
        assert_eq!(steps, [(2, 3.0), (3, 3.0), (4, 2.0), (5, 1.0)]);
        assert_eq!(rows[&3].2, 6.0, "step 3 bootstraps from step 5's next observation");
    }

    #[test]
    fn n_step_config_is_checked() {
        for (steps, gamma) in [(0usize, 0.9f32), (65, 0.9), (3, 1.5), (3, f32::NAN)] {
            let mut c = cfg(4, false);
            c.n_step = Some(NStep { steps, gamma });
            let e = Replay::new(c).unwrap_err().to_string();
            assert!(e.contains("n_step"), "{e}");
        }
    }

    #[test]
    fn shape_errors_name_the_field() {
        let mut r = Replay::new(cfg(3, true)).unwrap();
        let e = r
            .push(&Transition {
                obs: &[0.0],
                action: &[0.0],
                reward: 0.0,
                cost: 0.0,
                next_obs: &[0.0, 0.0],
                terminated: false,
                rail: None,
            })
            .unwrap_err();
        assert!(e.to_string().contains("obs has length 1, expected 2"), "{e}");
        let e = Replay::new(ReplayConfig {
            priority: Some(PriorityConfig { eps: 0.0, ..Default::default() }),
            ..cfg(3, true)
        })
        .unwrap_err();
        assert!(e.to_string().contains("eps"), "{e}");
    }

    fn push_risky(r: &mut Replay, irs: f32, takeover: bool) -> usize {
        let flags = TransitionFlags { takeover, takeover_start: takeover, ..Default::default() };
        let ann = RailAnnotation {
            policy_action: &[0.5],
            shield_action: &[0.25],
            irs,
            cues: [0.1, irs, 0.2],
            dominant_cue: 1,
            arm: Some(2),
            alpha: 0.7,
            flags,
            takeover_cost: if takeover { 1.5 } else { 0.0 },
        };
        r.push(&Transition {
            obs: &[irs, 0.0],
            action: &[0.3],
            reward: 0.0,
            cost: irs,
            next_obs: &[0.0, 0.0],
            terminated: false,
            rail: Some(ann),
        })
        .unwrap()
    }

    #[test]
    fn takeover_ranks_above_near_miss_above_calm() {
        let mut r = Replay::new(cfg(8, true)).unwrap();
        let calm = push_risky(&mut r, 0.0, false);
        let near = push_risky(&mut r, 0.7, false);
        let take = push_risky(&mut r, 0.0, true);
        // Same TD error for all three.
        r.update_priorities(&[calm, near, take], &[0.0, 0.0, 0.0]);
        let (pc, pn, pt) = (r.probability(calm), r.probability(near), r.probability(take));
        assert!(pt > pn && pn > pc && pc > 0.0, "{pt} {pn} {pc}");
        // Hand-computed: (0 + 0.01)^0.6, (0.7 + 0.01)^0.6, (2 + 0.01)^0.6.
        let t = r.tree.as_ref().unwrap();
        assert!((t.get(calm) - 0.01f64.powf(0.6)).abs() < 1e-6);
        assert!((t.get(near) - 0.71f64.powf(0.6)).abs() < 1e-6);
        assert!((t.get(take) - 2.01f64.powf(0.6)).abs() < 1e-6);
        let a = r.annotation(near);
        assert_eq!(a.arm, Some(2));
        assert_eq!(a.shield_action, vec![0.25]);
        assert_eq!(a.cues, [0.1, 0.7, 0.2]);
        assert!(!a.flags.takeover && r.annotation(take).flags.takeover);
    }

    #[test]
    fn sampled_batches_mark_the_human_rows() {
        let mut r = Replay::new(cfg(8, false)).unwrap();
        let human: Vec<bool> = (0..8).map(|i| i % 3 == 0).collect();
        for &h in &human {
            push_risky(&mut r, 0.1, h);
        }
        let (mut b, mut rng) = (Batch::default(), rng_for(5, 0));
        r.sample(32, &mut b, &mut rng).unwrap();
        for (k, &i) in b.indices.iter().enumerate() {
            let h = if human[i] { 1.0 } else { 0.0 };
            assert_eq!(b.takeover[k], h, "slot {i}");
            assert_eq!(b.takeover_start[k], h, "slot {i}");
            assert_eq!(b.takeover_cost[k], 1.5 * h, "slot {i}");
            // Both actions travel: the agent's proposal and what was executed.
            assert_eq!((b.agent_actions[k], b.actions[k]), (0.5, 0.3), "slot {i}");
            assert_eq!(b.costs[k], 0.1, "slot {i}");
        }
        assert!(b.takeover.contains(&1.0) && b.takeover.contains(&0.0));
        assert_eq!(b.human_rows(), b.takeover.iter().filter(|&&d| d == 1.0).count());
    }

    #[test]
    fn balanced_batches_hold_min_of_cap_and_human_rows_and_draw_each_class_uniformly() {
        let mut r = Replay::new(cfg(10, true)).unwrap();
        let human: Vec<bool> = (0..14).map(|i| i % 4 == 1).collect();
        for &h in &human {
            push_risky(&mut r, 0.0, h);
        }
        // The ring kept pushes 4..14: slots 0..4 hold pushes 10..14.
        let is_human = |slot: usize| human[if slot < 4 { slot + 10 } else { slot }];
        let n_human = (0..10).filter(|&s| is_human(s)).count();
        assert_eq!(r.human_len(), n_human);
        let (mut b, mut rng) = (Batch::default(), rng_for(11, 0));
        let mut counts = [0usize; 10];
        for _ in 0..2000 {
            r.sample_balanced(8, 2, &mut b, &mut rng).unwrap();
            assert_eq!(b.human_rows(), 2, "min(cap 2, {n_human} human rows)");
            for k in 0..8 {
                assert_eq!(b.takeover[k] > 0.0, is_human(b.indices[k]));
                assert_eq!(b.takeover[k] > 0.0, k < 2, "human rows first");
                counts[b.indices[k]] += 1;
            }
            assert!(b.weights.iter().all(|&w| w == 1.0));
        }
        // Uniform within each class: 2 draws per batch over the human slots, 6 over the
        // agent slots.
        for (s, &c) in counts.iter().enumerate() {
            let want = if is_human(s) { 2000.0 * 2.0 / n_human as f64 } else { 2000.0 * 6.0 / (10 - n_human) as f64 };
            assert!((c as f64 - want).abs() < 0.15 * want, "slot {s}: {c} vs {want}");
        }
        // Fewer human rows than the cap: all the batch gets is what there is per draw.
        r.sample_balanced(8, 100, &mut b, &mut rng).unwrap();
        assert_eq!(b.human_rows(), n_human.min(8));
        // No agent rows: the batch is all human.
        let mut h = Replay::new(cfg(3, false)).unwrap();
        push_risky(&mut h, 0.0, true);
        h.sample_balanced(4, 1, &mut b, &mut rng).unwrap();
        assert_eq!(b.human_rows(), 4);
        // The index is a function of the flags: rebuilt, it is the same.
        let before = r.clone();
        r.rebuild_human_index();
        assert_eq!(r, before);
    }

    #[test]
    fn balanced_batches_by_priority_draw_each_group_by_its_own_priorities() {
        let mut r = Replay::new(ReplayConfig { balanced_priority: true, ..cfg(12, true) }).unwrap();
        let human: Vec<bool> = (0..12).map(|i| i % 3 == 0).collect();
        let slots: Vec<usize> = human.iter().map(|&h| push_risky(&mut r, 0.0, h)).collect();
        let td: Vec<f32> = (0..12).map(|i| (i % 5) as f32).collect();
        r.update_priorities(&slots, &td);
        let p: Vec<f64> = (0..12).map(|i| r.tree.as_ref().unwrap().get(i)).collect();
        let group_total = |h: bool| (0..12).filter(|&i| human[i] == h).map(|i| p[i]).sum::<f64>();
        let (mut b, mut rng) = (Batch::default(), rng_for(5, 0));
        let mut counts = [0usize; 12];
        let n_batches = 3000;
        for _ in 0..n_batches {
            r.sample_balanced(8, 2, &mut b, &mut rng).unwrap();
            for k in 0..8 {
                assert_eq!(human[b.indices[k]], k < 2, "human rows first, agent rows after");
                counts[b.indices[k]] += 1;
            }
            let wmax = b.weights.iter().cloned().fold(0.0, f32::max);
            assert!((wmax - 1.0).abs() < 1e-6 && b.weights.iter().all(|&w| w > 0.0));
        }
        // Within each group a slot comes up in proportion to its priority.
        for i in 0..12 {
            let (draws, g) = if human[i] { (2.0, true) } else { (6.0, false) };
            let share = p[i] / group_total(g);
            let n = n_batches as f64 * draws;
            let sd = (share * (1.0 - share) / n).sqrt();
            assert!((counts[i] as f64 / n - share).abs() < 5.0 * sd, "slot {i}: {} vs {share}", counts[i] as f64 / n);
        }
        // The weights are (N_G P(i | G))^-beta, normalised by the batch's largest.
        let beta = r.beta() as f64;
        r.sample_balanced(8, 2, &mut b, &mut rng).unwrap();
        let raw: Vec<f64> = b
            .indices
            .iter()
            .map(|&i| {
                let n_g = human.iter().filter(|&&h| h == human[i]).count() as f64;
                (n_g * p[i] / group_total(human[i])).powf(-beta)
            })
            .collect();
        let m = raw.iter().cloned().fold(0.0, f64::max);
        for (k, w) in raw.iter().enumerate() {
            assert!((b.weights[k] as f64 - w / m).abs() < 1e-5, "row {k}");
        }
        // The group trees are a function of the flags and the priorities: rebuilt, the
        // same. Without the setting the draw is the uniform one, and the setting needs
        // priorities.
        let before = r.clone();
        r.rebuild_human_index();
        assert_eq!(r, before);
        let mut u = Replay::new(cfg(12, true)).unwrap();
        for &h in &human {
            push_risky(&mut u, 0.0, h);
        }
        u.update_priorities(&slots, &td);
        u.sample_balanced(8, 2, &mut b, &mut rng).unwrap();
        assert!(b.weights.iter().all(|&w| w == 1.0));
        let e = Replay::new(ReplayConfig { balanced_priority: true, ..cfg(12, false) }).unwrap_err();
        assert!(e.to_string().contains("balanced_priority"), "{e}");
    }

    #[test]
    fn prioritized_sampling_and_weights() {
        let mut r = Replay::new(cfg(4, true)).unwrap();
        let slots: Vec<usize> = (0..4).map(|v| push_plain(&mut r, v as f32)).collect();
        r.update_priorities(&slots, &[0.0, 1.0, 3.0, 7.0]);
        let mut rng = rng_for(3, 0);
        let mut b = Batch::default();
        let mut counts = [0usize; 4];
        let n_batches = 2000;
        for _ in 0..n_batches {
            r.sample(16, &mut b, &mut rng).unwrap();
            for &i in &b.indices {
                counts[i] += 1;
            }
            // Weights: max-normalised, the rarest slot gets weight 1.
            let wmax = b.weights.iter().cloned().fold(0.0, f32::max);
            assert!((wmax - 1.0).abs() < 1e-6);
        }
        let n = (n_batches * 16) as f64;
        for (i, &c) in counts.iter().enumerate() {
            let p = r.probability(i);
            let sd = (p * (1.0 - p) / n).sqrt();
            assert!((c as f64 / n - p).abs() < 5.0 * sd, "slot {i}");
        }
        // Importance weights proportional to (N P(i))^-beta, beta read before the draw.
        let beta = r.beta() as f64;
        r.sample(16, &mut b, &mut rng).unwrap();
        let raw: Vec<f64> = b.indices.iter().map(|&i| (4.0 * r.probability(i)).powf(-beta)).collect();
        let maxraw = raw.iter().cloned().fold(0.0, f64::max);
        for (w, raw) in b.weights.iter().zip(raw) {
            assert!((*w as f64 - raw / maxraw).abs() < 1e-5);
        }
    }

    #[test]
    fn beta_anneals_to_one() {
        let mut r = Replay::new(ReplayConfig {
            priority: Some(PriorityConfig { beta_steps: 10, ..Default::default() }),
            ..cfg(4, true)
        })
        .unwrap();
        push_plain(&mut r, 1.0);
        assert!((r.beta() - 0.4).abs() < 1e-6);
        let mut b = Batch::default();
        let mut rng = rng_for(0, 0);
        for _ in 0..5 {
            r.sample(2, &mut b, &mut rng).unwrap();
        }
        assert!((r.beta() - 0.7).abs() < 1e-6);
        for _ in 0..20 {
            r.sample(2, &mut b, &mut rng).unwrap();
        }
        assert_eq!(r.beta(), 1.0);
    }

    #[test]
    fn nan_td_error_does_not_poison_priorities() {
        let mut r = Replay::new(cfg(4, true)).unwrap();
        let a = push_plain(&mut r, 0.0);
        let b = push_plain(&mut r, 1.0);
        r.update_priorities(&[a, b], &[f32::NAN, 0.5]);
        assert!(r.tree.as_ref().unwrap().total().is_finite());
        assert!(r.probability(a) > 0.0);
    }
}
