//! Policies: what acts. A [`Policy`] maps an observation to an action in `[-1, 1]^A`,
//! stochastically for exploration or deterministically for evaluation, gives the
//! log-probability of an action (what on-policy and likelihood-based learners need), and
//! exports to rail-core's allocation-free [`rail_core::mlp::Actor`] where its
//! architecture is an MLP whose first `A` outputs, through `tanh`, are the deterministic
//! action.
//!
//! - [`squashed_gaussian`]: SAC's tanh-Gaussian density ([`SquashedGaussian`] is a
//!   frozen actor; [`crate::algo::Sac`] implements [`Policy`] with its live one).
//! - [`obs_norm`]: a fixed observation standardisation a learner can put in front of its
//!   networks.

pub mod diag_gaussian;
pub mod obs_norm;
pub mod squashed_gaussian;

pub use obs_norm::ObsNorm;
pub use squashed_gaussian::SquashedGaussian;

use crate::export::{export_mlp, ExportError};
use crate::nn::Mlp;
use rail_core::mlp::Actor;
use rand::Rng;

/// Something that acts; see the module docs.
pub trait Policy {
    /// Observation length.
    fn obs_dim(&self) -> usize;

    /// Action length.
    fn act_dim(&self) -> usize;

    /// Write the action for `obs` into `action` (`act_dim` long, in `[-1, 1]`): the mode
    /// when `deterministic`, else a sample drawn with `rng`.
    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]);

    /// `log pi(action | obs)`.
    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32;

    /// [`Policy::act`] with `deterministic = false` (the same action, the same draws
    /// from `rng`), also writing the deterministic action into `mean` and the spread per
    /// channel (a Gaussian policy's standard deviation before its squashing) into `std`
    /// from the same forward pass, for diagnostics. Returns `false` (and writes neither)
    /// for a policy without them.
    fn act_with_stats<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) -> bool {
        let _ = (mean, std);
        self.act(obs, false, rng, action);
        false
    }

    /// The network of the deterministic action on raw observations (`tanh` of its first
    /// `act_dim` outputs), when the policy is one; `None` otherwise.
    fn deterministic_net(&self) -> Option<Mlp> {
        None
    }

    /// The deterministic path as a heap-allocated rail-core [`Actor`] (`[IN, H, H, 2 OUT]`
    /// networks), for the ECU.
    fn export_actor<const IN: usize, const H: usize, const OUT: usize>(
        &self,
    ) -> Result<Box<Actor<IN, H, OUT>>, ExportError>
    where
        Self: Sized,
    {
        let net = self.deterministic_net().ok_or(ExportError::NotAnMlp)?;
        // Built from a constant straight into the box; with H = 256 the value is ~266 KiB,
        // which optimised builds never place on the stack (and debug builds fit a test
        // thread's 2 MiB).
        let mut a = Box::new(Actor::<IN, H, OUT>::ZERO);
        export_mlp(&net, &mut a)?;
        Ok(a)
    }
}
