//! The tanh-squashed Gaussian policy of SAC: an actor network outputs `[mean | log_std]`
//! per action channel, the action is `tanh(mean + exp(log_std) e)`, `e ~ N(0, 1)`.
//!
//! The log-std is clamped to `[-20, 2]` (Stable-Baselines3's bounds, zero gradient
//! outside). The tanh correction of the log-density uses the exact identity
//! `log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))` instead of SB3's `+1e-6` guard.
//! These functions are the one definition of that density: SAC's fused update calls
//! them per element, and [`SquashedGaussian`] (a frozen actor) acts with them.

use super::Policy;
use crate::nn::gemm::Par;
use crate::nn::{Mlp, Tape};
use rand::Rng;
use rand_distr::StandardNormal;

const LN_2: f32 = core::f32::consts::LN_2;
const HALF_LN_2PI: f32 = 0.918_938_5;

/// SB3's log-std bounds.
pub const LOG_STD_MIN: f32 = -20.0;
/// SB3's log-std bounds.
pub const LOG_STD_MAX: f32 = 2.0;

/// The log-std the density uses for a raw network output.
#[inline]
pub fn clamp_log_std(ls: f32) -> f32 {
    ls.clamp(LOG_STD_MIN, LOG_STD_MAX)
}

/// `ln(1 + e^x)` without overflow.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

/// One channel's term of `log pi(a|s)` for the pre-squash sample `u = mean + exp(ls) e`
/// (`ls` already clamped): `log N(e) - ls - log(1 - tanh(u)^2)`.
#[inline]
pub fn log_density_term(e: f32, ls: f32, u: f32) -> f32 {
    -0.5 * e * e - ls - HALF_LN_2PI - 2.0 * (LN_2 - u - softplus(-2.0 * u))
}

/// Largest `|a|` [`log_prob_of`] inverts: `atanh` of it is finite (about 9.0).
const A_MAX: f32 = 1.0 - 1e-7;

/// `log pi(a|s)` of the action `a` (in `[-1, 1]`) under one raw actor output row
/// `[mean | log_std]`; `|a|` is capped just below 1 so the inverse squash stays finite.
pub fn log_prob_of(out: &[f32], a: &[f32]) -> f32 {
    let ad = a.len();
    let (mean, log_std) = out.split_at(ad);
    let mut s = 0.0;
    for ((&m, &ls), &a) in mean.iter().zip(log_std).zip(a) {
        let ls = clamp_log_std(ls);
        let u = a.clamp(-A_MAX, A_MAX).atanh();
        s += log_density_term((u - m) / ls.exp(), ls, u);
    }
    s
}

/// Write the action of one raw actor output row into `action`: `tanh(mean)` when
/// `deterministic`, else a sample drawing one standard normal per channel from `rng`.
pub fn act_from<R: Rng + ?Sized>(out: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
    let (mean, log_std) = out.split_at(action.len());
    for ((a, &m), &ls) in action.iter_mut().zip(mean).zip(log_std) {
        *a = if deterministic {
            m.tanh()
        } else {
            let e: f32 = rng.sample(StandardNormal);
            (m + clamp_log_std(ls).exp() * e).tanh()
        };
    }
}

/// A frozen squashed-Gaussian actor on raw observations (e.g. of
/// [`crate::algo::Sac::policy_net`]: the trained actor with its observation
/// standardisation folded in), for evaluation and export.
#[derive(Clone, Debug)]
pub struct SquashedGaussian {
    net: Mlp,
    tape: Tape,
}

impl SquashedGaussian {
    /// The policy of an actor network whose output is `[mean | log_std]` (an even width).
    pub fn new(net: Mlp) -> Self {
        assert!(net.out_dim().is_multiple_of(2) && net.out_dim() > 0, "actor output must be [mean | log_std]");
        Self { net, tape: Tape::default() }
    }

    /// The actor network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }
}

impl Policy for SquashedGaussian {
    fn obs_dim(&self) -> usize {
        self.net.in_dim()
    }

    fn act_dim(&self) -> usize {
        self.net.out_dim() / 2
    }

    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        assert_eq!(obs.len(), self.obs_dim(), "observation length");
        assert_eq!(action.len(), self.act_dim(), "action length");
        let out = self.net.forward(obs, 1, &mut self.tape, Par::Seq);
        act_from(out, deterministic, rng, action);
    }

    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        assert_eq!(action.len(), self.act_dim(), "action length");
        let out = self.net.forward(obs, 1, &mut self.tape, Par::Seq);
        log_prob_of(out, action)
    }

    fn deterministic_net(&self) -> Option<Mlp> {
        Some(self.net.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    #[test]
    fn log_density_correction_identity() {
        for u in [-8.0f32, -1.0, -0.1, 0.0, 0.3, 2.0, 9.0] {
            let exact = (1.0f64 - (u as f64).tanh().powi(2)).ln();
            let ours = 2.0 * (LN_2 - u - softplus(-2.0 * u));
            assert!((exact - ours as f64).abs() < 1e-4 * (1.0 + exact.abs()), "u {u}: {exact} vs {ours}");
        }
    }

    #[test]
    fn log_prob_matches_the_density_by_hand() {
        // One channel, mean 0.2, log_std ln 0.5, a = tanh(0.7): u = 0.7, e = 1.
        // log pi = log N(1) - ln 0.5 - ln(1 - tanh(0.7)^2).
        let out = [0.2f32, 0.5f32.ln()];
        let a = [0.7f32.tanh()];
        let want = -0.5 - 0.5 * (2.0 * std::f64::consts::PI).ln() - 0.5f64.ln() - (1.0 - 0.7f64.tanh().powi(2)).ln();
        assert!((log_prob_of(&out, &a) as f64 - want).abs() < 1e-5, "{} vs {want}", log_prob_of(&out, &a));
        // The boundary stays finite.
        assert!(log_prob_of(&out, &[1.0]).is_finite());
    }

    #[test]
    fn samples_follow_the_density() {
        // The sample mean of log pi(a) over a ~ pi estimates minus the entropy; check
        // against numerical integration of the density on a grid of u.
        let out = [0.3f32, -0.4];
        let mut rng = rng_for(9, 0);
        let mut a = [0.0f32];
        let n = 20_000;
        let mut mean_logp = 0.0f64;
        for _ in 0..n {
            act_from(&out, false, &mut rng, &mut a);
            assert!(a[0].abs() <= 1.0);
            mean_logp += log_prob_of(&out, &a) as f64;
        }
        mean_logp /= n as f64;
        let (m, s) = (0.3f64, (-0.4f64).exp());
        let (mut want, du) = (0.0f64, 1e-3);
        let mut u = m - 8.0 * s;
        while u < m + 8.0 * s {
            let pu = (-(u - m).powi(2) / (2.0 * s * s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt());
            let logp = pu.ln() - (1.0 - u.tanh().powi(2)).ln();
            want += pu * logp * du;
            u += du;
        }
        assert!((mean_logp - want).abs() < 0.02, "{mean_logp} vs {want}");
        act_from(&out, true, &mut rng, &mut a);
        assert_eq!(a[0], 0.3f32.tanh());
    }
}
