//! The attack matrix on a few scenes (a smoke test), and the full 20-scene table behind
//! `#[ignore]`: `cargo test --release -p rail-sim --test attack_matrix -- --ignored --nocapture`
//! (the same table as `cargo run --release --example attack_matrix`).

use rail_sim::attack::eval::{matrix_markdown, run_matrix, Driver};
use rail_sim::attack::{AttackConfig, AttackKind};
use rail_sim::human::{HumanConfig, SimulatedHuman};
use rail_sim::{DrivingEnv, Scenes, SimConfig};

#[test]
fn matrix_is_reproducible_and_the_human_only_acts_under_attack() {
    let human = SimulatedHuman::new(HumanConfig::default()).unwrap();
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let seeds = 1000..1002;
    let kinds = [AttackKind::None, AttackKind::CanInjection, AttackKind::LidarSpoof];
    let (rep, recs) =
        run_matrix(&mut env, Driver::ExpertWithHuman, &human, &kinds, &AttackConfig::of, seeds.clone()).unwrap();
    let (_, again) =
        run_matrix(&mut env, Driver::ExpertWithHuman, &human, &kinds, &AttackConfig::of, seeds.clone()).unwrap();
    assert_eq!(recs, again);
    assert_eq!(rep.get(AttackKind::CanInjection).unwrap().episodes, 2);
    // The expert reads the truth: a sensor-only attack changes nothing the human reacts
    // to. (The density rule's motion trigger can still take over from the expert itself,
    // where its obstacle escape leaves the lane-centre band the human judges against:
    // seed 1001 here.)
    let (none, spoof) = (rep.get(AttackKind::None).unwrap(), rep.get(AttackKind::LidarSpoof).unwrap());
    assert_eq!((none.takeovers, none.takeover_steps), (spoof.takeovers, spoof.takeover_steps));
    assert!(rep.get(AttackKind::CanInjection).unwrap().takeovers > none.takeovers);
    for r in &recs {
        assert_eq!(r.windows.is_empty(), r.kind == AttackKind::None);
    }
    // The legacy human, which judges commands only, has nothing to correct at all.
    let legacy = SimulatedHuman::new(HumanConfig::legacy()).unwrap();
    let (rep, _) = run_matrix(&mut env, Driver::ExpertWithHuman, &legacy, &kinds, &AttackConfig::of, seeds).unwrap();
    assert_eq!(rep.get(AttackKind::None).unwrap().takeovers, 0);
    assert_eq!(rep.get(AttackKind::LidarSpoof).unwrap().takeovers, 0);
}

#[test]
#[ignore = "full attack matrix (20 scenes x 7 attacks x 3 drivers); run in release"]
fn full_attack_matrix() {
    let human = SimulatedHuman::new(HumanConfig::default()).unwrap();
    let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
    let split = Scenes::test();
    let table = matrix_markdown(&mut env, &Driver::ALL, &human, split.start..split.start + 20).unwrap();
    println!("{table}");
}
