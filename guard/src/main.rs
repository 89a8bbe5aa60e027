//! No-std / no-panic guard for rail-core. Built, never run: every path `main` reaches
//! must be free of panics, or the release link fails (see `Cargo.toml` for what it
//! links and where).
#![no_std]
#![no_main]

use core::hint::black_box;
use core::mem::MaybeUninit;
use rail_core::mlp::Actor;
use rail_core::{Action, Arm, BanditConfig, CueInputs, Rail, RailConfig, StandardShields, StepInput, Threat};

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

/// Cues that engage every cue (curvature, TTC, OOD), on black-boxed values.
fn cues<const N: usize>() -> CueInputs<N> {
    let mut cues = CueInputs::<N>::clear(black_box(10.0));
    cues.kappa_plan = black_box(0.01);
    cues.yaw_rate = black_box(0.3);
    cues.threat = black_box(Some(Threat { gap: 5.0, closing_speed: 4.0 }));
    cues.ranges = black_box([0.5; N]);
    cues
}

/// The control loop of one instantiation: `step`, `propose` + `commit` (a stale commit
/// too), `feedback`, `begin_episode`, `restore_state` and `reset`, with the human taking
/// over now and then, so the engaged, takeover and feedback paths are all linked for this
/// `N`, `K` and ring size `D`.
fn drive<const N: usize, const K: usize, const D: usize>(rail: &mut Rail<N, K, StandardShields, D>) -> f32 {
    let cues = cues::<N>();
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
                return -6.0;
            };
            if rail.commit(black_box(proposal), None).is_ok() {
                return -7.0;
            }
            out
        };
        acc += out.executed.steer + out.audit.irs;
        let report = rail.feedback(black_box(i % 11 == 0));
        acc += f32::from(report.successes);
        if black_box(i == 50) {
            acc += f32::from(rail.begin_episode());
        }
        if black_box(i == 70) {
            // A state put back, checked (here the controller's own, from a copy).
            let state = black_box(rail.state().clone());
            if rail.restore_state(state).is_err() {
                return -8.0;
            }
        }
    }
    rail.reset();
    acc
}

/// A four-arm library (each standard shield once, the brake bias twice), so the gate
/// also covers a `K` other than the default nine.
fn four_arm_config<const N: usize>() -> RailConfig<N, 4> {
    let d: RailConfig<N, 9> = RailConfig::default();
    let s = d.bandit;
    let shields = [0u8, 1, 1, 2];
    let bandit = BanditConfig::<4> {
        arms: core::array::from_fn(|k| Arm { shield: shields[k], gain: black_box(0.5) }),
        theta0: core::array::from_fn(|k| {
            let mut t = [0.0; 3];
            t[usize::from(shields[k])] = 2.0;
            t
        }),
        learning_rate: s.learning_rate,
        baseline: s.baseline,
        theta_max: s.theta_max,
        temperature: s.temperature,
        temperature_min: s.temperature_min,
        temperature_decay: s.temperature_decay,
        effort_penalty: s.effort_penalty,
        horizon: s.horizon,
        seed: s.seed,
    };
    RailConfig {
        weights: d.weights,
        authority: d.authority,
        ema_beta: d.ema_beta,
        alpha_rate: d.alpha_rate,
        curvature: d.curvature,
        ttc: d.ttc,
        ood: d.ood,
        bandit,
    }
}

#[no_mangle]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    // The default controller, `Rail` = `Rail<72, 9>` with the standard shields and a
    // ring of 64: the one firmware, rail-ffi and rail-train build.
    let config: RailConfig = black_box(RailConfig::default());
    let Ok(mut rail) = Rail::<72, 9>::new(config) else {
        return 2;
    };
    let mut acc = drive(&mut rail);
    // Other beam counts give the OOD product other tile sequences (16 rows: whole
    // tiles only; 37: tiles of several heights down to single rows), here with a
    // shorter ring and with another arm count.
    let Ok(mut small) = Rail::<16, 9, StandardShields, 32>::new(black_box(RailConfig::default())) else {
        return 6;
    };
    acc += drive(&mut small);
    let Ok(mut four) = Rail::<37, 4>::new(black_box(four_arm_config::<37>())) else {
        return 7;
    };
    acc += drive(&mut four);
    let cues = cues::<72>();
    // The gate's own test: with `--features canary` a reachable panic is planted, and
    // the release link must fail.
    #[cfg(feature = "canary")]
    {
        let v = [1.0f32; 4];
        acc += v[black_box(7usize)];
    }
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
    // An exported actor (rail-train's `export` writes one) on the same ECU: `load` on
    // weights of any length, then the action for an observation.
    static mut ACTOR: Actor<95, 64, 2> = Actor::ZERO;
    static WEIGHTS: [f32; 95 * 64] = [0.0; 95 * 64];
    // SAFETY: the only reference ever taken to ACTOR, in a single-threaded binary.
    let actor = unsafe { &mut *core::ptr::addr_of_mut!(ACTOR) };
    let w: &[f32] = black_box(&WEIGHTS);
    if actor.load(w, black_box(w), black_box(w), black_box(w), black_box(w), black_box(w)).is_err() {
        acc += 1.0;
    }
    let a = actor.action(&black_box([0.25f32; 95]));
    acc += a.steer + a.accel;
    black_box(acc);
    0
}
