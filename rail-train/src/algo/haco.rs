//! HACO (Li et al., "Efficient Learning of Safe Driving Policy via Human-AI Copilot
//! Optimization", ICLR 2022; decisionforce/HACO `haco/algo/haco/haco.py`) as an
//! off-policy learner: SAC's update with HACO's terms ([`HitlConfig::haco`]).
//!
//! Per update, on a batch of which at most half are takeover rows (HACO's two FIFO
//! buffers, here [`crate::buffer::Replay::sample_balanced`]):
//!
//! ```text
//! y      = gamma (1 - d) [min_j Qbar_j(s', a') - alpha log pi(a'|s')]      (no reward)
//! L_Qj   = 1/2 mean (Q_j(s, a_exec) - y)^2 - beta mean[I (Q_j(s, a_exec) - Q_j(s, a_agent))]
//! y_c    = c_takeover + gamma (1 - d) min_j Qbar_c,j(s', a')
//! L_Qc,j = 1/2 mean (Q_c,j(s, a_agent) - y_c)^2
//! L_pi   = mean[alpha log pi(a~|s) - min_j Q_j(s, a~) + min_j Q_c,j(s, a~)]
//! ```
//!
//! with `beta = 10`, the automatic entropy coefficient (initial 1, target `-act_dim`),
//! lr 1e-4 for actor, critics and alpha, tau 5e-3, gamma 0.99 and batch 1024 from the
//! run. `I` marks takeover rows, `a_exec` is the human's action on them and the agent's
//! elsewhere, `c_takeover` is HACO's `1 - cos(a_agent, a_human)` charged at a
//! takeover's first step (rail-sim's [`rail_sim::human`]).
//!
//! PVP's bounded variant (Peng et al. 2023, metadriverse/pvp `pvp_td3.py`: on takeover
//! rows `Q(s, a_human) -> +B` and `Q(s, a_agent) -> -B` by squared error) is
//! `hitl.proxy = "pvp"` with `hitl.proxy_weight = 1`, `hitl.proxy_bound = 1`.
//!
//! The checkpoint is SAC's (the config carries the terms), so evaluation and export
//! read it as [`Sac`].

use super::sac::{HitlConfig, Sac, SacConfig, SacStats};
use super::{ActorAuxLoss, AlgoError, Algorithm, LearnerContext, OffPolicy};
use crate::buffer::Batch;
use crate::nn::Mlp;
use crate::policy::Policy;
use rand::Rng;

/// The HACO learner: [`Sac`] with [`HitlConfig::haco`]'s terms; see the module docs.
#[derive(Debug)]
pub struct Haco(pub Sac);

impl Algorithm for Haco {
    const NAME: &'static str = "haco";
    type Config = SacConfig;
    type Stats = SacStats;

    /// HACO's hyperparameters with the run's shapes, widths, learning rate (HACO:
    /// 1e-4), discount, Polyak coefficient, threads, seed and observation
    /// standardisation.
    fn base_config(ctx: &LearnerContext) -> SacConfig {
        SacConfig { hitl: HitlConfig::haco(), ..Sac::base_config(ctx) }
    }

    fn build(cfg: SacConfig) -> Result<Self, AlgoError> {
        Ok(Haco(Sac::new(cfg)?))
    }

    fn config(&self) -> &SacConfig {
        self.0.config()
    }

    fn save(&self, path: &std::path::Path) -> Result<(), AlgoError> {
        Ok(self.0.save(path)?)
    }

    fn load(path: &std::path::Path) -> Result<Self, AlgoError> {
        Ok(Haco(Sac::load(path)?))
    }

    fn add_actor_loss(&mut self, term: Box<dyn ActorAuxLoss>) -> Result<(), AlgoError> {
        self.0.add_actor_loss(term);
        Ok(())
    }
}

impl Policy for Haco {
    fn obs_dim(&self) -> usize {
        self.0.config().obs_dim
    }

    fn act_dim(&self) -> usize {
        self.0.config().act_dim
    }

    fn act<R: Rng + ?Sized>(&mut self, obs: &[f32], deterministic: bool, rng: &mut R, action: &mut [f32]) {
        self.0.act(obs, deterministic, rng, action)
    }

    fn log_prob(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        self.0.log_prob(obs, action)
    }

    fn act_with_stats<R: Rng + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
        mean: &mut [f32],
        std: &mut [f32],
    ) -> bool {
        self.0.act_with_stats(obs, rng, action, mean, std);
        true
    }

    fn deterministic_net(&self) -> Option<Mlp> {
        Some(self.0.policy_net())
    }
}

impl OffPolicy for Haco {
    fn update(&mut self, batch: &Batch) -> SacStats {
        self.0.update(batch)
    }

    fn human_fraction(&self) -> Option<f32> {
        self.0.config().hitl.human_fraction
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::sac::tests::{batch, small_cfg};
    use crate::algo::{CostSignal, Proxy};
    use crate::nn::gemm::Par;
    use crate::nn::Tape;

    fn q(net: &Mlp, s: &[f32], a: &[f32]) -> f32 {
        let x: Vec<f32> = s.iter().chain(a).copied().collect();
        net.forward(&x, 1, &mut Tape::default(), Par::Seq)[0]
    }

    /// A batch whose even rows are takeovers with the human's action `a_h` and the
    /// agent's action `-a_h` (the agent proposed the opposite), odd rows the agent's own.
    fn takeover_batch() -> Batch {
        let mut b = batch(64, 3, 2, 11);
        b.rewards.fill(0.0);
        for i in 0..64 {
            let human = i % 2 == 0;
            b.takeover[i] = if human { 1.0 } else { 0.0 };
            for j in 0..2 {
                let a = b.actions[2 * i + j];
                b.agent_actions[2 * i + j] = if human { -a } else { a };
            }
        }
        b
    }

    fn haco_cfg(hitl: HitlConfig) -> SacConfig {
        SacConfig { hitl, actor_lr: 3e-3, critic_lr: 3e-3, ..small_cfg() }
    }

    /// Mean over the takeover rows of `Q_1(s, a_human) - Q_1(s, a_agent)`, and of the two.
    fn gap(s: &Sac, b: &Batch) -> (f32, f32, f32) {
        let (mut d, mut qh, mut qa, mut n) = (0.0, 0.0, 0.0, 0.0);
        for i in (0..b.size).filter(|&i| b.takeover[i] > 0.0) {
            let o = &b.obs[3 * i..3 * i + 3];
            let h = q(s.critic(0), o, &b.actions[2 * i..2 * i + 2]);
            let a = q(s.critic(0), o, &b.agent_actions[2 * i..2 * i + 2]);
            (d, qh, qa, n) = (d + h - a, qh + h, qa + a, n + 1.0);
        }
        (d / n, qh / n, qa / n)
    }

    #[test]
    fn haco_proxy_term_ranks_the_human_action_above_the_agents() {
        let b = takeover_batch();
        let mut plain = Sac::new(haco_cfg(HitlConfig { reward: false, ..HitlConfig::default() })).unwrap();
        let mut haco = Sac::new(haco_cfg(HitlConfig { cost_critic: None, ..HitlConfig::haco() })).unwrap();
        let mut proxy = 0.0;
        for _ in 0..200 {
            plain.update(&b);
            proxy = haco.update(&b).proxy_loss.expect("HACO reports its proxy term");
        }
        let (g_plain, _, _) = gap(&plain, &b);
        let (g_haco, _, _) = gap(&haco, &b);
        assert!(g_haco > 1.0, "HACO's gap Q(s, a_h) - Q(s, a_n) = {g_haco}");
        assert!(g_haco > 10.0 * g_plain.abs(), "without the term the gap is {g_plain}");
        assert!(proxy < 0.0, "the reported term is -beta * mean gap: {proxy}");
    }

    #[test]
    fn pvp_bounded_proxy_drives_the_values_to_plus_and_minus_the_bound() {
        let b = takeover_batch();
        let hitl = HitlConfig {
            reward: false,
            proxy: Proxy::Pvp,
            proxy_weight: 1.0,
            proxy_bound: 1.0,
            ..HitlConfig::default()
        };
        let mut s = Sac::new(SacConfig { gamma: 0.0, ..haco_cfg(hitl) }).unwrap();
        for _ in 0..400 {
            s.update(&b);
        }
        // With gamma = 0 the TD target is 0 on every row: on a takeover row the minimum
        // of 1/2 (q - 0)^2 + 1/2 (q - 1)^2 is q = 1/2 for the human's (executed) action;
        // the agent's action only has the bounded term, minimal at -1.
        let (_, qh, qa) = gap(&s, &b);
        assert!((qh - 0.5).abs() < 0.1, "Q(s, a_human) = {qh}");
        assert!((qa + 1.0).abs() < 0.1, "Q(s, a_agent) = {qa}");
    }

    #[test]
    fn cost_critic_learns_the_takeover_cost_of_the_agents_action_and_the_actor_avoids_it() {
        // Takeover cost 1 where the agent steered right (a_0 > 0), else 0; no reward.
        let mut b = batch(128, 3, 2, 12);
        b.rewards.fill(0.0);
        for i in 0..128 {
            b.agent_actions[2 * i] = if i % 2 == 0 { 0.8 } else { -0.8 };
            b.agent_actions[2 * i + 1] = 0.0;
            b.takeover_cost[i] = if i % 2 == 0 { 1.0 } else { 0.0 };
            // The executed action is unrelated to the cost.
            b.actions[2 * i] = 0.0;
        }
        let hitl = HitlConfig {
            reward: false,
            cost_critic: Some(CostSignal::Takeover),
            cost_weight: 1.0,
            ..HitlConfig::default()
        };
        let mut s = Sac::new(SacConfig { gamma: 0.0, ..haco_cfg(hitl) }).unwrap();
        let mut st = SacStats::default();
        for _ in 0..400 {
            st = s.update(&b);
        }
        let cost = s.cost.as_deref().expect("cost critics");
        let o = &b.obs[..3];
        let (right, left) = (q(&cost[0].net, o, &[0.8, 0.0]), q(&cost[0].net, o, &[-0.8, 0.0]));
        assert!((right - 1.0).abs() < 0.15 && left.abs() < 0.15, "Q_c right {right}, left {left}");
        assert!(st.cost_critic_loss.is_some() && st.mean_cost_q.is_some());
        let mut r = crate::rng::rng_for(0, 0);
        let mut a = [0.0f32; 2];
        let mut mean_steer = 0.0;
        for i in 0..32 {
            s.act(&b.obs[3 * i..3 * i + 3], true, &mut r, &mut a);
            mean_steer += a[0] / 32.0;
        }
        assert!(mean_steer < -0.3, "the actor steers away from the costly side: {mean_steer}");
    }

    #[test]
    fn haco_checkpoint_continues_bit_identically() {
        let b = takeover_batch();
        let mut a = Haco::build(haco_cfg(HitlConfig::haco())).unwrap();
        for _ in 0..3 {
            a.update(&b);
        }
        let dir = std::env::temp_dir().join(format!("rail-train-haco-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("haco.safetensors");
        Algorithm::save(&a, &p).unwrap();
        let mut c = <Haco as Algorithm>::load(&p).unwrap();
        assert_eq!(c.config(), a.config());
        for _ in 0..3 {
            assert_eq!(a.update(&b), c.update(&b));
        }
        let (ka, kc) = (a.0.cost.as_deref().unwrap(), c.0.cost.as_deref().unwrap());
        assert_eq!(ka[1].target, kc[1].target);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn haco_base_config_is_hacos() {
        let ctx = LearnerContext {
            obs_dim: 10,
            act_dim: 2,
            hidden: vec![256, 256],
            lr: 1e-4,
            gamma: 0.99,
            tau: 0.005,
            threads: 1,
            seed: 0,
            obs_norm: None,
        };
        let c = Haco::base_config(&ctx);
        assert_eq!(c.hitl, HitlConfig::haco());
        assert_eq!(
            (c.actor_lr, c.critic_lr, c.alpha_lr, c.init_alpha, c.target_entropy),
            (1e-4, 1e-4, 1e-4, 1.0, None)
        );
        assert!(!c.hitl.reward && c.hitl.proxy_weight == 10.0 && c.hitl.human_fraction == Some(0.5));
        let h = Haco::build(c).unwrap();
        assert_eq!(h.human_fraction(), Some(0.5));
    }
}
