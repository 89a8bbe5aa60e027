//! Evaluation of a trained RAIL agent on held-out test scenes, nominal and under attack.
//!
//! Every setting starts from the same trained controller (a copy of its state at the end
//! of training, bandit included; it goes on learning over the setting's episodes, each
//! begun with [`rail_core::Rail::begin_episode`]) and runs the *deterministic* actor (`tanh(mean)`) with
//! RAIL's safety layer on, on the first `scenes` scenes of rail-sim's test split (seeds
//! from 1000, never seen in training; [`EvalConfig::split`] picks the validation split
//! instead, for checkpoint selection). With [`EvalConfig::human`] the simulated human
//! supervises as in training: that is what DRA measures, and TSR/TR then describe the
//! supervised system (the takeover rate in each block says how much the human drove).
//! With [`EvalConfig::agent_alone`] the nominal setting is run once more with no human,
//! as `agent-alone`, and with [`EvalConfig::policy_alone`] once more with neither the
//! human nor RAIL's safety layer, as `policy-alone`: the trained policy by itself, what
//! the learning result is judged on. Settings are independent, so they run in parallel (one thread each,
//! up to the rayon pool's size).

use crate::metrics::{EpisodeAccumulator, EvalReport, MetricsConfig, SettingReport, TickRecord, TrainingCounters};
use crate::nn::gemm::Par;
use crate::nn::{Mlp, Tape};
use crate::policy::ObsNorm;
use crate::rail_loop::{build_loop, build_world, parse_attack, LoopConfig, LoopError};
use rail_core::{Action, Rail};
use rail_sim::attack::AttackKind;
use rail_sim::closed_loop::{ClosedLoop, SafetyLayer};
use rail_sim::human::SimulatedHuman;
use rail_sim::Scenes;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvalConfig {
    /// Test scenes per setting (the first ones of the test split).
    pub scenes: u64,
    /// Settings: `none` (reported as `nominal`) and attack names.
    pub attacks: Vec<String>,
    /// The simulated human supervises evaluation.
    pub human: bool,
    /// Also run the nominal setting with no human at all, reported as `agent-alone`:
    /// what the trained policy and the safety layer do by themselves.
    pub agent_alone: bool,
    /// Also run the nominal setting with no human and no safety layer, reported as
    /// `policy-alone`.
    pub policy_alone: bool,
    /// RAIL's safety layer sits between the policy and the vehicle in the nominal and
    /// attack settings (`false`: a method without it, e.g. HACO under attack, with the
    /// human still supervising; `agent-alone` is then `policy-alone` and not run).
    pub layer: bool,
    /// Mixed into the attacks' burst draws.
    pub seed: u64,
    /// The scene split the episodes are drawn from: the test split, or the validation
    /// split for checkpoint selection.
    pub split: EvalSplit,
    /// Metric settings.
    pub metrics: MetricsConfig,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            scenes: 20,
            attacks: vec!["none".into(), "can".into(), "spoof".into()],
            human: true,
            agent_alone: true,
            policy_alone: true,
            layer: true,
            seed: 1000,
            split: EvalSplit::Test,
            metrics: MetricsConfig::default(),
        }
    }
}

/// Which of rail-sim's scene splits an evaluation runs on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalSplit {
    /// [`Scenes::test`]: what results are reported on.
    #[default]
    Test,
    /// [`Scenes::validation`]: what a checkpoint is chosen on, never reported as a result.
    Validation,
}

impl EvalSplit {
    /// The split's scenes.
    pub fn scenes(self) -> Scenes {
        match self {
            Self::Test => Scenes::test(),
            Self::Validation => Scenes::validation(),
        }
    }
}

impl EvalConfig {
    /// Every attack rail-sim knows, after the nominal setting.
    pub fn all_attacks() -> Vec<String> {
        AttackKind::ALL.iter().map(|k| k.name().to_string()).collect()
    }
}

/// The name a setting is reported under.
pub fn setting_name(kind: AttackKind) -> &'static str {
    match kind {
        AttackKind::None => "nominal",
        k => k.name(),
    }
}

/// The deterministic actor of a checkpoint: the mean of its policy network, squashed by
/// `tanh` (SAC's) or clipped to `[-1, 1]` (PPO's unsquashed Gaussian), after the frozen
/// running standardisation of an on-policy run when it had one.
#[derive(Clone, Debug)]
pub struct GreedyActor {
    net: Mlp,
    squash: bool,
    input: Option<(ObsNorm, f32)>,
    tape: Tape,
    buf: Vec<f32>,
}

impl GreedyActor {
    /// SAC's: `tanh(mean)` of the actor network (`[mean | log_std]` outputs, 2 actions).
    pub fn new(net: Mlp) -> Self {
        Self { net, squash: true, input: None, tape: Tape::default(), buf: Vec::new() }
    }

    /// PPO's: the mean of the network clipped to `[-1, 1]`, on observations standardised
    /// by `input`'s map and clipped to its `±clip` first (SB3's `VecNormalize`).
    pub fn clipped(net: Mlp, input: Option<(ObsNorm, f32)>) -> Self {
        Self { net, squash: false, input, tape: Tape::default(), buf: Vec::new() }
    }

    /// The action for `obs`.
    pub fn act(&mut self, obs: &[f32]) -> Action {
        let o = match &self.input {
            Some((n, clip)) => {
                n.apply(obs, &mut self.buf);
                self.buf.iter_mut().for_each(|x| *x = x.clamp(-*clip, *clip));
                &self.buf[..]
            }
            None => obs,
        };
        let out = self.net.forward(o, 1, &mut self.tape, Par::Seq);
        if self.squash {
            Action::new(out[0].tanh(), out[1].tanh())
        } else {
            Action::new(out[0].clamp(-1.0, 1.0), out[1].clamp(-1.0, 1.0))
        }
    }
}

/// Evaluate `actor` with the trained controller `rail` under every setting of `ecfg`;
/// `on_episode` is called after each episode (for progress bars).
pub fn evaluate(
    cfg: &LoopConfig,
    actor: &GreedyActor,
    rail: &Rail,
    ecfg: &EvalConfig,
    training: TrainingCounters,
    on_episode: &(dyn Fn() + Sync),
) -> Result<EvalReport, LoopError> {
    ecfg.metrics.validate()?;
    let kinds: Vec<AttackKind> = ecfg.attacks.iter().map(|a| parse_attack(a)).collect::<Result<_, _>>()?;
    // (attack, human, RAIL's layer, name)
    let mut runs: Vec<(AttackKind, bool, bool, &str)> =
        kinds.iter().map(|&k| (k, ecfg.human, ecfg.layer, setting_name(k))).collect();
    if ecfg.agent_alone && ecfg.human && ecfg.layer {
        runs.push((AttackKind::None, false, true, "agent-alone"));
    }
    if ecfg.policy_alone {
        runs.push((AttackKind::None, false, false, "policy-alone"));
    }
    let settings: Vec<Result<SettingReport, LoopError>> = runs
        .par_iter()
        .map(|&(kind, human, layer, name)| {
            let pi = actor.clone();
            let eps = if layer {
                let mut world = build_world(cfg, rail.clone(), human, kind, ecfg.seed)?;
                // The layer acts here whatever it did in training (`layer` decides).
                world.lp.layer.acts = true;
                run_setting(&mut world.lp, pi, cfg, ecfg, |a| a.irs, on_episode)
            } else {
                let mut lp = build_loop(cfg, rail_sim::closed_loop::NoLayer, human, kind, ecfg.seed)?;
                run_setting(&mut lp, pi, cfg, ecfg, |_| 0.0, on_episode)
            };
            Ok(SettingReport::from_episodes(name, &eps))
        })
        .collect();
    let settings = settings.into_iter().collect::<Result<Vec<_>, _>>()?;
    Ok(EvalReport::new(ecfg.metrics.clone(), training, settings))
}

/// The episodes of one setting: the deterministic actor `pi` in `lp` on the first
/// `ecfg.scenes` test scenes; `irs` reads the IRS from the layer's record.
fn run_setting<L: SafetyLayer>(
    lp: &mut ClosedLoop<L, SimulatedHuman>,
    mut pi: GreedyActor,
    cfg: &LoopConfig,
    ecfg: &EvalConfig,
    irs: impl Fn(&L::Audit) -> f32,
    on_episode: &(dyn Fn() + Sync),
) -> Vec<crate::metrics::EpisodeStats> {
    let (mut obs, mut next) = (vec![0.0f32; cfg.sim.obs_dim()], vec![0.0f32; cfg.sim.obs_dim()]);
    let mut eps = Vec::with_capacity(ecfg.scenes as usize);
    for i in 0..ecfg.scenes {
        let seed = ecfg.split.scenes().seed(i);
        lp.begin_episode(seed, &mut obs);
        let mut acc = EpisodeAccumulator::new(&ecfg.metrics, seed);
        loop {
            let a = pi.act(&obs);
            let tick = lp.tick(a, Some(&mut next));
            acc.push(&TickRecord::of(&tick, irs(&tick.audit)));
            core::mem::swap(&mut obs, &mut next);
            if tick.outcome.done() {
                break;
            }
        }
        eps.push(acc.finish());
        on_episode();
    }
    eps
}
