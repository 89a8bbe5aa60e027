//! The log summary, against hand-counted values.

use rail_core::{Action, AuditRecord, Cue, Flags};
use rail_std::summary::LogSummary;

fn rec(tick: u32, irs: f32, dominant: Cue, alpha: f32, arm: Option<u8>, flags: Flags) -> AuditRecord<9> {
    AuditRecord {
        tick,
        cues: [0.0; 3],
        irs,
        irs_ema: irs,
        dominant,
        alpha,
        arm,
        arm_probability: if arm.is_some() { 0.5 } else { 0.0 },
        scores: [0.0; 9],
        action: Action::ZERO,
        shield_action: Action::ZERO,
        executed: Action::ZERO,
        flags,
    }
}

#[test]
fn hand_counted_summary() {
    let h = Flags::HUMAN_OVERRIDE;
    let s = Flags::SHIELD_ACTIVE | Flags::ABOVE_THRESHOLD;
    let log = vec![
        rec(1, 0.0, Cue::Curvature, 0.0, None, Flags::EMPTY),
        rec(2, 0.05, Cue::Ttc, 0.0, None, Flags::EMPTY),
        rec(3, 0.45, Cue::Ttc, 0.5, Some(4), s),
        rec(4, 0.65, Cue::Ttc, 1.0, Some(4), s | h),
        rec(5, 0.35, Cue::Ood, 0.25, Some(7), s | h | Flags::OOD_INPUT_FAULT),
        rec(6, 1.0, Cue::Ood, 0.0, None, Flags::EMPTY),
        rec(7, 0.1, Cue::Curvature, 0.0, None, h),
    ];
    let m = LogSummary::from_records(&log);
    assert_eq!(m.ticks, 7);
    assert_eq!(m.tick_range, Some((1, 7)));
    assert_eq!(m.irs_histogram, [2, 1, 0, 1, 1, 0, 1, 0, 0, 1]);
    assert!((m.irs_mean - (0.0 + 0.05 + 0.45 + 0.65 + 0.35 + 1.0 + 0.1) / 7.0).abs() < 1e-6);
    assert_eq!(m.irs_max, 1.0);
    assert_eq!(m.dominant, [1, 3, 2], "the zero-IRS tick has no dominant cue");
    assert_eq!(m.shield_ticks, 3);
    assert_eq!(m.arm_use, [0, 0, 0, 0, 2, 0, 0, 1, 0]);
    assert!((m.alpha_mean - 1.75 / 7.0).abs() < 1e-9);
    assert_eq!(m.alpha_max, 1.0);
    assert_eq!(m.alpha_active_ticks, 3);
    assert_eq!(m.above_threshold_ticks, 3);
    assert_eq!(m.override_ticks, 3);
    assert_eq!(m.takeovers, 2, "ticks 4-5 are one takeover, tick 7 another");
    assert_eq!(m.input_fault_ticks(), [0, 0, 1]);
    let text = m.to_string();
    for needle in ["7 ticks (tick 1..=7)", "ttc", "2 takeovers, 3 override ticks", "arm 4", "ood_input_fault"] {
        assert!(text.contains(needle), "missing `{needle}` in\n{text}");
    }
    assert_eq!(LogSummary::<9>::from_records(&[]).to_string(), "empty log\n");
}
