//! Building a controller in place (`Rail::default_in`, `Rail::reconfigure`,
//! `OodModel::load` / `load_with`) gives the same controller as the by-value
//! constructors, and a failed edit leaves a valid one.

use core::mem::MaybeUninit;
use rail_core::{Action, ConfigError, CueInputs, OodModel, Rail, RailConfig, StepInput, Threat};

const N: usize = 72;

fn mean() -> [f32; N] {
    core::array::from_fn(|i| 0.5 + 0.3 * libm::sinf(i as f32 * 0.2))
}

fn fill(w: &mut [[f32; N]; N]) {
    for (i, row) in w.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            // Junk above the diagonal: the constructors must ignore it.
            *x = if i == j {
                3.0 + 0.01 * i as f32
            } else if j < i {
                0.02 * libm::cosf((i * N + j) as f32)
            } else {
                99.0
            };
        }
    }
}

fn whitening() -> Box<[[f32; N]; N]> {
    let mut w = Box::new([[0.0f32; N]; N]);
    fill(&mut w);
    w
}

fn scan(t: usize) -> [f32; N] {
    core::array::from_fn(|i| (0.5 + 0.4 * libm::sinf(0.3 * (i + t) as f32)).clamp(0.0, 1.0))
}

fn inputs(t: usize) -> StepInput<N> {
    let mut cues = CueInputs::<N>::clear(11.0);
    cues.ranges = scan(t);
    cues.kappa_plan = 0.01 * (t % 7) as f32;
    cues.yaw_rate = 0.1;
    cues.threat = Some(Threat { gap: 2.0 + (t % 30) as f32, closing_speed: 6.0 });
    StepInput { cues, action: Action::new(0.1, 0.3), human: None }
}

/// Step both controllers over the same stream; every audit record must agree bit for bit.
fn same_run(a: &mut Rail, b: &mut Rail) {
    for t in 0..300 {
        let (x, y) = (a.step(&inputs(t)), b.step(&inputs(t)));
        assert_eq!(format!("{x:?}"), format!("{y:?}"), "tick {t}");
        let takeover = t % 53 == 0;
        assert_eq!(a.feedback(takeover), b.feedback(takeover));
    }
}

#[test]
fn load_and_load_with_are_new() {
    let w = whitening();
    let by_value = OodModel::new(mean(), *w, 8.0, 2.0).unwrap();
    let mut loaded = OodModel::<N>::isotropic(0.8, 0.25).unwrap();
    loaded.load(&mean(), &w, 8.0, 2.0).unwrap();
    assert_eq!(loaded, by_value);
    let mut filled = OodModel::<N>::isotropic(0.8, 0.25).unwrap();
    filled.load_with(&mean(), fill, 8.0, 2.0).unwrap();
    assert_eq!(filled, by_value);
    assert_eq!(filled.whitening_at(2, 5), 0.0, "upper triangle zeroed");
    for t in 0..20 {
        assert_eq!(filled.distance(&scan(t)).map(f32::to_bits), by_value.distance(&scan(t)).map(f32::to_bits));
    }
}

#[test]
fn failed_loads_leave_a_valid_model() {
    let good = OodModel::new(mean(), *whitening(), 8.0, 2.0).unwrap();
    let mut m = good.clone();
    let mut bad = whitening();
    bad[4][4] = 0.0;
    let e = m.load(&mean(), &bad, 8.0, 2.0).unwrap_err();
    assert_eq!(e.field, "ood.whitening");
    assert_eq!(m, good, "load checks before it writes");
    let mut nan_mean = mean();
    nan_mean[3] = f32::NAN;
    assert_eq!(m.load(&nan_mean, &whitening(), 8.0, 2.0).unwrap_err().field, "ood.mean");
    assert_eq!(m.load(&mean(), &whitening(), 8.0, 0.0).unwrap_err().field, "ood.delta_m");
    assert_eq!(m, good);
    // load_with has already overwritten the factor: it falls back to the placeholder.
    let e = m
        .load_with(
            &mean(),
            |w| {
                fill(w);
                w[7][3] = f32::INFINITY
            },
            8.0,
            2.0,
        )
        .unwrap_err();
    assert_eq!(e.field, "ood.whitening");
    assert_eq!(m, OodModel::isotropic(0.8, 0.25).unwrap());
}

#[test]
fn default_in_is_the_default_controller() {
    let mut slot = Box::new(MaybeUninit::<Rail>::uninit());
    let a = Rail::default_in(&mut slot).unwrap();
    let mut b: Rail = Rail::new(RailConfig::default()).unwrap();
    assert_eq!(a.config(), b.config());
    same_run(a, &mut b);
    // A ring shorter than the default horizon (20) is rejected, as `new` rejects it.
    let mut short = Box::new(MaybeUninit::<Rail<N, 9, rail_core::StandardShields, 8>>::uninit());
    assert!(Rail::default_in(&mut short).is_err());
    assert!(Rail::<N, 9, rail_core::StandardShields, 8>::new(RailConfig::default()).is_err());
}

#[test]
fn reconfigure_is_new_with_that_config() {
    let w = whitening();
    let mut cfg = RailConfig::default();
    cfg.authority.tau = 0.2;
    cfg.ema_beta = 0.7;
    cfg.bandit.seed = 99;
    cfg.ood = OodModel::new(mean(), *w, 8.0, 2.0).unwrap();
    let mut by_value: Rail = Rail::new(cfg).unwrap();

    let mut slot = Box::new(MaybeUninit::<Rail>::uninit());
    let rail = Rail::default_in(&mut slot).unwrap();
    for t in 0..30 {
        rail.step(&inputs(t));
        rail.feedback(false);
    }
    rail.reconfigure(|c| {
        c.authority.tau = 0.2;
        c.ema_beta = 0.7;
        c.bandit.seed = 99;
        c.ood.load_with(&mean(), fill, 8.0, 2.0)
    })
    .unwrap();
    assert_eq!(rail.state().tick(), 0, "the state starts afresh");
    assert_eq!(rail.config(), by_value.config());
    same_run(rail, &mut by_value);
}

#[test]
fn failed_reconfigure_restores_the_settings_and_keeps_the_state() {
    let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    for t in 0..40 {
        rail.step(&inputs(t));
        rail.feedback(false);
    }
    let before = rail.config().clone();
    let state = rail.state().clone();
    // Invalid after the edit: weights off the simplex.
    let e = rail
        .reconfigure(|c| {
            c.weights = [0.5, 0.5, 0.5];
            c.ema_beta = 0.9;
            Ok(())
        })
        .unwrap_err();
    assert_eq!(e.field, "weights");
    assert_eq!(rail.config(), &before);
    assert_eq!(format!("{:?}", rail.state()), format!("{state:?}"));
    // The edit itself fails: same.
    let e = rail
        .reconfigure(|c| {
            c.alpha_rate = 0.5;
            Err(ConfigError::custom(
                "site.calibration",
                "calibrated for this site",
                rail_core::ConfigErrorKind::Inconsistent,
            ))
        })
        .unwrap_err();
    assert_eq!(e.field, "site.calibration");
    assert_eq!(rail.config(), &before);
}

#[test]
fn reconfigure_with_sets_the_shields_and_restores_them_on_error() {
    use rail_core::StandardShields;
    let mut rail: Rail = Rail::new(RailConfig::default()).unwrap();
    let before = *rail.shields();
    rail.reconfigure_with(|c, s| {
        s.speed_cap.v_high = 12.0;
        c.ood.set_range_tolerance(0.01)?;
        s.validate()
    })
    .unwrap();
    assert_eq!(rail.shields().speed_cap.v_high, 12.0);
    assert_eq!(rail.config().ood.range_tolerance(), 0.01);
    let mut by_value = Rail::with_shields(rail.config().clone(), *rail.shields()).unwrap();
    same_run(&mut rail, &mut by_value);

    let good = *rail.shields();
    let e = rail
        .reconfigure_with(|_, s: &mut StandardShields| {
            s.steering_guard.wheelbase = -1.0;
            s.validate()
        })
        .unwrap_err();
    assert_eq!(e.field, "shields.steering_guard.wheelbase");
    assert_eq!(*rail.shields(), good, "shields restored");
    assert_ne!(good, before);
    assert!(rail.config().ood.clone().set_range_tolerance(0.9).is_err());
}
