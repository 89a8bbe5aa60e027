//! Invariants of the attack schedule, the CAN injection and the takeover cost, over all
//! inputs (proptest).

use proptest::prelude::*;
use rail_core::{Action, Channel};
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel, BurstSchedule, InjectionPoint, Sector};
use rail_sim::human::takeover_cost;

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -3.0f32..3.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
    ]
}

proptest! {
    #[test]
    fn windows_are_disjoint_periodic_and_inside_the_horizon(
        seed in any::<u64>(), duration in 1u32..100, extra in 0u32..400, horizon in 1u32..3000, random in any::<bool>()
    ) {
        let mut c = AttackConfig::of(AttackKind::CanInjection);
        c.schedule = BurstSchedule { period: duration + extra, duration, horizon, random_start: random };
        let mut m = AttackModel::new(c).unwrap();
        m.reset(seed);
        let w = m.windows();
        prop_assert!(!w.is_empty() || (random && extra >= horizon) || duration + extra == 0);
        for (i, b) in w.iter().enumerate() {
            prop_assert!(b.start < b.end && b.end <= horizon);
            prop_assert_eq!(b.end, (b.start + duration).min(horizon));
            if i > 0 {
                prop_assert_eq!(b.start - w[i - 1].start, duration + extra);
            }
        }
        if let Some(f) = w.first() {
            prop_assert!(f.start <= extra);
        }
    }

    #[test]
    fn can_injection_touches_one_channel_and_stays_in_range(
        seed in any::<u64>(), t in 0u32..1000, steer in any_f32(), accel in any_f32(), at_actuator in any::<bool>()
    ) {
        let mut c = AttackConfig::of(AttackKind::CanInjection);
        c.can.point = if at_actuator { InjectionPoint::AtActuator } else { InjectionPoint::BeforeSafetyLayer };
        let mut m = AttackModel::new(c).unwrap();
        m.reset(seed);
        let a = Action::new(steer, accel);
        for point in [InjectionPoint::BeforeSafetyLayer, InjectionPoint::AtActuator] {
            let u = m.tamper_action(a, point, t);
            match m.can_bias(point, t) {
                Some(b) => {
                    prop_assert!(point == c.can.point && m.is_active(t));
                    let other = if b.channel == Channel::Steer { Channel::Accel } else { Channel::Steer };
                    prop_assert_eq!(u.get(other).to_bits(), a.get(other).to_bits());
                    let v = u.get(b.channel);
                    prop_assert!(v.is_finite() && (-1.0..=1.0).contains(&v));
                }
                None => {
                    prop_assert_eq!(u.steer.to_bits(), a.steer.to_bits());
                    prop_assert_eq!(u.accel.to_bits(), a.accel.to_bits());
                }
            }
        }
    }

    #[test]
    fn takeover_cost_is_bounded_and_symmetric(a in any_f32(), b in any_f32(), c in any_f32(), d in any_f32()) {
        let (x, y) = (Action::new(a, b), Action::new(c, d));
        let k = takeover_cost(x, y);
        prop_assert!((0.0..=2.0).contains(&k), "cost {}", k);
        prop_assert_eq!(k, takeover_cost(y, x));
    }

    #[test]
    fn sectors_hold_exactly_their_width(center in 0usize..72, width in 1usize..=72) {
        let s = Sector { center, width };
        let beams: Vec<usize> = s.beams().collect();
        prop_assert_eq!(beams.len(), width);
        prop_assert_eq!((0..72).filter(|k| s.contains(*k)).count(), width);
        prop_assert!(beams.iter().all(|k| s.contains(*k)));
        prop_assert!(s.contains(center));
    }
}
