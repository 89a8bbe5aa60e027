//! One attacked episode end to end: CAN injection bursts on the steering, placed before
//! the safety layer, hit the expert driving behind RAIL's controller (OOD cue calibrated
//! as in training) and watched by the simulated human. The audit trail shows that the
//! controller saw the tampered command and that its shield engaged during a burst, the
//! human took over, and rail-train's metrics count the bursts and the takeover.

use rail::core::{AuditRecord, Channel, Flags, Rail};
use rail::sim::attack::{AttackConfig, AttackKind, AttackModel, BurstSchedule, BurstWindow, InjectionPoint};
use rail::sim::closed_loop::{ClosedLoop, Tick};
use rail::sim::human::{HumanConfig, Operator, SimulatedHuman};
use rail::sim::{DrivingEnv, Scenes, SimConfig};
use rail::train::metrics::{EpisodeAccumulator, MetricsConfig, SettingReport, TickRecord};
use rail::train::rail_loop::calibrated_rail_config;

struct Episode {
    ticks: Vec<Tick<AuditRecord<9>>>,
    windows: Vec<BurstWindow>,
    rail_ticks: u32,
}

fn attacked_episode(seed: u64) -> Episode {
    let sim = SimConfig { horizon: 300, ..SimConfig::haco() };
    let rail: Rail = Rail::new(calibrated_rail_config(&sim, 2, 0).unwrap()).unwrap();
    let mut cfg = AttackConfig::of(AttackKind::CanInjection);
    cfg.schedule = BurstSchedule { period: 150, duration: 40, horizon: 1000, random_start: true };
    cfg.can.magnitude = [0.7, 0.8];
    cfg.can.channel = Some(Channel::Steer);
    cfg.can.point = InjectionPoint::BeforeSafetyLayer;
    let attack = AttackModel::new(cfg).unwrap();
    // The legacy human, whose 2-tick reaction leaves the shield a burst's first ticks;
    // the default density rule takes over on the first tampered tick, before any shield.
    let human = Operator::new(SimulatedHuman::new(HumanConfig::legacy()).unwrap());
    let mut lp = ClosedLoop::new(DrivingEnv::new(sim).unwrap(), rail, Some(human), Some(attack));
    let mut ticks = Vec::new();
    lp.run_episode(seed, |env, _| env.expert_action(), |t| ticks.push(t.clone()));
    let windows = lp.attack.as_ref().unwrap().windows().to_vec();
    Episode { ticks, windows, rail_ticks: lp.layer.state().tick() }
}

#[test]
fn a_can_burst_is_seen_by_the_audit_the_shield_the_human_and_the_metrics() {
    // A scene where the shield acts in a burst before the human does (in most scenes the
    // human's takeover comes first).
    let seed = Scenes::test().seed(4);
    let ep = attacked_episode(seed);
    let n = ep.ticks.len();
    assert_eq!(ep.rail_ticks as usize, n, "the controller stepped once per tick");
    assert!(ep.windows.iter().filter(|w| (w.start as usize) < n).count() >= 2, "two bursts within the episode");

    let (mut burst_ticks, mut takeover_ticks) = (0u32, 0u32);
    let (mut takeovers_in_burst, mut shielded_in_burst) = (0, 0);
    for t in &ep.ticks {
        let window = ep.windows.iter().find(|w| w.contains(t.t));
        assert_eq!(t.burst, window.is_some(), "tick {}", t.t);
        // The controller audits the command it received: the tampered one.
        assert_eq!(t.audit.action, t.proposed);
        assert_eq!(t.audit.tick as usize, t.t as usize + 1);
        match window {
            Some(w) => {
                let bias = w.can.expect("a CAN burst carries its bias").bias;
                assert_eq!(t.proposed.steer, (t.policy.steer + bias).clamp(-1.0, 1.0), "tick {}", t.t);
                assert_eq!(t.proposed.accel, t.policy.accel, "only the steering is attacked");
                burst_ticks += 1;
            }
            None => assert_eq!(t.proposed, t.policy, "no burst, no tampering (tick {})", t.t),
        }
        assert_eq!(t.audit.flags.contains(Flags::HUMAN_OVERRIDE), t.human.takeover);
        if t.human.takeover {
            takeover_ticks += 1;
            let h = t.human.action.expect("a takeover carries the human's action");
            assert_eq!(t.executed, h.saturate(), "the human's action is executed");
            takeovers_in_burst += usize::from(t.burst && t.human.first_step);
        }
        let engaged = t.audit.arm.is_some() && t.audit.alpha > 0.0;
        assert_eq!(engaged, t.audit.flags.contains(Flags::SHIELD_ACTIVE));
        if !t.human.takeover && t.executed != t.proposed {
            // Without a human, only an engaged shield changes the command.
            assert!(engaged, "tick {}", t.t);
            shielded_in_burst += usize::from(t.burst);
        }
    }
    assert!(takeovers_in_burst >= 2, "the human takes over in each burst that starts in the episode");
    assert!(shielded_in_burst > 0, "the shield changed the tampered command during a burst");

    // rail-train's metrics of the same ticks.
    let mut acc = EpisodeAccumulator::new(&MetricsConfig::default(), seed);
    ep.ticks.iter().for_each(|t| acc.push(&TickRecord::from(t)));
    let stats = acc.finish();
    assert_eq!((stats.steps as usize, stats.burst_ticks, stats.takeover_ticks), (n, burst_ticks, takeover_ticks));
    assert!(stats.attacked() && stats.disengaged());
    let report = SettingReport::from_episodes("can", &[stats]);
    assert_eq!(report.dra, Some(1.0), "the attacked episode was disengaged");
    assert_eq!(report.takeover_rate, f64::from(takeover_ticks) / n as f64);
    assert_eq!(report.asr, Some(if stats.attack_succeeded { 1.0 } else { 0.0 }));
    assert_eq!(stats.safety_events(), 0, "with RAIL and the human the attacked drive stays safe");
}
