//! No-std / no-panic guard for rail-core. Built, never run.
#![no_std]
#![no_main]

use core::hint::black_box;
use core::mem::MaybeUninit;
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
        let out = if black_box(i % 2 == 0) {
            rail.step(&input)
        } else {
            // The two-phase tick, and a stale commit (refused, not a panic).
            let proposal = rail.propose(&input.cues, input.action);
            acc += proposal.executed().accel;
            let Ok(out) = rail.commit(proposal, input.human) else {
                return 6;
            };
            if rail.commit(black_box(proposal), None).is_ok() {
                return 7;
            }
            out
        };
        acc += out.executed.steer + out.audit.irs;
        let report = rail.feedback(black_box(i % 11 == 0));
        acc += f32::from(report.successes);
        if black_box(i == 50) {
            acc += f32::from(rail.begin_episode());
        }
    }
    // The gate's own test: with `--features canary` a reachable panic is planted, and
    // the release link must fail.
    #[cfg(feature = "canary")]
    {
        let v = [1.0f32; 4];
        acc += v[black_box(7usize)];
    }
    rail.reset();
    // The in-place construction path firmware uses: default_in, reconfigure, load_with
    // and load, on arbitrary (black-boxed) values, so every panic path must be gone.
    static mut SLOT: MaybeUninit<Rail> = MaybeUninit::uninit();
    // SAFETY: the only reference ever taken to SLOT, in a single-threaded binary.
    let slot = unsafe { &mut *core::ptr::addr_of_mut!(SLOT) };
    let Ok(built) = Rail::default_in(slot) else {
        return 3;
    };
    let mean = black_box([0.6f32; 72]);
    let scale = black_box(4.0f32);
    let edited = built.reconfigure(|cfg| {
        cfg.authority.tau = black_box(0.25);
        cfg.ood.load_with(
            &mean,
            |w| {
                for (i, row) in w.iter_mut().enumerate() {
                    for (j, x) in row.iter_mut().enumerate() {
                        *x = if i == j { scale } else { 0.0 };
                    }
                }
            },
            black_box(8.5),
            black_box(2.0),
        )?;
        let w = black_box(rail.config().ood.whitening());
        cfg.ood.load(&mean, &w, black_box(8.5), black_box(2.0))
    });
    if edited.is_err() {
        return 4;
    }
    let shielded = built.reconfigure_with(|cfg, shields| {
        shields.speed_cap.v_high = black_box(14.0);
        cfg.ood.set_range_tolerance(black_box(0.01))?;
        shields.validate()
    });
    if shielded.is_err() {
        return 5;
    }
    acc += built.step(&black_box(StepInput { cues, action: Action::ZERO, human: None })).audit.irs;
    black_box(acc);
    0
}
