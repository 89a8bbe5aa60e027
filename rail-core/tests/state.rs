//! The controller's state is data: serialised to JSON after any run, read back and
//! restored into a fresh controller, it goes on bit for bit as the uninterrupted one
//! (outputs, audits, feedback), and a state that is not one the controller could be in
//! is refused. Needs the `serde` feature (on in `cargo test --workspace`).
#![cfg(feature = "serde")]

mod common;

use common::*;
use proptest::prelude::*;
use rail_core::rng::Pcg32;
use rail_core::{
    Action, CueInputs, FeedbackReport, Rail, RailState, StandardShields, StateError, StateField, StepInput, StepOutput,
    Threat,
};

type RingRail<const D: usize> = Rail<N, 9, StandardShields, D>;

fn fresh<const D: usize>() -> RingRail<D> {
    Rail::new(rail().config().clone()).unwrap()
}

/// Bit patterns of everything in an output, so `-0.0 != 0.0` and NaN payloads count.
fn bits(out: &StepOutput<9>) -> Vec<u32> {
    let a = &out.audit;
    let mut v = vec![a.tick, a.flags.bits(), a.dominant as u32, a.arm.map_or(u32::MAX, u32::from)];
    let fs = [a.irs, a.irs_ema, a.alpha, a.arm_probability];
    let acts = [out.executed, a.action, a.shield_action, a.executed];
    v.extend(a.cues.iter().chain(&fs).chain(&a.scores).map(|x| x.to_bits()));
    v.extend(acts.iter().flat_map(|x| [x.steer.to_bits(), x.accel.to_bits()]));
    v
}

/// One tick of a closed loop, with everything a caller may do around it.
#[derive(Clone, Copy, Debug)]
struct Tick {
    input: StepInput<N>,
    /// `None`: no feedback this tick; `Some(t)`: `feedback(t)`.
    feedback: Option<bool>,
    new_episode: bool,
}

fn ticks(len: core::ops::Range<usize>) -> impl Strategy<Value = Vec<Tick>> {
    let risky = (any_inputs(), 0.0f32..3.0, -20.0f32..20.0)
        .prop_map(|(cues, gap, closing_speed)| CueInputs { threat: Some(Threat { gap, closing_speed }), ..cues });
    let cues = prop_oneof![2 => any_inputs(), 1 => finite_inputs(), 2 => risky];
    let tick = (
        step_input(cues, any_action(), true),
        prop::option::weighted(0.8, prop::bool::weighted(0.1)),
        prop::bool::weighted(0.03),
    )
        .prop_map(|(input, feedback, new_episode)| Tick { input, feedback, new_episode });
    prop::collection::vec(tick, len)
}

type Trace = Vec<(Vec<u32>, Option<FeedbackReport>, Option<u16>)>;

fn run<const D: usize>(rail: &mut RingRail<D>, seq: &[Tick]) -> Trace {
    seq.iter()
        .map(|t| {
            let dropped = t.new_episode.then(|| rail.begin_episode());
            let out = bits(&rail.step(&t.input));
            (out, t.feedback.map(|takeover| rail.feedback(takeover)), dropped)
        })
        .collect()
}

/// Serialise `rail`'s state, read it back into a fresh controller.
fn through_json<const D: usize>(rail: &RingRail<D>) -> (RingRail<D>, String) {
    let json = serde_json::to_string(rail.state()).unwrap();
    let state: RailState<9, D> = serde_json::from_str(&json).unwrap();
    let mut resumed = fresh::<D>();
    resumed.restore_state(state).unwrap();
    (resumed, json)
}

fn resume_is_bit_exact<const D: usize>(before: &[Tick], after: &[Tick]) -> Result<(), TestCaseError> {
    let mut whole = fresh::<D>();
    run(&mut whole, before);
    let (mut resumed, json) = through_json(&whole);
    prop_assert_eq!(serde_json::to_string(resumed.state()).unwrap(), json, "the state reads back as itself");
    prop_assert_eq!(run(&mut resumed, after), run(&mut whole, after));
    prop_assert_eq!(serde_json::to_string(resumed.state()).unwrap(), serde_json::to_string(whole.state()).unwrap());
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, ..ProptestConfig::default() })]

    #[test]
    fn a_restored_state_goes_on_bit_for_bit(before in ticks(0..100), after in ticks(1..100)) {
        resume_is_bit_exact::<64>(&before, &after)?;
    }

    /// A ring that overflows: a full ring of pending decisions survives the trip.
    #[test]
    fn a_restored_full_ring_goes_on_bit_for_bit(before in ticks(0..100), after in ticks(1..60)) {
        resume_is_bit_exact::<21>(&before, &after)?;
    }
}

/// A seeded drive of 6000 ticks, checkpointed every 500 through JSON into a new
/// controller, against the same drive uninterrupted.
#[test]
fn a_long_run_checkpointed_every_500_ticks_matches_the_uninterrupted_one() {
    let mut rng = Pcg32::new(2026, 13);
    let mut unit = move || rng.next_f32();
    let inputs: Vec<(StepInput<N>, bool)> = (0..6000)
        .map(|i| {
            let phase = (i / 300) % 4;
            let threat = (phase >= 2).then(|| Threat { gap: 3.0 * unit(), closing_speed: 12.0 * unit() - 2.0 });
            let mut cues = CueInputs { threat, ranges: [0.8; N], ..CueInputs::clear(15.0 * unit()) };
            cues.kappa_plan = 0.05 * (unit() - 0.5);
            cues.yaw_rate = 0.5 * (unit() - 0.5);
            if i % 97 == 0 {
                cues.ranges[3] = f32::NAN;
            }
            let action = Action::new(2.0 * unit() - 1.0, 2.0 * unit() - 1.0);
            let human = (unit() < 0.03).then(|| Action::new(0.0, -1.0));
            let takeover = human.is_some() || unit() < 0.01;
            (StepInput { cues, action, human }, takeover)
        })
        .collect();
    let mut whole = fresh::<64>();
    let mut pieces = fresh::<64>();
    let mut engaged = 0;
    for (i, (input, takeover)) in inputs.iter().enumerate() {
        if i % 500 == 0 {
            pieces = through_json(&pieces).0;
        }
        if i % 1500 == 0 {
            whole.begin_episode();
            pieces.begin_episode();
        }
        let (a, b) = (whole.step(input), pieces.step(input));
        assert_eq!(bits(&a), bits(&b), "tick {i}");
        engaged += usize::from(a.audit.arm.is_some());
        assert_eq!(whole.feedback(*takeover), pieces.feedback(*takeover), "feedback {i}");
    }
    assert!(engaged > 1000, "the drive engages the shields ({engaged} ticks)");
    assert!(whole.state().bandit().updates() > 1000);
}

fn driven() -> RingRail<64> {
    let mut rail = fresh::<64>();
    let cues = CueInputs { threat: Some(Threat { gap: 0.0, closing_speed: 10.0 }), ..CueInputs::clear(10.0) };
    for _ in 0..40 {
        rail.step(&StepInput { cues, action: Action::new(0.2, 0.8), human: None });
        rail.feedback(false);
    }
    rail
}

fn json_of(rail: &RingRail<64>) -> serde_json::Value {
    serde_json::to_value(rail.state()).unwrap()
}

fn restore(v: &serde_json::Value) -> Result<(), StateError> {
    let state: RailState<9, 64> = serde_json::from_value(v.clone()).unwrap();
    fresh::<64>().restore_state(state)
}

#[test]
fn the_serialised_form_is_readable_data() {
    let rail = driven();
    let v = json_of(&rail);
    let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    keys.sort_unstable();
    assert_eq!(keys, ["alpha", "bandit", "ema", "pending", "takeover", "tick"]);
    // The parameters one row per arm, as in the configuration's theta0.
    let theta: [[f32; 3]; 9] = serde_json::from_value(v["bandit"]["theta"].clone()).unwrap();
    assert_eq!(theta, rail.state().bandit().theta());
    assert_eq!(v["pending"].as_array().unwrap().len(), rail.state().pending().count());
    assert_eq!(v["tick"], 40);
    assert_eq!(v["ema"]["primed"], true);
}

#[test]
fn a_state_no_controller_could_be_in_is_refused() {
    let good = json_of(&driven());
    assert_eq!(restore(&good), Ok(()));
    let bad = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        edit(&mut v);
        restore(&v).unwrap_err()
    };
    assert_eq!(bad(&|v| v["bandit"]["theta"][4][1] = 8.5.into()).field, StateField::BanditTheta);
    assert_eq!(bad(&|v| v["bandit"]["temperature"] = 0.05.into()).field, StateField::BanditTemperature);
    let inc = good["bandit"]["rng"]["inc"].as_u64().unwrap();
    assert_eq!(bad(&|v| v["bandit"]["rng"]["inc"] = (inc & !1).into()).field, StateField::BanditRng);
    let e = bad(&|v| v["pending"][2]["arm"] = 9.into());
    assert_eq!((e.field, e.index), (StateField::PendingArm, Some(2)));
    assert_eq!(bad(&|v| v["alpha"] = 2.0.into()).field, StateField::Alpha);
    assert_eq!(bad(&|v| v["ema"]["primed"] = false.into()).field, StateField::Ema);
}

#[test]
fn a_malformed_state_does_not_deserialise() {
    let good = json_of(&driven());
    let parse = |v: serde_json::Value| serde_json::from_value::<RailState<9, 64>>(v);
    // More pending decisions than the ring holds.
    let mut v = good.clone();
    let one = v["pending"][0].clone();
    v["pending"] = serde_json::Value::Array(vec![one; 65]);
    assert!(parse(v).is_err());
    // A missing or an unknown key.
    let mut v = good.clone();
    v.as_object_mut().unwrap().remove("alpha");
    assert!(parse(v).is_err());
    let mut v = good.clone();
    v["bandit"]["momentum"] = 0.5.into();
    assert!(parse(v).is_err());
    // Eight arms' parameters for a nine-arm bandit.
    let mut v = good.clone();
    v["bandit"]["theta"].as_array_mut().unwrap().pop();
    assert!(parse(v).is_err());
    // A non-finite value (JSON has none: serde_json writes it as null).
    let mut v = good;
    v["alpha"] = serde_json::Value::Null;
    assert!(parse(v).is_err());
}

#[test]
fn restoring_makes_earlier_proposals_stale() {
    let mut rail = driven();
    let saved = rail.state().clone();
    let cues = CueInputs::clear(10.0);
    let p = rail.propose(&cues, Action::ZERO);
    rail.restore_state(saved).unwrap();
    assert!(rail.commit(p, None).is_err());
}
