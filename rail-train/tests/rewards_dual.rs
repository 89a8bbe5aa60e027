//! The dual reward against hand-computed values.

use rail_train::rewards::{DualReward, DualRewardConfig, RewardInput};

fn cfg() -> DualRewardConfig {
    DualRewardConfig { takeover: 2.0, safety_event: 5.0, low_irs: 0.5, shield_use: 0.25, actuation: 0.0 }
}

#[test]
fn calm_step_gets_env_reward_plus_full_low_irs_bonus() {
    let r = DualReward::new(cfg()).unwrap();
    let x = RewardInput { env_reward: 1.5, irs: 0.0, alpha: 0.0, ..Default::default() };
    assert_eq!(r.reward(&x), 2.0); // 1.5 + 0.5 * (1 - 0)
}

#[test]
fn every_term_against_hand_values() {
    let r = DualReward::new(cfg()).unwrap();
    let x = RewardInput {
        env_reward: 1.0,
        takeover_start: true,
        safety_event: true,
        irs: 0.5,
        alpha: 0.5,
        action: [0.0; 2],
    };
    let t = r.terms(&x);
    assert_eq!(t.env, 1.0);
    assert_eq!(t.takeover, -2.0);
    assert_eq!(t.safety_event, -5.0);
    assert_eq!(t.low_irs, 0.25); // 0.5 * (1 - 0.5)
    assert_eq!(t.shield_use, -0.125); // 0.25 * 0.5
    assert_eq!(t.total(), 1.0 - 2.0 - 5.0 + 0.25 - 0.125);
}

#[test]
fn takeover_is_charged_only_on_its_first_step() {
    let r = DualReward::new(cfg()).unwrap();
    let first = RewardInput { env_reward: 0.0, takeover_start: true, irs: 1.0, ..Default::default() };
    let later = RewardInput { takeover_start: false, ..first };
    assert_eq!(r.reward(&first), -2.0);
    assert_eq!(r.reward(&later), 0.0);
}

#[test]
fn shield_penalty_ablation_zeroes_only_that_term() {
    let full = DualReward::new(cfg()).unwrap();
    let abl = DualReward::new(cfg().without_shield_penalty()).unwrap();
    let x = RewardInput { env_reward: 0.3, irs: 0.6, alpha: 0.8, ..Default::default() };
    assert_eq!(abl.terms(&x).shield_use, 0.0);
    assert_eq!(abl.terms(&x).low_irs, full.terms(&x).low_irs);
    assert!((abl.reward(&x) - full.reward(&x) - 0.2).abs() < 1e-6);
}

#[test]
fn bad_inputs_saturate_to_the_safe_side() {
    let r = DualReward::new(cfg()).unwrap();
    // NaN IRS = maximal risk (no bonus); NaN alpha = full authority (full penalty);
    // out-of-range values are clamped; a non-finite env reward counts as 0.
    let x = RewardInput { env_reward: f32::NAN, irs: f32::NAN, alpha: f32::NAN, ..Default::default() };
    assert_eq!(r.reward(&x), -0.25);
    let y = RewardInput { env_reward: 0.0, irs: -3.0, alpha: 7.0, ..Default::default() };
    assert_eq!(r.reward(&y), 0.5 - 0.25);
    assert!(r.reward(&RewardInput { env_reward: f32::INFINITY, ..Default::default() }).is_finite());
}

#[test]
fn invalid_weights_are_refused_with_their_name() {
    let e = DualReward::new(DualRewardConfig { low_irs: -1.0, ..cfg() }).unwrap_err();
    assert_eq!(e.field, "low_irs");
    let e = DualReward::new(DualRewardConfig { takeover: f32::NAN, ..cfg() }).unwrap_err();
    assert_eq!(e.field, "takeover");
    assert!(DualReward::new(DualRewardConfig::env_only()).is_ok());
}

#[test]
fn env_only_is_the_plain_task_reward() {
    let r = DualReward::new(DualRewardConfig::env_only()).unwrap();
    let x = RewardInput {
        env_reward: -5.0,
        takeover_start: true,
        safety_event: true,
        irs: 0.7,
        alpha: 1.0,
        action: [1.0; 2],
    };
    assert_eq!(r.reward(&x), -5.0);
}

#[test]
fn the_baselines_shaping_charges_events_and_actuation_by_hand_computed_amounts() {
    let r = DualReward::new(DualRewardConfig::shaped()).unwrap();
    // 1.0 progress, no event, steer 0.6 and accel -0.8: 0.1 * (0.36 + 0.64) / 2 = 0.05.
    let calm = RewardInput { env_reward: 1.0, irs: 0.9, alpha: 1.0, action: [0.6, -0.8], ..Default::default() };
    let t = r.terms(&calm);
    assert!((t.actuation + 0.05).abs() < 1e-7, "{t:?}");
    assert_eq!((t.takeover, t.low_irs, t.shield_use), (0.0, 0.0, 0.0), "no human or layer terms");
    assert!((t.total() - 0.95).abs() < 1e-6);
    // A crash tick: the event's 5 on top; out-of-range and NaN actions count as full.
    let crash = RewardInput { env_reward: -5.0, safety_event: true, action: [3.0, f32::NAN], ..Default::default() };
    let t = r.terms(&crash);
    assert_eq!((t.safety_event, t.actuation), (-5.0, -0.1));
    assert!((t.total() + 10.1).abs() < 1e-6);
    let e = DualReward::new(DualRewardConfig { actuation: -0.1, ..DualRewardConfig::shaped() }).unwrap_err();
    assert_eq!(e.field, "actuation");
}

#[test]
fn config_round_trips_through_json_with_defaults_for_missing_fields() {
    let c: DualRewardConfig = serde_json::from_str(r#"{"takeover": 3.0}"#).unwrap();
    assert_eq!(c, DualRewardConfig { takeover: 3.0, ..DualRewardConfig::default() });
    let s = serde_json::to_string(&cfg()).unwrap();
    assert_eq!(serde_json::from_str::<DualRewardConfig>(&s).unwrap(), cfg());
}
