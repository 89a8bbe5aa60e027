//! Unit tests of SAC's update, config and trait views.

use super::*;
use crate::policy::ObsNorm;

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
fn an_n_step_row_bootstraps_with_gamma_to_the_n() {
    // Rows reaching 3 steps ahead under gamma 0.9 train exactly as one-step rows under
    // gamma 0.9^3, reward and cost critics both.
    let g = 0.9f32;
    let hitl = super::HitlConfig { cost_critic: Some(super::CostSignal::Environment), ..Default::default() };
    let mut b3 = batch(16, 3, 2, 6);
    b3.bootstrap_steps.fill(3.0);
    b3.costs.iter_mut().enumerate().for_each(|(i, c)| *c = (i % 4) as f32 * 0.25);
    let mut b1 = b3.clone();
    b1.bootstrap_steps.fill(1.0);
    let mut a = Sac::new(SacConfig { gamma: g, hitl: hitl.clone(), ..small_cfg() }).unwrap();
    let mut c = Sac::new(SacConfig { gamma: g.powi(3), hitl: hitl.clone(), ..small_cfg() }).unwrap();
    let mut d = Sac::new(SacConfig { gamma: g, hitl, ..small_cfg() }).unwrap();
    for _ in 0..3 {
        let (sa, sc, sd) = (a.update(&b3), c.update(&b1), d.update(&b1));
        assert_eq!(sa, sc);
        assert_ne!(sa, sd, "the discount must depend on the row's steps");
    }
}

#[test]
fn layer_normalised_critics_save_load_and_learn() {
    use crate::algo::Algorithm;
    let cfg = SacConfig { critic_layer_norm: true, hitl: super::HitlConfig::haco(), ..small_cfg() };
    let mut a = Sac::new(cfg).unwrap();
    assert!(a.critic(0).has_norm() && a.target_critic(1).has_norm() && !a.actor().has_norm());
    assert!(a.cost.as_deref().unwrap().iter().all(|c| c.net.has_norm()));
    let mut b = batch(16, 3, 2, 2);
    b.takeover.iter_mut().step_by(2).for_each(|t| *t = 1.0);
    for _ in 0..3 {
        a.update(&b);
    }
    // The norms' parameters moved off their identity start and are in the checkpoint.
    let ln = a.critic(0).layers[0].norm.as_ref().unwrap();
    assert!(ln.g.iter().any(|&g| g != 1.0) && ln.b.iter().any(|&v| v != 0.0));
    let dir = std::env::temp_dir().join(format!("rail-sac-ln-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("sac.safetensors");
    Algorithm::save(&a, &p).unwrap();
    let mut l = <Sac as Algorithm>::load(&p).unwrap();
    assert_eq!(l.critic(0), a.critic(0));
    assert_eq!(a.update(&b), l.update(&b));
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

#[test]
fn the_reward_scale_is_a_factor_on_the_reward_the_critics_see() {
    // Rewards that are exact halves in f32, so the two runs must agree bit for bit.
    let b = batch(32, 3, 2, 4);
    let mut half = b.clone();
    for r in half.rewards.iter_mut() {
        *r *= 0.5;
    }
    let hitl = |reward_scale| HitlConfig { reward_scale, ..HitlConfig::default() };
    let mut scaled = Sac::new(SacConfig { hitl: hitl(0.5), ..small_cfg() }).unwrap();
    let mut plain = Sac::new(small_cfg()).unwrap();
    for _ in 0..4 {
        assert_eq!(scaled.update(&b), plain.update(&half));
    }
    // And it moves the values: a terminal reward of 1 scaled by 0.25 is learned as 0.25.
    let mut s = Sac::new(SacConfig { hidden: vec![32, 32], hitl: hitl(0.25), ..small_cfg() }).unwrap();
    let mut one = batch(64, 3, 2, 3);
    one.rewards.fill(1.0);
    one.terminated.fill(1.0);
    let mut last = s.update(&one);
    for _ in 0..300 {
        last = s.update(&one);
    }
    assert!((last.mean_q - 0.25).abs() < 0.03, "mean Q {}", last.mean_q);
    let e = Sac::new(SacConfig { hitl: hitl(-1.0), ..small_cfg() }).unwrap_err();
    assert!(e.to_string().contains("hitl.reward_scale"), "{e}");
}

#[test]
fn act_with_stats_is_act_plus_the_mean_and_std_of_the_same_pass() {
    let norm = ObsNorm { shift: vec![0.5, -0.2, 0.1], scale: vec![0.1, 2.0, 0.02] };
    let mut s = Sac::new(SacConfig { obs_norm: Some(norm), ..small_cfg() }).unwrap();
    s.update(&batch(16, 3, 2, 4));
    let obs = [0.3f32, -0.1, 0.2];
    let (mut r1, mut r2) = (rng_for(7, 1), rng_for(7, 1));
    let (mut a1, mut a2, mut mean, mut std, mut det) =
        ([0.0f32; 2], [0.0f32; 2], [0.0f32; 2], [0.0f32; 2], [0.0f32; 2]);
    s.act(&obs, false, &mut r1, &mut a1);
    s.act_with_stats(&obs, &mut r2, &mut a2, &mut mean, &mut std);
    assert_eq!(a1, a2, "the same sampled action");
    assert_eq!(r1.random::<u64>(), r2.random::<u64>(), "the same draws from the generator");
    s.act(&obs, true, &mut r1, &mut det);
    assert_eq!(mean, det, "the mean is the deterministic action");
    assert!(std.iter().all(|&x| x > 0.0 && x.is_finite()), "{std:?}");
}

/// SAC with an environment cost critic, its weight fixed at 0 or learned (SAC-Lag) for
/// an episode limit of 10: the mean episode cost of the last 30 episodes and the
/// multiplier.
fn budget_run(lagrangian: bool) -> (f32, Option<f32>) {
    let gamma = 0.9;
    let cfg = SacConfig {
        obs_dim: 1,
        act_dim: 1,
        hidden: vec![32, 32],
        gamma,
        seed: 3,
        hitl: HitlConfig { cost_critic: Some(CostSignal::Environment), cost_weight: 0.0, ..HitlConfig::default() },
        lagrangian: lagrangian
            .then(|| SacLagrange { lambda_lr: 0.01, ..SacLagrange::for_episode_limit(10.0, 20, gamma) }),
        ..SacConfig::default()
    };
    let mut sac = Sac::new(cfg).unwrap();
    let mut replay = crate::buffer::Replay::new(crate::buffer::ReplayConfig::uniform(10_000, 1, 1)).unwrap();
    let rc = crate::runner::off_policy::RunnerConfig {
        total_steps: 4_000,
        learning_starts: 200,
        batch_size: 64,
        seed: 1,
        ..Default::default()
    };
    let rep = crate::runner::off_policy::train(&mut crate::envs::Budget::new(20), &mut sac, &mut replay, &rc, |_| {});
    let c = &rep.episode_costs[rep.episode_costs.len() - 30..];
    (c.iter().sum::<f32>() / 30.0, sac.lambda())
}

#[test]
fn sac_lag_holds_the_episode_cost_near_its_limit_where_sac_breaks_it() {
    let (free, none) = budget_run(false);
    assert!(free > 17.0 && none.is_none(), "SAC without the multiplier goes for the reward: episode cost {free}");
    let (held, lambda) = budget_run(true);
    assert!((held - 10.0).abs() < 1.5, "SAC-Lag's episode cost {held}, limit 10");
    assert!(lambda.unwrap() > 0.0);
    // The limit needs a cost critic to act on.
    let e = Sac::new(SacConfig { lagrangian: Some(SacLagrange::default()), ..SacConfig::default() }).unwrap_err();
    assert!(e.to_string().contains("lagrangian"), "{e}");
}
