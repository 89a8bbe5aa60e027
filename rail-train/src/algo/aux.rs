//! Auxiliary actor losses: terms any actor-critic adds to its actor loss, configured by
//! the run rather than by the algorithm (e.g. [`crate::algo::Sac::add_actor_loss`]).
//!
//! # Behaviour cloning on human rows
//! [`BehaviourCloning`] with weight `w_bc > 0` adds, as human-in-the-loop methods that
//! learn from interventions do (HG-DAgger, IWR), a supervised term on the rows whose
//! executed action was the human's ([`Batch::takeover`] = 1):
//!
//! ```text
//! L_bc = w_bc * sum_i takeover_i ||tanh(mu(s_i)) - a_i||^2 / max(1, sum_i takeover_i)
//! ```
//!
//! on the *deterministic* action `tanh(mu)`, the action evaluation executes. Without it
//! an actor-critic only sees the human's actions through its critics, and when the human
//! drives most ticks the actor gets almost no signal about what to do itself. The term is
//! not weighted by a prioritized replay's importance weights (it is not a TD estimate).
//! With no term attached the learner is unchanged bit for bit.
//!
//! [`BcLoss::Nll`] replaces the squared error by the tanh-Gaussian's negative
//! log-likelihood of the human's action,
//!
//! ```text
//! L_nll = w_bc * sum_i takeover_i sum_j [ (u_ij - mu_ij)^2 / (2 sigma_ij^2) + log sigma_ij ]
//!         / max(1, sum_i takeover_i),        u = atanh(clip(a_human, 1 - 1e-3))
//! ```
//!
//! (the tanh Jacobian does not depend on the actor and is left out), which also moves the
//! log-std: where the human corrects, the policy's spread shrinks toward the spread of
//! the corrections instead of growing with the entropy bonus alone.

use crate::buffer::Batch;
use serde::{Deserialize, Serialize};

/// A term added to an actor loss. `out` is the actor's raw output for the batch's
/// observations, `[rows x (mean | log_std)]`; the term adds `dL/d out` into `dout` (same
/// layout) and returns its value `L`.
pub trait ActorAuxLoss: core::fmt::Debug + Send + Sync {
    /// Name in the update statistics.
    fn name(&self) -> &'static str;

    /// Add the gradient into `dout` and return the loss.
    fn add(&self, out: &[f32], batch: &Batch, act_dim: usize, dout: &mut [f32]) -> f32;
}

/// Settings of [`BehaviourCloning`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    /// Weight `w_bc` (0: no term).
    pub weight: f32,
    /// Which loss.
    pub loss: BcLoss,
}

/// The behaviour-cloning loss (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BcLoss {
    /// Squared error of the deterministic action `tanh(mu)`; no gradient to the log-std.
    #[default]
    Mse,
    /// Negative log-likelihood of the human's action under the tanh-Gaussian.
    Nll,
}

/// Behaviour cloning on the batch's human rows; see the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct BehaviourCloning {
    weight: f32,
    loss: BcLoss,
}

impl BehaviourCloning {
    /// The term with weight `w_bc`, which must be finite and `>= 0`.
    pub fn new(weight: f32) -> Result<Self, String> {
        if weight.is_finite() && weight >= 0.0 {
            Ok(Self { weight, loss: BcLoss::Mse })
        } else {
            Err(format!("behaviour-cloning weight {weight}: must be finite and >= 0"))
        }
    }

    /// The term a [`BcConfig`] asks for: `None` when its weight is 0.
    pub fn from_config(cfg: &BcConfig) -> Result<Option<Self>, String> {
        Self::new(cfg.weight).map(|t| (t.weight > 0.0).then_some(t.with_loss(cfg.loss)))
    }

    /// The same term with loss `loss`.
    pub fn with_loss(mut self, loss: BcLoss) -> Self {
        self.loss = loss;
        self
    }

    /// The loss.
    pub fn loss(&self) -> BcLoss {
        self.loss
    }

    /// The weight.
    pub fn weight(&self) -> f32 {
        self.weight
    }
}

impl ActorAuxLoss for BehaviourCloning {
    fn name(&self) -> &'static str {
        "bc_loss"
    }

    fn add(&self, out: &[f32], batch: &Batch, act_dim: usize, dout: &mut [f32]) -> f32 {
        let rows = batch.size;
        let actions = &batch.actions[..rows * act_dim];
        match self.loss {
            BcLoss::Mse => bc_term(self.weight, out, actions, &batch.takeover, act_dim, dout).0,
            BcLoss::Nll => bc_nll_term(self.weight, out, actions, &batch.takeover, act_dim, dout).0,
        }
    }
}

/// The behaviour-cloning term on the human rows of a batch (module docs): returns
/// `(L_bc, rows)` and adds `dL_bc/d mean` into the mean columns of `dactor`.
///
/// `out` is the actor's raw output `[rows x (mean | log_std)]`, `actions` the executed
/// actions `[rows x act_dim]`, `human` the per-row human flags (rows beyond
/// `human.len()` count as not human). With `a = tanh(mu)`,
/// `dL/dmu = w_bc * 2 (a - a_h) (1 - a^2) / n_human`; the log-std gets no gradient.
pub fn bc_term(w_bc: f32, out: &[f32], actions: &[f32], human: &[f32], ad: usize, dactor: &mut [f32]) -> (f32, usize) {
    let (n, scale, rows) = human_rows(w_bc, human, actions.len() / ad);
    if scale == 0.0 {
        return (0.0, n);
    }
    let mut loss = 0.0f32;
    for i in rows {
        for j in 0..ad {
            let a = out[i * 2 * ad + j].tanh();
            let d = a - actions[i * ad + j];
            loss += d * d;
            dactor[i * 2 * ad + j] += scale * 2.0 * d * (1.0 - a * a);
        }
    }
    (scale * loss, n)
}

/// The human rows among the first `rows` (rows beyond `human.len()` are not human):
/// their count `n`, the per-row scale `w_bc / n` (0 when `n = 0` or `w_bc = 0`) and the
/// rows themselves.
fn human_rows(w_bc: f32, human: &[f32], rows: usize) -> (usize, f32, impl Iterator<Item = usize> + '_) {
    let is_human = move |i: &usize| human.get(*i).is_some_and(|&d| d > 0.0);
    let n = (0..rows).filter(is_human).count();
    let scale = if n == 0 { 0.0 } else { w_bc / n as f32 };
    (n, scale, (0..rows).filter(is_human))
}

/// Largest `|a|` whose `atanh` the likelihood term takes: a human action on the bound
/// (full lock, full brake) is read as `1 - 1e-3`, `atanh` 3.8.
pub const BC_ACTION_CLIP: f32 = 1.0 - 1e-3;

/// The likelihood form of the behaviour-cloning term (module docs): returns
/// `(L_nll, rows)` and adds `dL/d mean` and `dL/d log_std` into `dactor` (the log-std
/// gradient is 0 where the raw log-std is outside its clamp, as in the policy).
pub fn bc_nll_term(
    w_bc: f32,
    out: &[f32],
    actions: &[f32],
    human: &[f32],
    ad: usize,
    dactor: &mut [f32],
) -> (f32, usize) {
    use crate::policy::squashed_gaussian::{clamp_log_std, LOG_STD_MAX, LOG_STD_MIN};
    let (n, scale, rows) = human_rows(w_bc, human, actions.len() / ad);
    if scale == 0.0 {
        return (0.0, n);
    }
    let mut loss = 0.0f32;
    for i in rows {
        for j in 0..ad {
            let mu = out[i * 2 * ad + j];
            let ls_raw = out[i * 2 * ad + ad + j];
            let ls = clamp_log_std(ls_raw);
            let inv_var = (-2.0 * ls).exp();
            let u = actions[i * ad + j].clamp(-BC_ACTION_CLIP, BC_ACTION_CLIP).atanh();
            let d = u - mu;
            loss += 0.5 * d * d * inv_var + ls;
            dactor[i * 2 * ad + j] -= scale * d * inv_var;
            if (LOG_STD_MIN..=LOG_STD_MAX).contains(&ls_raw) {
                dactor[i * 2 * ad + ad + j] += scale * (1.0 - d * d * inv_var);
            }
        }
    }
    (scale * loss, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::sac::tests::{batch, small_cfg};
    use crate::algo::Sac;
    use crate::rng::rng_for;

    fn bc(w: f32) -> Box<dyn ActorAuxLoss> {
        Box::new(BehaviourCloning::new(w).unwrap())
    }

    #[test]
    fn bc_term_matches_hand_computed_values() {
        // act_dim 1, rows [mean | log_std]; rows 0 and 1 are human, row 2 is not.
        let out = [0.0f32, 0.3, 0.5f32.atanh(), -0.2, 1.0, 0.1];
        let actions = [0.5f32, 0.5, -1.0];
        let human = [1.0f32, 1.0, 0.0];
        let mut d = [0.25f32, 7.0, 0.0, 7.0, 0.0, 7.0];
        let (loss, n) = bc_term(2.0, &out, &actions, &human, 1, &mut d);
        // w / n = 1: row 0 has a = 0, error -0.5 (squared 0.25), row 1 is exact.
        assert_eq!(n, 2);
        assert!((loss - 0.25).abs() < 1e-6, "{loss}");
        // dL/dmu = 1 * 2 * (0 - 0.5) * (1 - 0^2) = -1, added to what was there.
        assert!((d[0] - (0.25 - 1.0)).abs() < 1e-6, "{}", d[0]);
        assert!(d[2].abs() < 1e-6, "{}", d[2]);
        assert_eq!(d[4], 0.0, "non-human row untouched");
        assert_eq!([d[1], d[3], d[5]], [7.0; 3], "log-std columns untouched");
        // act_dim 2, one human row: the saturation factor (1 - a^2) scales the gradient.
        let out = [1.0f32, -0.5, 0.0, 0.0];
        let mut d = [0.0f32; 4];
        let (loss, n) = bc_term(0.5, &out, &[0.0, 0.0], &[1.0], 2, &mut d);
        let (a0, a1) = (1.0f32.tanh(), (-0.5f32).tanh());
        assert_eq!(n, 1);
        assert!((loss - 0.5 * (a0 * a0 + a1 * a1)).abs() < 1e-6);
        assert!((d[0] - 0.5 * 2.0 * a0 * (1.0 - a0 * a0)).abs() < 1e-6);
        assert!((d[1] - 0.5 * 2.0 * a1 * (1.0 - a1 * a1)).abs() < 1e-6);
        // No human rows: no loss, no gradient.
        let mut d = [0.0f32; 4];
        assert_eq!(bc_term(1.0, &out, &[0.3, 0.3], &[0.0], 2, &mut d), (0.0, 0));
        assert_eq!(d, [0.0; 4]);
    }

    #[test]
    fn nll_term_matches_hand_computed_values_and_finite_differences() {
        // act_dim 1; row 0 human with a = tanh(0.5) (u = 0.5), mu 0, log_std 0 (sigma 1).
        let out = [0.0f32, 0.0, 0.3, -1.0];
        let actions = [0.5f32.tanh(), 0.2];
        let human = [1.0f32, 0.0];
        let mut d = [0.0f32; 4];
        let (loss, n) = bc_nll_term(2.0, &out, &actions, &human, 1, &mut d);
        assert_eq!(n, 1);
        // L = 2 * (0.5 * 0.25 + 0) = 0.25; dmu = -2 * 0.5 = -1; dls = 2 * (1 - 0.25) = 1.5.
        assert!((loss - 0.25).abs() < 1e-5, "{loss}");
        assert!((d[0] + 1.0).abs() < 1e-5 && (d[1] - 1.5).abs() < 1e-5, "{d:?}");
        assert_eq!([d[2], d[3]], [0.0, 0.0], "non-human row untouched");
        // Finite differences on a 2-d row with a non-trivial log-std.
        let out = [0.2f32, -0.4, -0.3, 0.5];
        let (actions, human) = ([0.6f32, -0.9], [1.0f32]);
        let mut g = [0.0f32; 4];
        bc_nll_term(0.7, &out, &actions, &human, 2, &mut g);
        for k in 0..4 {
            let (mut p, mut m) = (out, out);
            p[k] += 1e-3;
            m[k] -= 1e-3;
            let mut scratch = [0.0f32; 4];
            let lp = bc_nll_term(0.7, &p, &actions, &human, 2, &mut scratch).0;
            let lm = bc_nll_term(0.7, &m, &actions, &human, 2, &mut scratch).0;
            let fd = (lp - lm) / 2e-3;
            assert!((fd - g[k]).abs() < 2e-3 * (1.0 + g[k].abs()), "entry {k}: fd {fd} vs {}", g[k]);
        }
    }

    #[test]
    fn nll_bc_shrinks_the_policy_spread_where_mse_bc_cannot() {
        let mut b = batch(64, 3, 2, 6);
        for i in 0..64 {
            b.actions[2 * i] = 0.6 * b.obs[3 * i];
            b.actions[2 * i + 1] = -0.4 * b.obs[3 * i + 1];
            b.takeover[i] = 1.0;
        }
        let log_std = |s: &Sac| {
            let mut tape = crate::nn::Tape::default();
            let out = s.actor().forward(&b.obs[..3], 1, &mut tape, crate::nn::gemm::Par::Seq).to_vec();
            [out[2], out[3]]
        };
        let train = |loss: BcLoss| {
            let mut s = Sac::new(small_cfg()).unwrap();
            s.add_actor_loss(Box::new(BehaviourCloning::new(5.0).unwrap().with_loss(loss)));
            let before = log_std(&s);
            for _ in 0..300 {
                s.update(&b);
            }
            (before, log_std(&s))
        };
        let (b_mse, a_mse) = train(BcLoss::Mse);
        let (b_nll, a_nll) = train(BcLoss::Nll);
        assert_eq!(b_mse, b_nll);
        for j in 0..2 {
            assert!(a_nll[j] < a_mse[j] - 0.5, "channel {j}: log-std with NLL {} vs MSE {}", a_nll[j], a_mse[j]);
        }
    }

    #[test]
    fn without_a_term_the_takeover_flags_change_nothing() {
        let run = |human: f32| {
            let mut s = Sac::new(small_cfg()).unwrap();
            let mut b = batch(16, 3, 2, 4);
            b.takeover.fill(human);
            let st = s.update(&b);
            (st, s.actor().clone())
        };
        assert_eq!(run(0.0), run(1.0));
    }

    #[test]
    fn a_zero_weight_term_is_plain_sac_bit_for_bit() {
        let run = |with: bool| {
            let mut s = Sac::new(small_cfg()).unwrap();
            if with {
                s.add_actor_loss(bc(0.0));
            }
            let mut b = batch(16, 3, 2, 4);
            b.takeover.iter_mut().step_by(2).for_each(|d| *d = 1.0);
            let mut st = s.update(&b);
            st.aux.clear();
            (st, s.actor().clone())
        };
        assert_eq!(run(false), run(true));
    }

    #[test]
    fn bc_on_takeover_rows_moves_the_actor_to_the_human_actions() {
        // Human rows carry a_h = (0.6 s_0, -0.4 s_1); the reward says nothing about them.
        let mut b = batch(64, 3, 2, 6);
        for i in 0..64 {
            b.actions[2 * i] = 0.6 * b.obs[3 * i];
            b.actions[2 * i + 1] = -0.4 * b.obs[3 * i + 1];
            b.takeover[i] = if i % 2 == 0 { 1.0 } else { 0.0 };
        }
        let gap = |s: &mut Sac| {
            let (mut err, mut r, mut a) = (0.0f32, rng_for(0, 0), [0.0f32; 2]);
            for i in (0..64).step_by(2) {
                s.act(&b.obs[3 * i..3 * i + 3], true, &mut r, &mut a);
                err += (a[0] - b.actions[2 * i]).powi(2) + (a[1] - b.actions[2 * i + 1]).powi(2);
            }
            err / 32.0
        };
        let train = |w: f32| {
            let mut s = Sac::new(small_cfg()).unwrap();
            if w > 0.0 {
                s.add_actor_loss(bc(w));
            }
            let before = gap(&mut s);
            let mut loss = 0.0;
            for _ in 0..300 {
                let st = s.update(&b);
                loss = st.aux.iter().find(|(n, _)| *n == "bc_loss").map_or(0.0, |p| p.1);
            }
            (before, gap(&mut s), loss)
        };
        let (g0, g_plain, bc_plain) = train(0.0);
        let (g0_bc, g_bc, bc_last) = train(5.0);
        assert_eq!(g0, g0_bc, "same seed, same initial actor");
        assert_eq!(bc_plain, 0.0);
        assert!(g_bc < 0.1 * g0, "BC gap {g_bc} vs initial {g0}");
        assert!(g_bc < 0.2 * g_plain, "BC gap {g_bc} vs plain SAC {g_plain}");
        assert!((bc_last / 5.0 - g_bc).abs() < 0.05, "reported L_bc {bc_last} matches the gap {g_bc}");
    }

    #[test]
    fn bc_weight_is_validated() {
        for w in [-0.1f32, f32::NAN, f32::INFINITY] {
            let e = BehaviourCloning::new(w).unwrap_err();
            assert!(e.contains("behaviour-cloning weight"), "{e}");
        }
        assert_eq!(BehaviourCloning::from_config(&BcConfig { weight: 0.0, loss: BcLoss::Nll }), Ok(None));
        let t = BehaviourCloning::from_config(&BcConfig { weight: 2.0, loss: BcLoss::Nll }).unwrap().unwrap();
        assert_eq!((t.weight(), t.loss()), (2.0, BcLoss::Nll));
    }
}
