//! No-std / no-panic guard for rail-core. Built, never run.
#![no_std]
#![no_main]

use core::hint::black_box;
use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput, Threat};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    extern "C" {
        // Deliberately undefined: if the optimiser cannot remove every path to this
        // handler, the release link fails and names this symbol.
        fn rail_core_panic_is_reachable() -> !;
    }
    // SAFETY: never defined, so never called; it only exists to fail the link.
    unsafe { rail_core_panic_is_reachable() }
}

#[no_mangle]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    let config: RailConfig = black_box(RailConfig::default());
    let Ok(mut rail) = Rail::<72, 9>::new(config) else {
        return 2;
    };
    let mut cues = CueInputs::<72>::clear(black_box(10.0));
    cues.kappa_plan = black_box(0.01);
    cues.yaw_rate = black_box(0.3);
    cues.threat = black_box(Some(Threat { gap: 5.0, closing_speed: 4.0 }));
    cues.ranges = black_box([0.5; 72]);
    let mut acc = 0.0f32;
    for i in 0..black_box(100u32) {
        let input = black_box(StepInput {
            cues,
            action: Action::new(black_box(0.1), black_box(0.3)),
            human: black_box(if i % 7 == 0 { Some(Action::new(0.0, -1.0)) } else { None }),
        });
        let out = rail.step(&input);
        acc += out.executed.steer + out.audit.irs;
        let report = rail.feedback(black_box(i % 11 == 0));
        acc += f32::from(report.successes);
    }
    // The gate's own test: with `--features canary` a reachable panic is planted, and
    // the release link must fail.
    #[cfg(feature = "canary")]
    {
        let v = [1.0f32; 4];
        acc += v[black_box(7usize)];
    }
    rail.reset();
    black_box(acc);
    0
}
