//! One attacked episode in the RAIL tick order, and the attack matrix built from it.
//!
//! [`run_episode`] is the reference loop of the module docs with pluggable parts: the
//! policy, an optional safety layer (RAIL's `Rail::step`, or anything mapping the
//! proposed action to the executed one) and an [`Operator`] (use [`NoHuman`] for none):
//!
//! ```text
//! a = policy(env) -> a' = CAN@BeforeSafetyLayer(a) -> u = safety(env, a') ->
//! u = human(env, u) or u -> u' = CAN@AtActuator(u) -> env.step(u') -> sensors tampered
//! ```
//!
//! [`NoHuman`]: crate::human::NoHuman

use super::metrics::{AttackReport, EpisodeRecord, Event};
use super::{AttackConfig, AttackConfigError, AttackKind, AttackModel, InjectionPoint};
use crate::driving::DrivingEnv;
use crate::env::Env;
use crate::human::{HumanInput, NoHuman, Operator, SimulatedHuman};
use crate::observation::OBS_DIM;
use rail_core::Action;

/// A safety layer between the (possibly attacked) proposal and the human: RAIL's
/// controller ([`rail_core::Rail`] implements it) or any filter.
pub trait SafetyLayer {
    /// The action to execute for the proposal `action` in the state of `env` (whose
    /// sensors and cue inputs carry this tick's tampering).
    fn filter(&mut self, env: &DrivingEnv, action: Action) -> Action;
    /// After the human's decision of the same tick.
    fn feedback(&mut self, _takeover: bool) {}
    /// A new episode starts.
    fn reset(&mut self) {}
}

impl<F: FnMut(&DrivingEnv, Action) -> Action> SafetyLayer for F {
    fn filter(&mut self, env: &DrivingEnv, action: Action) -> Action {
        self(env, action)
    }
}

impl<const K: usize, S: rail_core::ShieldSet, const D: usize> SafetyLayer for rail_core::Rail<72, K, S, D> {
    fn filter(&mut self, env: &DrivingEnv, action: Action) -> Action {
        let input = rail_core::StepInput { cues: env.cue_inputs(), action, human: None };
        self.step(&input).executed
    }
    fn feedback(&mut self, takeover: bool) {
        rail_core::Rail::feedback(self, takeover);
    }
    fn reset(&mut self) {
        rail_core::Rail::reset(self);
    }
}

/// Run one episode of scene `seed` under `attack` (reset here with the same seed) and
/// record it. The operator's counters are read before and after, so they keep running.
pub fn run_episode<H: HumanInput>(
    env: &mut DrivingEnv,
    seed: u64,
    attack: &mut AttackModel,
    policy: &mut dyn FnMut(&DrivingEnv) -> Action,
    mut safety: Option<&mut dyn SafetyLayer>,
    human: &mut Operator<H>,
) -> EpisodeRecord {
    let mut obs = [0.0f32; OBS_DIM];
    Env::reset(env, seed, &mut obs);
    attack.reset(seed);
    human.reset();
    if let Some(layer) = safety.as_mut() {
        layer.reset();
    }
    let before = human.stats();
    attack.apply_sensors(env);
    let mut event = None;
    let success = loop {
        let t = env.steps();
        let a = policy(env);
        let a = attack.tamper_action(a, InjectionPoint::BeforeSafetyLayer, t);
        let u = match safety.as_mut() {
            Some(layer) => layer.filter(env, a),
            None => a,
        };
        let d = human.observe(env, u);
        if let Some(layer) = safety.as_mut() {
            layer.feedback(d.takeover);
        }
        let u = d.action.unwrap_or(u);
        let u = attack.tamper_action(u, InjectionPoint::AtActuator, t);
        let out = env.step_action(u, None);
        attack.apply_sensors(env);
        if event.is_none() {
            event = Event::of(&out.info).map(|e| (t, e));
        }
        if out.done() {
            break out.info.success;
        }
    };
    let after = human.stats();
    EpisodeRecord {
        kind: attack.kind(),
        seed,
        windows: attack.windows().to_vec(),
        event,
        success,
        steps: env.steps(),
        takeovers: after.takeovers - before.takeovers,
        takeover_steps: after.takeover_steps - before.takeover_steps,
        takeover_cost: after.total_cost - before.total_cost,
    }
}

/// Why the attack matrix could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MatrixError {
    /// An attack config is invalid.
    #[error(transparent)]
    Attack(#[from] AttackConfigError),
    /// RAIL's config is invalid.
    #[error("invalid rail-core config for the RAIL driver: {0:?}")]
    Rail(rail_core::ConfigError),
}

/// The drivers of the attack matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Driver {
    /// The privileged expert alone.
    Expert,
    /// The expert, watched by the simulated human.
    ExpertWithHuman,
    /// The expert behind RAIL's safety layer (rail-core defaults, uncalibrated OOD model),
    /// watched by the simulated human: the LiDAR attacks reach the actuators through
    /// RAIL's cues.
    ExpertRailHuman,
}

impl Driver {
    /// The two drivers without RAIL: the expert alone and with the simulated human.
    pub const BASIC: [Driver; 2] = [Driver::Expert, Driver::ExpertWithHuman];
    /// Every driver, in table order.
    pub const ALL: [Driver; 3] = [Driver::Expert, Driver::ExpertWithHuman, Driver::ExpertRailHuman];
    /// Table label.
    pub fn name(self) -> &'static str {
        match self {
            Driver::Expert => "expert",
            Driver::ExpertWithHuman => "expert + human",
            Driver::ExpertRailHuman => "expert + RAIL + human",
        }
    }
}

/// Run `driver` under every attack in `kinds` on every scene in `seeds`; `attack_cfg`
/// gives the config of each kind (e.g. [`AttackConfig::of`]).
pub fn run_matrix(
    env: &mut DrivingEnv,
    driver: Driver,
    human: &SimulatedHuman,
    kinds: &[AttackKind],
    attack_cfg: &dyn Fn(AttackKind) -> AttackConfig,
    seeds: impl Iterator<Item = u64> + Clone,
) -> Result<(AttackReport, Vec<EpisodeRecord>), MatrixError> {
    let mut report = AttackReport::default();
    let mut records = Vec::new();
    let mut expert = |e: &DrivingEnv| e.expert_action();
    for &kind in kinds {
        let mut attack = AttackModel::new(attack_cfg(kind))?;
        for seed in seeds.clone() {
            let r = match driver {
                Driver::Expert => run_episode(env, seed, &mut attack, &mut expert, None, &mut Operator::new(NoHuman)),
                Driver::ExpertWithHuman => {
                    run_episode(env, seed, &mut attack, &mut expert, None, &mut Operator::new(human.clone()))
                }
                Driver::ExpertRailHuman => {
                    let mut rail: rail_core::Rail =
                        rail_core::Rail::new(rail_core::RailConfig::default()).map_err(MatrixError::Rail)?;
                    run_episode(env, seed, &mut attack, &mut expert, Some(&mut rail), &mut Operator::new(human.clone()))
                }
            };
            report.add(&r);
            records.push(r);
        }
    }
    Ok((report, records))
}

/// The attack matrix as a Markdown table: `drivers` under every [`AttackKind`]
/// (default configs) on `seeds`, one row per (driver, attack).
pub fn matrix_markdown(
    env: &mut DrivingEnv,
    drivers: &[Driver],
    human: &SimulatedHuman,
    seeds: impl Iterator<Item = u64> + Clone,
) -> Result<String, MatrixError> {
    use core::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| driver | attack | success | attack success | violation | disengagement | takeovers / ep | takeover ticks |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for &driver in drivers {
        let (report, _) = run_matrix(env, driver, human, &AttackKind::ALL, &AttackConfig::of, seeds.clone())?;
        for (kind, t) in report.iter() {
            let _ = writeln!(
                s,
                "| {} | {} | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.2} | {:.1} % |",
                driver.name(),
                kind,
                100.0 * t.success_rate(),
                100.0 * t.attack_success_rate(),
                100.0 * t.violation_rate(),
                100.0 * t.disengagement_rate(),
                t.takeovers as f64 / t.episodes.max(1) as f64,
                100.0 * t.takeover_rate(),
            );
        }
    }
    Ok(s)
}
