//! The on-policy learners' policy (PPO's, CPO's): a diagonal Gaussian whose mean is an
//! MLP and whose log-std is a state-independent vector, *not* squashed (SB3's
//! `DiagGaussianDistribution`). The raw sample is what a rollout stores and its density
//! is what the update's ratio uses; the environment gets it clipped to `[-1, 1]`
//! ([`crate::algo::OnPolicy::explore`]), and the deterministic action is the clipped mean.
//!
//! The learners own their parameters (the update steps them); this module holds the
//! single-observation passes they share ([`GaussianScratch`]), the density and the
//! networks' construction.

use super::ObsNorm;
use crate::nn::gemm::Par;
use crate::nn::{Activation, Mlp, Tape};
use crate::policy::obs_norm::standardised;
use rand::Rng;
use rand_distr::StandardNormal;

/// `0.5 ln(2 pi)`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// The diagonal Gaussian's log-density at `action`.
pub fn log_prob(mean: &[f32], log_std: &[f32], action: &[f32]) -> f32 {
    mean.iter()
        .zip(action)
        .zip(log_std)
        .map(|((&m, &a), &ls)| {
            let z = (a - m) / ls.exp();
            -0.5 * z * z - ls - HALF_LN_2PI
        })
        .sum()
}

/// An MLP `obs_dim -> hidden -> out` with `activation`: SB3's orthogonal initialisation
/// (gain `sqrt(2)` in hidden layers, `out_gain` on the output, zero biases) when
/// `ortho`, else PyTorch's default.
pub fn network<R: Rng + ?Sized>(
    obs_dim: usize,
    hidden: &[usize],
    out: usize,
    activation: Activation,
    ortho: bool,
    out_gain: f32,
    rng: &mut R,
) -> Mlp {
    let mut sizes = vec![obs_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(out);
    if ortho {
        Mlp::orthogonal(&sizes, activation, 2f32.sqrt(), out_gain, rng)
    } else {
        Mlp { activation, ..Mlp::new(&sizes, rng) }
    }
}

/// `net` on raw observations: the standardisation `norm` (if any) folded into its first
/// layer. What evaluation and export run.
pub fn folded(net: &Mlp, norm: &Option<ObsNorm>) -> Mlp {
    match norm {
        Some(n) => net.fold_input_affine(&n.shift, &n.scale),
        None => net.clone(),
    }
}

/// Buffers of the single-observation passes (no allocation per step once warm).
#[derive(Clone, Debug, Default)]
pub struct GaussianScratch {
    norm_obs: Vec<f32>,
    tape: Tape,
    mean: Vec<f32>,
}

impl GaussianScratch {
    /// The mean for `obs` (standardised by `norm` first).
    pub fn mean(&mut self, net: &Mlp, norm: &Option<ObsNorm>, obs: &[f32]) -> &[f32] {
        assert_eq!(obs.len(), net.in_dim(), "observation length");
        let o = standardised(norm, obs, &mut self.norm_obs);
        let out = net.forward(o, 1, &mut self.tape, Par::Seq);
        self.mean.clear();
        self.mean.extend_from_slice(out);
        &self.mean
    }

    /// The mean of the last pass.
    pub fn last_mean(&self) -> &[f32] {
        &self.mean
    }

    /// The raw sample `mean + std * N(0, 1)` into `action`; returns its log-density.
    pub fn sample<R: Rng + ?Sized>(
        &mut self,
        net: &Mlp,
        log_std: &[f32],
        norm: &Option<ObsNorm>,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
    ) -> f32 {
        self.mean(net, norm, obs);
        for ((a, &m), &ls) in action.iter_mut().zip(&self.mean).zip(log_std) {
            let e: f32 = rng.sample(StandardNormal);
            *a = m + ls.exp() * e;
        }
        log_prob(&self.mean, log_std, action)
    }

    /// The mean (or a sample), clipped to `[-1, 1]` as the environment receives it.
    #[allow(clippy::too_many_arguments)]
    pub fn act<R: Rng + ?Sized>(
        &mut self,
        net: &Mlp,
        log_std: &[f32],
        norm: &Option<ObsNorm>,
        obs: &[f32],
        deterministic: bool,
        rng: &mut R,
        action: &mut [f32],
    ) {
        assert_eq!(action.len(), log_std.len(), "action length");
        if deterministic {
            action.copy_from_slice(self.mean(net, norm, obs));
        } else {
            self.sample(net, log_std, norm, obs, rng, action);
        }
        action.iter_mut().for_each(|a| *a = a.clamp(-1.0, 1.0));
    }

    /// The log-density of the raw `action` at `obs`.
    pub fn log_prob(&mut self, net: &Mlp, log_std: &[f32], norm: &Option<ObsNorm>, obs: &[f32], action: &[f32]) -> f32 {
        self.mean(net, norm, obs);
        log_prob(&self.mean, log_std, action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    #[test]
    fn the_density_and_the_clipped_actions_by_hand() {
        // N(0.5, e^-1) at 0.5 + e^-1: z = 1, log p = -0.5 + 1 - 0.9189385.
        let ls = [-1.0f32];
        let lp = log_prob(&[0.5], &ls, &[0.5 + (-1.0f32).exp()]);
        assert!((lp - (-0.5 + 1.0 - HALF_LN_2PI)).abs() < 1e-6, "{lp}");
        let mut rng = rng_for(1, 0);
        let net = network(2, &[4], 1, Activation::Tanh, false, 1.0, &mut rng);
        let mut s = GaussianScratch::default();
        let m = s.mean(&net, &None, &[0.3, -0.2])[0];
        let mut a = [0.0f32];
        s.act(&net, &[3.0], &None, &[0.3, -0.2], false, &mut rng, &mut a);
        assert!(a[0].abs() <= 1.0, "a wide sample is clipped: {}", a[0]);
        s.act(&net, &[3.0], &None, &[0.3, -0.2], true, &mut rng, &mut a);
        assert_eq!(a[0], m.clamp(-1.0, 1.0));
        let mut raw = [0.0f32];
        let lp = s.sample(&net, &[-2.0], &None, &[0.3, -0.2], &mut rng, &mut raw);
        assert_eq!(lp, s.log_prob(&net, &[-2.0], &None, &[0.3, -0.2], &raw));
    }
}
