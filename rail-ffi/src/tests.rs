//! The C ABI exercised from Rust: the same stream through the FFI must give the same
//! bit-pattern lines as rail-core called directly; every error path answers with its
//! code; the committed header is what cbindgen generates.

use super::*;
use rail_core::{FeedbackReport, Flags, StepOutput};
use std::boxed::Box;
use std::string::String;
use std::vec::Vec;

fn boxed<T>() -> Box<T> {
    // The config and controller are ~21-24 KB: keep them off the test thread's stack.
    // SAFETY: all-zero bytes are valid for every type used here (plain numbers and
    // enums with a zero variant), and the allocation has T's layout.
    unsafe {
        let layout = std::alloc::Layout::new::<T>();
        let p = std::alloc::alloc_zeroed(layout).cast::<T>();
        assert!(!p.is_null());
        Box::from_raw(p)
    }
}

/// The line rail-stream renders, rebuilt from the C mirror of the audit record.
fn line_from_mirror(a: &RailAudit, fb: &RailFeedback) -> String {
    let out = StepOutput {
        executed: a.executed.into(),
        audit: rail_core::AuditRecord {
            tick: a.tick,
            cues: a.cues,
            irs: a.irs,
            irs_ema: a.irs_ema,
            dominant: Cue::from_index(usize::from(a.dominant)).unwrap(),
            alpha: a.alpha,
            arm: (a.has_arm != 0).then_some(a.arm),
            arm_probability: a.arm_probability,
            scores: a.scores,
            action: a.action.into(),
            shield_action: a.shield_action.into(),
            executed: a.executed.into(),
            flags: Flags::from_bits_retain(a.flags),
        },
    };
    let fb = FeedbackReport { successes: fb.successes, failures: fb.failures };
    String::from(rail_stream::line(&out, &fb).unwrap().as_str())
}

fn stream_config() -> Box<RailConfig> {
    let mut cfg = boxed::<RailConfig>();
    cfg.fill_from_core(&rail_stream::config().unwrap(), &StandardShields::default());
    cfg
}

#[test]
fn stream_through_the_ffi_matches_rail_core_bit_for_bit() {
    let cfg = stream_config();
    let mut ctrl = boxed::<RailController>();
    let mut err = RailConfigError::NONE;
    assert_eq!(unsafe { rail_init(&mut *ctrl, &*cfg, &mut err) }, RailStatus::RailOk);
    let mut direct: Rail = Rail::new(rail_stream::config().unwrap()).unwrap();
    for i in 0..rail_stream::LEN {
        let (input, takeover) = rail_stream::tick(i);
        let c_input = RailStepInput::from_core(&input);
        let mut u = RailAction::default();
        let mut audit = RailAudit::from_core(&direct.step(&input).audit);
        let want_fb = direct.feedback(takeover);
        let want_audit = audit;
        assert_eq!(unsafe { rail_step(&mut *ctrl, &c_input, &mut u, &mut audit) }, RailStatus::RailOk);
        let mut fb = RailFeedback::default();
        assert_eq!(unsafe { rail_feedback(&mut *ctrl, u8::from(takeover), &mut fb) }, RailStatus::RailOk);
        let mut last = want_audit;
        assert_eq!(unsafe { rail_last_audit(&*ctrl, &mut last) }, RailStatus::RailOk);
        let want_fb = RailFeedback { successes: want_fb.successes, failures: want_fb.failures };
        let got = line_from_mirror(&audit, &fb);
        assert_eq!(got, line_from_mirror(&want_audit, &want_fb), "tick {i}");
        assert_eq!(line_from_mirror(&last, &fb), got);
        assert_eq!(u.steer.to_bits(), audit.executed.steer.to_bits());
    }
}

#[test]
fn default_config_round_trips_through_the_mirror() {
    let mut cfg = boxed::<RailConfig>();
    assert_eq!(unsafe { rail_config_default(&mut *cfg) }, RailStatus::RailOk);
    let rail = cfg.build().unwrap();
    let want = CoreConfig::<RAIL_BEAMS, RAIL_ARMS>::default();
    let got = rail.config();
    assert_eq!(got.weights, want.weights);
    assert_eq!(got.authority, want.authority);
    assert_eq!(got.curvature, want.curvature);
    assert_eq!(got.ttc, want.ttc);
    assert_eq!(got.bandit, want.bandit);
    assert_eq!(got.ood.mean(), want.ood.mean());
    assert_eq!(got.ood.whitening_at(5, 5), want.ood.whitening_at(5, 5));
    assert_eq!(cfg.shields.speed_cap, SpeedCap::default());
    assert_eq!(cfg.shields.steering_guard, SteeringGuard::default());
    assert_eq!(cfg.authority, AuthorityMap::default());
}

#[test]
fn config_errors_name_the_field() {
    use ConfigErrorKind as K;
    use ConfigField as F;
    type Case = (fn(&mut RailConfig), F, K, i32);
    let cases: [Case; 7] = [
        (|c| c.ttc.tau = -1.0, F::TtcTau, K::NotPositive, -1),
        (|c| c.weights = [0.5, 0.5, 0.5], F::Weights, K::NotOnSimplex, -1),
        (|c| c.bandit.horizon = 0, F::BanditHorizon, K::OutOfRange, -1),
        (|c| c.bandit.arms[4].gain = 2.0, F::BanditArmsGain, K::OutOfRange, 4),
        (|c| c.ood.whitening[3][3] = 0.0, F::OodWhitening, K::NotPositive, 3),
        (|c| c.ood.range_tolerance = 0.9, F::OodRangeTolerance, K::OutOfRange, -1),
        (|c| c.shields.speed_cap.k_p = f32::NAN, F::ShieldsSpeedCapKP, K::NotPositive, -1),
    ];
    let mut ctrl = boxed::<RailController>();
    for (break_it, field, kind, index) in cases {
        let mut cfg = boxed::<RailConfig>();
        assert_eq!(unsafe { rail_config_default(&mut *cfg) }, RailStatus::RailOk);
        break_it(&mut cfg);
        let mut err = RailConfigError::NONE;
        assert_eq!(unsafe { rail_init(&mut *ctrl, &*cfg, &mut err) }, RailStatus::RailErrInvalidConfig);
        assert_eq!(err, RailConfigError { field: field as i32, kind: kind as i32, index });
        // The names and ranges C sees are rail-core's table.
        let name = unsafe { core::ffi::CStr::from_ptr(rail_config_field_name(field as i32)) };
        assert_eq!(name.to_str().unwrap(), field.name());
        let allowed = unsafe { core::ffi::CStr::from_ptr(rail_config_field_allowed(field as i32)) };
        assert_eq!(allowed.to_str().unwrap(), field.allowed());
        // A failed init leaves the controller unusable, not half-built.
        let mut u = RailAction::default();
        let input = RailStepInput::from_core(&rail_stream::tick(0).0);
        assert_eq!(
            unsafe { rail_step(&mut *ctrl, &input, &mut u, core::ptr::null_mut()) },
            RailStatus::RailErrNotInitialised
        );
    }
    for code in [RAIL_FIELD_NONE, RAIL_FIELD_OTHER, 12345] {
        let unknown = unsafe { core::ffi::CStr::from_ptr(rail_config_field_name(code)) };
        assert_eq!(unknown.to_str().unwrap(), "unknown");
    }
}

#[test]
fn null_and_uninitialised_pointers_are_refused() {
    use core::ptr::{null, null_mut};
    let cfg = stream_config();
    let mut ctrl = boxed::<RailController>();
    let input = RailStepInput::from_core(&rail_stream::tick(0).0);
    let mut u = RailAction::default();
    let mut a = RailAudit::from_core(&rail_core::AuditRecord {
        tick: 0,
        cues: [0.0; 3],
        irs: 0.0,
        irs_ema: 0.0,
        dominant: Cue::Curvature,
        alpha: 0.0,
        arm: None,
        arm_probability: 0.0,
        scores: [0.0; 9],
        action: Action::ZERO,
        shield_action: Action::ZERO,
        executed: Action::ZERO,
        flags: Flags::EMPTY,
    });
    unsafe {
        assert_eq!(rail_config_default(null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_init(null_mut(), &*cfg, null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_init(&mut *ctrl, null(), null_mut()), RailStatus::RailErrNull);
        // zeroed storage is "not initialised"
        assert_eq!(rail_step(&mut *ctrl, &input, &mut u, null_mut()), RailStatus::RailErrNotInitialised);
        assert_eq!(rail_feedback(&mut *ctrl, 0, null_mut()), RailStatus::RailErrNotInitialised);
        assert_eq!(rail_reset(&mut *ctrl), RailStatus::RailErrNotInitialised);
        assert_eq!(rail_init(&mut *ctrl, &*cfg, null_mut()), RailStatus::RailOk);
        assert_eq!(rail_last_audit(&*ctrl, &mut a), RailStatus::RailErrOutOfRange);
        assert_eq!(rail_step(null_mut(), &input, &mut u, null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_step(&mut *ctrl, null(), &mut u, null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_step(&mut *ctrl, &input, null_mut(), null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_step(&mut *ctrl, &input, &mut u, null_mut()), RailStatus::RailOk);
        assert_eq!(rail_last_audit(&*ctrl, null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_last_audit(&*ctrl, &mut a), RailStatus::RailOk);
        assert_eq!(a.tick, 1);
        assert_eq!(rail_feedback(null_mut(), 0, null_mut()), RailStatus::RailErrNull);
        assert_eq!(rail_reset(&mut *ctrl), RailStatus::RailOk);
        assert_eq!(rail_last_audit(&*ctrl, &mut a), RailStatus::RailErrOutOfRange);
        let name = core::ffi::CStr::from_ptr(rail_status_name(RailStatus::RailErrNotInitialised as i32));
        assert_eq!(name.to_str().unwrap(), "RAIL_ERR_NOT_INITIALISED");
    }
}

#[test]
fn controller_storage_is_declared_large_enough() {
    assert!(size_of::<Inner>() <= 8 * RAIL_CONTROLLER_WORDS);
    assert_eq!(rail_controller_size(), size_of::<RailController>());
    assert_eq!(rail_controller_align(), 64);
    assert_eq!(align_of::<Inner>(), 64, "the OOD factor is 64-byte aligned inside the controller");
}

/// The committed header is what cbindgen generates from these sources.
/// `RAIL_FFI_BLESS=1 cargo test -p rail-ffi header` rewrites it.
#[test]
fn header_is_up_to_date() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).unwrap();
    let bindings = cbindgen::Builder::new().with_config(config).with_crate(dir).generate().expect("cbindgen failed");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).unwrap();
    let path = dir.join("include/rail.h");
    if std::env::var_os("RAIL_FFI_BLESS").is_some() {
        std::fs::create_dir_all(dir.join("include")).unwrap();
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "rail-ffi/include/rail.h is out of date: run `RAIL_FFI_BLESS=1 cargo test -p rail-ffi header` and commit it"
    );
}

#[test]
fn the_c_flag_bits_are_rail_cores() {
    // The header needs literal values; they must be the audit flags' bits.
    let c = [
        (RAIL_FLAG_CURV_INPUT_FAULT, Flags::CURV_INPUT_FAULT),
        (RAIL_FLAG_TTC_INPUT_FAULT, Flags::TTC_INPUT_FAULT),
        (RAIL_FLAG_OOD_INPUT_FAULT, Flags::OOD_INPUT_FAULT),
        (RAIL_FLAG_ACTION_NON_FINITE, Flags::ACTION_NON_FINITE),
        (RAIL_FLAG_ACTION_OUT_OF_RANGE, Flags::ACTION_OUT_OF_RANGE),
        (RAIL_FLAG_ABOVE_THRESHOLD, Flags::ABOVE_THRESHOLD),
        (RAIL_FLAG_SHIELD_ACTIVE, Flags::SHIELD_ACTIVE),
        (RAIL_FLAG_RATE_LIMITED, Flags::RATE_LIMITED),
        (RAIL_FLAG_HUMAN_OVERRIDE, Flags::HUMAN_OVERRIDE),
        (RAIL_FLAG_HUMAN_NON_FINITE, Flags::HUMAN_NON_FINITE),
        (RAIL_FLAG_HUMAN_OUT_OF_RANGE, Flags::HUMAN_OUT_OF_RANGE),
        (RAIL_FLAG_FEEDBACK_OVERFLOW, Flags::FEEDBACK_OVERFLOW),
    ];
    for (bits, flag) in c {
        assert_eq!(bits, flag.bits(), "{flag:?}");
    }
    assert_eq!(c.iter().fold(0, |all, (bits, _)| all | bits), Flags::all().bits(), "every flag has its C name");
}
