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

use rail_core::{Action, Cue, Rail, RailConfig, StepInput};
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel, InjectionPoint};
use rail_sim::human::{HumanConfig, Operator, SimulatedHuman};
use rail_sim::{DrivingEnv, Env, Scenes, SimConfig, OBS_DIM};
use rail_train::rail_loop::calibrated_rail_config;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenes: u64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(5);
    let mut env = DrivingEnv::new(SimConfig::haco())?;
    // The paper's defaults, with the OOD cue fitted on clean scans of the expert driving
    // four training scenes (the test scenes below are never seen).
    let cfg: RailConfig = calibrated_rail_config(&SimConfig::haco(), 4, 0)?;
    let mut rail: Rail = Rail::new(cfg).map_err(|e| format!("{e:?}"))?;
    let mut human = Operator::new(SimulatedHuman::new(HumanConfig::default())?);
    let mut attack = AttackModel::new(AttackConfig::of(AttackKind::CanInjection))?;
    let mut obs = vec![0.0f32; OBS_DIM];

    println!(
        "{:>6} {:>6} {:>8} {:>7} {:>6} {:>6} {:>6} {:>9}",
        "scene", "steps", "end", "shield", "curv", "ttc", "ood", "takeovers"
    );
    for i in 0..scenes {
        let seed = Scenes::test().seed(i);
        env.reset(seed, &mut obs);
        human.reset();
        attack.reset(seed);
        let before = human.stats().takeovers;
        let (mut shield, mut dominant) = (0u32, [0u32; 3]);
        let end = loop {
            let t = env.steps();
            // A sloppy driver: drifts right and presses the throttle a little too hard.
            let e = env.expert_action();
            let policy = Action::new(e.steer - 0.15, e.accel + 0.2).saturate();
            let a = attack.tamper_action(policy, InjectionPoint::BeforeSafetyLayer, t);
            let cues = env.cue_inputs();
            // The human sees what RAIL would execute and decides; then the controller
            // runs the tick with the human's action, if any (a dry run on a copy first).
            let mut probe = rail.clone();
            let proposal = probe.step(&StepInput { cues, action: a, human: None });
            let d = human.observe(&env, proposal.executed);
            let out = match d.action {
                Some(h) => rail.step(&StepInput { cues, action: a, human: Some(h) }),
                None => {
                    rail = probe;
                    proposal
                }
            };
            if out.audit.alpha > 0.0 {
                shield += 1;
                dominant[out.audit.dominant as usize] += 1;
            }
            let u = attack.tamper_action(out.executed, InjectionPoint::AtActuator, t);
            let step = env.step_action(u, Some(&mut obs));
            attack.apply_sensors(&mut env);
            rail.feedback(d.takeover);
            if step.done() {
                let i = step.info;
                break if i.success {
                    "success"
                } else if i.crash() {
                    "crash"
                } else if i.out_of_road {
                    "offroad"
                } else {
                    "timeout"
                };
            }
        };
        println!(
            "{:>6} {:>6} {:>8} {:>7} {:>6} {:>6} {:>6} {:>9}",
            seed,
            env.steps(),
            end,
            shield,
            dominant[Cue::Curvature as usize],
            dominant[Cue::Ttc as usize],
            dominant[Cue::Ood as usize],
            human.stats().takeovers - before
        );
    }
    let b = rail.state().bandit();
    println!("bandit after {} updates, temperature {:.3}", b.updates(), b.temperature());
    Ok(())
}
