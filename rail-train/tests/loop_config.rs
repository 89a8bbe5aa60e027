//! The run config (`config.json`) holds the simulator's and the human's configs as
//! themselves: the defaults round-trip, every field of each appears, and the run's sim
//! defaults to HACO's setting.

use rail_sim::human::HumanConfig;
use rail_sim::SimConfig;
use rail_train::rail_loop::LoopConfig;

#[test]
fn default_run_config_round_trips_with_sim_and_human_as_themselves() {
    let c = LoopConfig::default();
    assert_eq!(c.sim, SimConfig::haco());
    assert_eq!(c.human, HumanConfig::default());
    assert!(c.human_in_training);
    let text = serde_json::to_string_pretty(&c).unwrap();
    let back: LoopConfig = serde_json::from_str(&text).unwrap();
    assert_eq!(back, c);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let as_text = |x: String| serde_json::from_str::<serde_json::Value>(&x).unwrap();
    assert_eq!(v["sim"], as_text(serde_json::to_string(&SimConfig::haco()).unwrap()));
    assert_eq!(v["human"], as_text(serde_json::to_string(&HumanConfig::default()).unwrap()));
    assert_eq!(v["human"]["danger_model"], "expert_offset");
    // A changed field survives, and an empty file is the default run.
    let mut c = LoopConfig::default();
    c.sim.lane_width = 3.25;
    c.human.trust_radius = 0.125;
    c.human_in_training = false;
    let back: LoopConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    assert_eq!(serde_json::from_str::<LoopConfig>("{}").unwrap(), LoopConfig::default());
}

#[test]
fn an_older_sim_block_reads_the_same_and_typos_are_rejected() {
    // The five keys older run configs wrote for the simulator.
    let old = r#"{"sim": {"traffic_density": 0.06, "accident_prob": 0.8, "map_blocks": 3,
                          "ego_max_speed_kmh": 40.0, "horizon": 1000}}"#;
    let c: LoopConfig = serde_json::from_str(old).unwrap();
    assert_eq!(c.sim, SimConfig::haco());
    let e = serde_json::from_str::<LoopConfig>(r#"{"sim": {"trafic_density": 0.1}}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field `trafic_density`"), "{e}");
    // `in_training` is a run setting now (`human_in_training`), not a human parameter.
    let e = serde_json::from_str::<LoopConfig>(r#"{"human": {"in_training": false}}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field `in_training`"), "{e}");
}

#[test]
fn the_human_block_names_its_rule_and_rejects_typos_in_nested_blocks() {
    let text = serde_json::to_string(&LoopConfig::default()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["human"]["rule"], "density");
    assert_eq!(v["human"]["judge"], "proposed");
    assert_eq!(v["human"]["free_level"], 0.95);
    assert_eq!(v["human"]["motion"]["enabled"], true);
    assert_eq!(v["human"]["expert_policy"]["steer_std"], 0.1365);
    // The legacy rule as a run config writes it.
    let legacy = r#"{"human": {"rule": "legacy", "reaction_delay_steps": 2, "min_takeover_steps": 20}}"#;
    assert_eq!(serde_json::from_str::<LoopConfig>(legacy).unwrap().human, HumanConfig::legacy());
    let c: LoopConfig =
        serde_json::from_str(r#"{"human": {"judge": "mean", "motion": {"lane_offset": 0.8}}}"#).unwrap();
    assert_eq!(c.human.judge, rail_sim::human::JudgedAction::Mean);
    assert_eq!(c.human.motion.lane_offset, 0.8);
    assert_eq!(c.human.motion.heading_error, rail_sim::human::MotionConfig::default().heading_error);
    // A motion block without the acceleration channel's key (every run config written
    // before it existed) keeps the human it had: the channel off; without a motion block,
    // the default human has it on.
    assert_eq!(c.human.motion.accel_error, None);
    assert_eq!(LoopConfig::default().human.motion.accel_error, Some(2.0));
    let c: LoopConfig = serde_json::from_str(r#"{"human": {"motion": {"accel_error": 1.5}}}"#).unwrap();
    assert_eq!(c.human.motion.accel_error, Some(1.5));
    for typo in [
        r#"{"human": {"motion": {"lane_ofset": 1.0}}}"#,
        r#"{"human": {"expert_policy": {"std": 0.1}}}"#,
        r#"{"human": {"rule": "pvp"}}"#,
    ] {
        assert!(serde_json::from_str::<LoopConfig>(typo).is_err(), "{typo}");
    }
}

#[test]
fn the_config_is_validated_once_with_the_world_the_human_and_the_sampler() {
    assert!(LoopConfig::default().validate().is_ok() && LoopConfig::rail().validate().is_ok());
    let e = LoopConfig { balanced_priority: true, priority: None, ..LoopConfig::rail() }.validate().unwrap_err();
    assert!(e.to_string().contains("balanced_priority"), "{e}");
    assert!(LoopConfig { balanced_priority: true, ..LoopConfig::rail() }.validate().is_ok());
    let mut c = LoopConfig::rail();
    c.human.free_level = 1.5;
    assert!(c.validate().unwrap_err().to_string().contains("free_level"));
    let mut c = LoopConfig::rail();
    c.sim.traffic_density = -0.1;
    assert!(c.validate().unwrap_err().to_string().contains("traffic_density"));
    for n in [0, 65] {
        let e = LoopConfig { n_step: n, ..LoopConfig::rail() }.validate().unwrap_err();
        assert!(e.to_string().contains("n_step"), "n_step {n}: {e}");
    }
    assert!(LoopConfig { n_step: 3, ..LoopConfig::rail() }.validate().is_ok());
    // An old config without the keys reads as uniform balanced sampling, one-step TD.
    let old: LoopConfig = serde_json::from_str("{}").unwrap();
    assert!(!old.balanced_priority);
    assert_eq!(old.n_step, 1);
}
