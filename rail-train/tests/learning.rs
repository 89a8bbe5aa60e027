//! Learning must work: on a small world, a few thousand steps with the simulated human
//! lift the policy's own success (no human, no safety layer) clearly above an untrained
//! policy's. Fails if the learner, the replay's takeover columns or the loop's wiring
//! break.

use rail_sim::SimConfig;
use rail_train::algo::{Algorithm, Haco, OffPolicy, Sac};
use rail_train::eval::{evaluate, EvalConfig};
use rail_train::rail_loop::{LoopConfig, RailTrainer};

/// One block (straight or curve), no traffic and no accident scenes: the policy must
/// learn to keep its lane and follow the route.
fn small_world(algo: &str, steps: u64) -> LoopConfig {
    let mut block_weights = [0.0; 8];
    block_weights[0] = 1.0;
    block_weights[1] = 1.0;
    let sim = SimConfig {
        map_blocks: 1,
        block_weights,
        traffic_density: 0.0,
        accident_prob: 0.0,
        slow_mover_prob: 0.0,
        horizon: 400,
        ..SimConfig::haco()
    };
    LoopConfig {
        seed: 0,
        steps,
        learning_starts: 100,
        batch: 64,
        hidden: vec![64, 64],
        lr: 1e-3,
        replay_capacity: 10_000,
        checkpoint_every: 0,
        ood_calibration_scenes: 2,
        obs_norm: true,
        sim,
        algo: algo.to_string(),
        ..LoopConfig::default()
    }
}

/// Safe-success rate of the policy alone on 10 test scenes.
fn policy_alone<A: OffPolicy>(t: &RailTrainer<A>) -> f64 {
    let ecfg = EvalConfig {
        scenes: 10,
        attacks: vec![],
        human: false,
        agent_alone: false,
        policy_alone: true,
        ..EvalConfig::default()
    };
    let net = t.agent.deterministic_net().expect("an MLP policy");
    let r = evaluate(
        t.config(),
        &rail_train::eval::GreedyActor::new(net.clone()),
        t.world.rail(),
        &ecfg,
        t.counters(),
        &|| {},
    )
    .unwrap();
    let s = r.settings.iter().find(|s| s.setting == "policy-alone").expect("the policy-alone setting");
    s.tsr
}

/// Policy-alone success before and after training, and the human's share of ticks per
/// window of 1,000 steps.
fn learns<A: OffPolicy>(cfg: LoopConfig) -> (f64, f64, Vec<f64>) {
    let steps = cfg.steps;
    let mut t = RailTrainer::<A>::build(cfg).unwrap();
    let before = policy_alone(&t);
    let mut share = Vec::new();
    t.run_until(
        steps,
        |t| {
            share.extend(t.closed_window().map(|w| w.human_share));
            true
        },
        |_, _| {},
    )
    .unwrap();
    (before, policy_alone(&t), share)
}

fn check(name: &str, (before, after, share): (f64, f64, Vec<f64>)) {
    eprintln!("{name}: policy alone {before} -> {after}, human share per window {share:.3?}");
    assert!(after >= before + 0.5, "{name}: policy alone {before} -> {after}");
    assert_eq!(share.len(), 4, "one window per 1,000 steps");
    assert!(share[3] < 0.5 * share[0], "{name}: the human's share must fall: {share:?}");
}

#[test]
fn haco_learns_to_drive_a_small_world_from_the_human() {
    check("HACO", learns::<Haco>(small_world(Haco::NAME, 4_000)));
}

#[test]
fn rail_learner_learns_to_drive_a_small_world_from_the_human() {
    let mut cfg = small_world(Sac::NAME, 4_000);
    cfg.bc_weight = 10.0;
    cfg.bc_loss = rail_train::algo::BcLoss::Nll;
    check("RAIL learner", learns::<Sac>(cfg));
}
