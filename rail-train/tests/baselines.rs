//! Each RL and safe-RL baseline, trained briefly without the human on a small world from
//! its own preset ([`LoopConfig::baseline`]), drives better than a random policy: its
//! deterministic policy's mean test return beats uniform random actions' on the same
//! scenes. Fails if a learner, its preset's wiring (reward shaping, cost, multiplier,
//! trust region, running standardisation) or its evaluation breaks.

use rail_sim::closed_loop::NoLayer;
use rail_sim::{Scenes, SimConfig};
use rail_train::algo::{Algorithm, Cpo, OnPolicy, Ppo, Sac};
use rail_train::eval::{evaluate, EvalConfig, GreedyActor};
use rail_train::rail_loop::{build_loop, AttackKind, LoopConfig, OnPolicyTrainer, RailTrainer};
use rail_train::rng::rng_for;
use rand::Rng;

const SCENES: u64 = 6;

/// One block (straight or curve), no traffic: a short route a policy learns quickly.
fn small(method: &str) -> LoopConfig {
    let mut block_weights = [0.0; 8];
    block_weights[0] = 1.0;
    block_weights[1] = 1.0;
    let base = LoopConfig::baseline(method).unwrap();
    let sim = SimConfig {
        map_blocks: 1,
        block_weights,
        traffic_density: 0.0,
        accident_prob: 0.0,
        slow_mover_prob: 0.0,
        horizon: 400,
        ..base.sim.clone()
    };
    LoopConfig { sim, hidden: vec![64, 64], checkpoint_every: 0, ood_calibration_scenes: 2, ..base }
}

fn eval_config() -> EvalConfig {
    EvalConfig {
        scenes: SCENES,
        attacks: vec![],
        human: false,
        agent_alone: false,
        policy_alone: true,
        ..EvalConfig::default()
    }
}

/// Mean test return of `actor` alone.
fn test_return(cfg: &LoopConfig, actor: &GreedyActor, rail: &rail_core::Rail) -> f64 {
    let r = evaluate(cfg, actor, rail, &eval_config(), Default::default(), &|| {}).unwrap();
    r.settings.iter().find(|s| s.setting == "policy-alone").unwrap().tr
}

/// Mean return of uniform random actions on the same test scenes.
fn random_return(cfg: &LoopConfig) -> f64 {
    let mut lp = build_loop(cfg, NoLayer, false, AttackKind::None, 0).unwrap();
    let mut rng = rng_for(5, 0);
    let mut obs = vec![0.0f32; cfg.sim.obs_dim()];
    let mut total = 0.0f64;
    for i in 0..SCENES {
        lp.begin_episode(Scenes::test().seed(i), &mut obs);
        loop {
            let a = rail_core::Action::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0));
            let t = lp.tick(a, Some(&mut obs));
            total += f64::from(t.outcome.reward);
            if t.outcome.done() {
                break;
            }
        }
    }
    total / SCENES as f64
}

fn on_policy<A: OnPolicy>(method: &str, steps: u64, net: impl Fn(&A) -> rail_train::nn::Mlp) -> (f64, f64) {
    let cfg = LoopConfig { steps, n_envs: 4, rollout_steps: 512, ..small(method) };
    let mut t = OnPolicyTrainer::<A>::build(cfg.clone()).unwrap();
    let report = t.run(|_, _, _| {});
    assert_eq!(report.steps, steps);
    let norm = report.normalizer.as_ref().and_then(|n| n.frozen().map(|m| (m, n.cfg.clip_obs)));
    let actor = GreedyActor::clipped(net(&t.agent), norm);
    let rail = rail_core::Rail::new(cfg.rail_config().unwrap()).unwrap();
    (test_return(&cfg, &actor, &rail), random_return(&cfg))
}

fn off_policy(method: &str, steps: u64) -> (f64, f64) {
    let cfg = LoopConfig { steps, train_every: 1, batch: 64, lr: 1e-3, replay_capacity: 10_000, ..small(method) };
    let mut t = RailTrainer::<Sac>::build(cfg.clone()).unwrap();
    t.run_until(steps, |_| true, |_, _| {}).unwrap();
    let actor = GreedyActor::new(t.agent.policy_net());
    (test_return(&cfg, &actor, t.world.rail()), random_return(&cfg))
}

fn check(method: &str, (trained, random): (f64, f64)) {
    eprintln!("{method}: test return {trained:.1}, random {random:.1}");
    assert!(trained > random + 10.0, "{method}: test return {trained:.1} does not beat random actions' {random:.1}");
}

#[test]
fn ppo_rs_beats_a_random_policy() {
    check("ppo-rs", on_policy("ppo-rs", 40_960, Ppo::policy_net));
}

#[test]
fn ppo_lag_beats_a_random_policy() {
    check("ppo-lag", on_policy("ppo-lag", 40_960, Ppo::policy_net));
}

#[test]
fn cpo_beats_a_random_policy() {
    check("cpo", on_policy("cpo", 40_960, Cpo::policy_net));
}

#[test]
fn sac_rs_beats_a_random_policy() {
    check("sac-rs", off_policy("sac-rs", 3_000));
}

#[test]
fn sac_lag_beats_a_random_policy() {
    check("sac-lag", off_policy("sac-lag", 3_000));
}

#[test]
fn the_presets_are_what_the_baselines_document() {
    use rail_train::rewards::DualRewardConfig;
    for m in ["ppo", "sac-rs", "ppo-rs", "sac-lag", "ppo-lag", "cpo"] {
        let c = LoopConfig::baseline(m).unwrap();
        assert!(!c.human_in_training && !c.layer_acts, "{m}: no human, the layer only observes");
        assert_eq!(c.sim, LoopConfig::rail().sim, "{m}: RAIL's world and observation");
        let shaped = m.ends_with("-rs");
        assert_eq!(c.reward, if shaped { DualRewardConfig::shaped() } else { DualRewardConfig::env_only() }, "{m}");
        assert_eq!(c.algo, m);
        c.validate().unwrap();
    }
    let sac = LoopConfig::baseline("sac-rs").unwrap();
    assert_eq!((sac.steps, sac.train_every, sac.batch), (200_000, 4, 256));
    let lag = LoopConfig::baseline("sac-lag").unwrap();
    assert_eq!((lag.steps, lag.train_every, lag.batch), (200_000, 6, 256));
    assert_eq!(lag.algo_settings["hitl.cost_critic"], "environment");
    let ppo = LoopConfig::baseline("ppo-lag").unwrap();
    assert_eq!((ppo.steps, ppo.n_envs, ppo.rollout_steps), (1_000_000, 8, 1024));
    assert!(ppo.vec_normalize.is_some() && ppo.algo_settings.contains_key("lagrangian"));
    let e = LoopConfig::baseline("sac").unwrap_err().to_string();
    assert!(e.contains("not a baseline"), "{e}");
    assert_eq!(Cpo::NAME, LoopConfig::baseline("cpo").unwrap().learner().unwrap());
}

/// `rail dataset record`, `rail train --algo bc --dataset` and `rail eval` end to end on a
/// short recording; a missing or mismatched dataset is refused with the reason.
#[test]
fn bc_trains_from_a_recorded_dataset_through_the_cli() {
    use clap::Parser;
    use rail_train::cli::{run, Cli};
    let dir = std::env::temp_dir().join(format!("rail-bc-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("expert.safetensors");
    let cli = |args: &[&str]| run(Cli::try_parse_from(["rail"].iter().chain(args)).unwrap());
    let d = data.to_str().unwrap();
    cli(&["dataset", "record", "--out", d, "--steps", "300", "--config-set", "sim.horizon=120"]).unwrap();
    let out = dir.join("bc");
    let o = out.to_str().unwrap();
    let small =
        ["--steps", "40", "--hidden", "16,16", "--batch", "32", "--quiet", "--config-set", "ood_calibration_scenes=2"];
    let e = cli(&[&["train", "--algo", "bc", "--out", o][..], &small].concat()).unwrap_err().to_string();
    assert!(e.contains("--dataset FILE") && e.contains("rail dataset record"), "{e}");
    cli(&[&["train", "--algo", "bc", "--dataset", d, "--out", o][..], &small].concat()).unwrap();
    // The refused run wrote nothing: the trained one has the name.
    let run_dir = out.clone();
    assert!(run_dir.join("checkpoints/latest").is_file());
    let r = run_dir.to_str().unwrap();
    cli(&["eval", "--run", r, "--scenes", "2", "--attacks", "none", "--no-human", "--no-layer", "--quiet"]).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["training_data_usage"], 300);
    // A dataset of another world's observation is refused before training.
    let v1 = dir.join("v1.safetensors");
    let v1s = v1.to_str().unwrap();
    cli(&["dataset", "record", "--out", v1s, "--steps", "50", "--config-set", "sim.observation=\"v1\""]).unwrap();
    let e =
        cli(&[&["train", "--algo", "bc", "--dataset", v1s, "--out", o][..], &small].concat()).unwrap_err().to_string();
    assert!(e.contains("the run's world observes 526"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
