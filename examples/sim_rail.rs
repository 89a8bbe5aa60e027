//! rail-sim + rail-core + a simulated human, no learning: a sloppy scripted driver
//! (the expert's action with a steering drift and throttle bias) drives held-out test
//! scenes under a CAN-injection attack, with RAIL's safety layer between it and the car
//! and a simulated human who takes over when the car is about to get into trouble.
//!
//! ```text
//! cargo run --release --example sim_rail [SCENES]
//! ```
//!
//! It prints, per scene, how the episode ended, how often the shield acted and with
//! which cue dominating, and how many takeovers the human made.

use rail_core::{Action, Cue, Rail, RailConfig};
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel};
use rail_sim::closed_loop::ClosedLoop;
use rail_sim::human::{HumanConfig, Operator, SimulatedHuman};
use rail_sim::{DrivingEnv, Scenes, SimConfig};
use rail_train::rail_loop::calibrated_rail_config;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenes: u64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let env = DrivingEnv::new(SimConfig::haco())?;
    // The paper's defaults, with the OOD cue fitted on clean scans of the expert driving
    // four training scenes (the test scenes below are never seen).
    let cfg: RailConfig = calibrated_rail_config(&SimConfig::haco(), 4, 0)?;
    let rail: Rail = Rail::new(cfg).map_err(|e| format!("{e:?}"))?;
    let human = Operator::new(SimulatedHuman::new(HumanConfig::default())?);
    let attack = AttackModel::new(AttackConfig::of(AttackKind::CanInjection))?;
    // One controller for every scene: its bandit keeps learning across episodes.
    let mut lp = ClosedLoop::new(env, rail, Some(human), Some(attack));

    println!(
        "{:>6} {:>6} {:>8} {:>7} {:>6} {:>6} {:>6} {:>9}",
        "scene", "steps", "end", "shield", "curv", "ttc", "ood", "takeovers"
    );
    for i in 0..scenes {
        let seed = Scenes::test().seed(i);
        let takeovers = |lp: &ClosedLoop<Rail, SimulatedHuman>| lp.human.as_ref().map_or(0, |h| h.stats().takeovers);
        let before = takeovers(&lp);
        let (mut shield, mut dominant) = (0u32, [0u32; 3]);
        // A sloppy driver: drifts right and presses the throttle a little too hard.
        let sloppy = |env: &DrivingEnv, _: &[f32]| {
            let e = env.expert_action();
            Action::new(e.steer - 0.15, e.accel + 0.2).saturate()
        };
        let last = lp.run_episode(seed, sloppy, |tick| {
            if tick.audit.alpha > 0.0 {
                shield += 1;
                dominant[tick.audit.dominant as usize] += 1;
            }
        });
        let end = if last.info.success {
            "success"
        } else if last.info.crash() {
            "crash"
        } else if last.info.out_of_road {
            "offroad"
        } else {
            "timeout"
        };
        println!(
            "{:>6} {:>6} {:>8} {:>7} {:>6} {:>6} {:>6} {:>9}",
            seed,
            lp.env.steps(),
            end,
            shield,
            dominant[Cue::Curvature as usize],
            dominant[Cue::Ttc as usize],
            dominant[Cue::Ood as usize],
            takeovers(&lp) - before
        );
    }
    let b = lp.layer.state().bandit();
    println!("bandit after {} updates, temperature {:.3}", b.updates(), b.temperature());
    Ok(())
}
