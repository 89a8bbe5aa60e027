//! The attack matrix: drivers under every attack model, one [`EpisodeRecord`] per
//! episode, each episode run by the [`ClosedLoop`].

use super::metrics::{AttackReport, EpisodeRecord, Event};
use super::{AttackConfig, AttackConfigError, AttackKind, AttackModel};
use crate::closed_loop::{ClosedLoop, NoLayer, SafetyLayer};
use crate::driving::DrivingEnv;
use crate::human::{HumanInput, Operator, SimulatedHuman};
use rail_core::Action;

/// Run episode `seed` of `lp` (its attack is reset with the same seed) with `policy`
/// and record it for the attack metrics. The operator's counters are read before and
/// after, so they keep running.
pub fn run_episode<L: SafetyLayer, H: HumanInput>(
    lp: &mut ClosedLoop<L, H>,
    seed: u64,
    policy: &mut dyn FnMut(&DrivingEnv) -> Action,
) -> EpisodeRecord {
    let stats = |lp: &ClosedLoop<L, H>| lp.human.as_ref().map(Operator::stats).unwrap_or_default();
    let before = stats(lp);
    let mut event = None;
    let end = lp.run_episode(
        seed,
        |env, _| policy(env),
        |tick| {
            if event.is_none() {
                event = Event::of(&tick.outcome.info).map(|e| (tick.t, e));
            }
        },
    );
    let after = stats(lp);
    let attack = lp.attack.as_ref();
    EpisodeRecord {
        kind: attack.map_or(AttackKind::None, AttackModel::kind),
        seed,
        windows: attack.map(|a| a.windows().to_vec()).unwrap_or_default(),
        event,
        arrived: end.info.success,
        steps: lp.env.steps(),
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
        let attack = Some(AttackModel::new(attack_cfg(kind))?);
        let human = Some(Operator::new(human.clone()));
        let mut rows = |r: EpisodeRecord| {
            report.add(&r);
            records.push(r);
        };
        // Each setting runs on a copy of `env`, handed back afterwards.
        match driver {
            Driver::Expert => {
                let mut lp = ClosedLoop::<NoLayer, SimulatedHuman>::new(env.clone(), NoLayer, None, attack);
                seeds.clone().for_each(|seed| rows(run_episode(&mut lp, seed, &mut expert)));
                *env = lp.env;
            }
            Driver::ExpertWithHuman => {
                let mut lp = ClosedLoop::new(env.clone(), NoLayer, human, attack);
                seeds.clone().for_each(|seed| rows(run_episode(&mut lp, seed, &mut expert)));
                *env = lp.env;
            }
            Driver::ExpertRailHuman => {
                // One controller per row, its bandit learning over the row's episodes.
                let rail: rail_core::Rail =
                    rail_core::Rail::new(rail_core::RailConfig::default()).map_err(MatrixError::Rail)?;
                let mut lp = ClosedLoop::new(env.clone(), rail, human, attack);
                seeds.clone().for_each(|seed| rows(run_episode(&mut lp, seed, &mut expert)));
                *env = lp.env;
            }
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
        "| driver | attack | arrival | safe success | attack success | violation | disengagement | takeovers / ep | takeover ticks |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for &driver in drivers {
        let (report, _) = run_matrix(env, driver, human, &AttackKind::ALL, &AttackConfig::of, seeds.clone())?;
        for (kind, t) in report.iter() {
            let _ = writeln!(
                s,
                "| {} | {} | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.0} % | {:.2} | {:.1} % |",
                driver.name(),
                kind,
                100.0 * t.arrival_rate(),
                100.0 * t.safe_success_rate(),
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
