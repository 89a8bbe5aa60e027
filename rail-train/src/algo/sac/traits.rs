//! SAC behind the learner traits: [`crate::algo::Algorithm`], [`crate::policy::Policy`],
//! [`crate::algo::OffPolicy`], [`crate::algo::UpdateStats`].

use super::{Sac, SacConfig, SacStats};
use crate::algo::aux::ActorAuxLoss;
use crate::algo::{AlgoError, Algorithm, LearnerContext, OffPolicy, UpdateStats};
use crate::buffer::Batch;
use crate::nn::Mlp;
use rand::Rng;

impl UpdateStats for SacStats {
    fn scalars(&self) -> Vec<(&'static str, f32)> {
        let mut v = vec![
            ("critic_loss", self.critic_loss),
            ("actor_loss", self.actor_loss),
            ("alpha", self.alpha),
            ("alpha_loss", self.alpha_loss),
            ("mean_q", self.mean_q),
            ("entropy", self.entropy),
        ];
        for (name, x) in [
            ("proxy_loss", self.proxy_loss),
            ("cost_critic_loss", self.cost_critic_loss),
            ("mean_cost_q", self.mean_cost_q),
            ("lambda", self.lambda),
        ] {
            if let Some(x) = x {
                v.push((name, x));
            }
        }
        v.extend_from_slice(&self.aux);
        v
    }

    fn td_abs(&self) -> &[f32] {
        &self.td_abs
    }
}

impl Algorithm for Sac {
    const NAME: &'static str = "sac";
    type Config = SacConfig;
    type Stats = SacStats;

    /// SB3's SAC with the run's shapes, widths, one learning rate for actor, critics and
    /// entropy coefficient, discount, Polyak coefficient, threads, seed and observation
    /// standardisation.
    fn base_config(ctx: &LearnerContext) -> SacConfig {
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

    fn build(cfg: SacConfig) -> Result<Self, AlgoError> {
        Ok(Sac::new(cfg)?)
    }

    fn config(&self) -> &SacConfig {
        &self.cfg
    }

    fn save(&self, path: &std::path::Path) -> Result<(), AlgoError> {
        Ok(Sac::save(self, path)?)
    }

    fn load(path: &std::path::Path) -> Result<Self, AlgoError> {
        Ok(Sac::load(path)?)
    }

    fn add_actor_loss(&mut self, term: Box<dyn ActorAuxLoss>) -> Result<(), AlgoError> {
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

    fn act_with_stats<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) -> bool {
        Sac::act_with_stats(self, obs, rng, action, mean, std);
        true
    }

    fn deterministic_net(&self) -> Option<Mlp> {
        Some(self.policy_net())
    }
}

impl OffPolicy for Sac {
    fn update(&mut self, batch: &Batch) -> SacStats {
        Sac::update(self, batch)
    }

    fn human_fraction(&self) -> Option<f32> {
        self.cfg.hitl.human_fraction
    }
}
