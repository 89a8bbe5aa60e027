//! Attack settings of a run, over rail-sim's [`AttackModel`].

use super::LoopError;
use rail_sim::attack::{AttackConfig, AttackKind, AttackModel, InjectionPoint};

/// Parse an attack name (`none`, `can`, `spoof`, `mask`, `blind`, `freeze`, `combined`).
pub fn parse_attack(name: &str) -> Result<AttackKind, LoopError> {
    name.parse::<AttackKind>().map_err(|e| LoopError::Config {
        field: "attack",
        value: name.to_string(),
        why: leak(e.to_string()),
    })
}

// Error texts are built once per bad config; leaking that one string keeps `LoopError`
// `'static` without an extra variant.
fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

/// The attack model of `kind` (none for [`AttackKind::None`]), its CAN injection placed
/// at the actuator when `at_actuator` (else before the safety layer, the paper's threat
/// model), with `seed` mixed into every episode's burst draws.
pub fn make_attack(kind: AttackKind, at_actuator: bool, seed: u64) -> Result<Option<AttackModel>, LoopError> {
    if kind == AttackKind::None {
        return Ok(None);
    }
    let mut cfg = AttackConfig::of(kind);
    cfg.seed = seed;
    cfg.can.point = if at_actuator { InjectionPoint::AtActuator } else { InjectionPoint::BeforeSafetyLayer };
    let m = AttackModel::new(cfg).map_err(|e| LoopError::Config {
        field: "attack",
        value: kind.name().to_string(),
        why: leak(e.to_string()),
    })?;
    Ok(Some(m))
}
