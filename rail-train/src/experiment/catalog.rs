//! The methods of the paper's tables: how each is trained here, at which budget, and the
//! figures the paper reports for it.
//!
//! A method whose learner `rail train` does not have yet is still listed (its row shows
//! as missing, with the issue that brings it), so a table always has the paper's layout.

/// A mean and, where the paper gives one, a standard deviation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figure {
    /// Mean over the paper's seeds.
    pub mean: f64,
    /// Standard deviation over them (`None`: the paper gives none).
    pub std: Option<f64>,
}

const fn f(mean: f64, std: f64) -> Option<Figure> {
    Some(Figure { mean, std: Some(std) })
}

const fn f1(mean: f64) -> Option<Figure> {
    Some(Figure { mean, std: None })
}

/// One row of the paper's Table I (MetaDrive): `None` where it prints "--".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTable1 {
    /// Total training safety violations.
    pub tsv_train: Option<Figure>,
    /// Training data usage (environment steps), as printed ("1M", "30K").
    pub tdu: &'static str,
    /// Test return.
    pub tr: Option<Figure>,
    /// Test safety violations per episode.
    pub tsv: Option<Figure>,
    /// Disturbance rate.
    pub dr: Option<Figure>,
    /// Test success rate.
    pub tsr: Option<Figure>,
}

/// One row of the paper's Table III: `(TSR, DRA, ASR)` under CAN injection and under
/// LiDAR spoofing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTable3 {
    /// CAN injection.
    pub can: [f64; 3],
    /// LiDAR spoofing.
    pub spoof: [f64; 3],
}

/// A method of the paper's comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Method {
    /// Its name on the command line and in run directories (`rail`, `haco`, `sac-rs`).
    pub key: &'static str,
    /// Its name in the tables.
    pub label: &'static str,
    /// The paper's category (Table I's first column).
    pub category: &'static str,
    /// The learner (`rail train --algo`).
    pub algo: &'static str,
    /// Further `rail train` options that make the method (after `--algo`). A method
    /// without RAIL's layer trains with the layer only observing (`layer_acts=false`).
    pub train_args: &'static [&'static str],
    /// Environment steps it trains for here.
    pub steps: u64,
    /// Measured wall seconds per training step with `--threads 1`, two runs at a time
    /// on the 2-core development machine (for `--plan`'s estimate; 0 where it has no
    /// learner yet).
    pub step_seconds: f64,
    /// RAIL's safety layer is part of the method: it stays on at test time. Methods
    /// without it are tested without it (`rail eval --no-layer`).
    pub layer: bool,
    /// The paper's Table I row.
    pub paper: PaperTable1,
    /// The paper's Table III row, for the methods it lists.
    pub paper_attacks: Option<PaperTable3>,
    /// The issue that brings its learner, while `rail train` lacks it.
    pub issue: u32,
}

impl Method {
    /// `rail train` has its learner, and the harness can run it (offline learners wait
    /// for the harness to record their datasets).
    pub fn available(&self) -> bool {
        crate::algo::method(self.algo).is_ok_and(|m| m.kind != crate::algo::LearnerKind::Offline)
    }
}

/// SAC-RS's and SAC-Lag's measured step time at their budget (one update every 4 steps;
/// see [`Method::step_seconds`]).
const SAC_BASELINE_STEP_SECONDS: f64 = 0.0065;

/// PPO-RS's, PPO-Lag's and CPO's measured step time (8 environments, 64x64 networks).
const ON_POLICY_STEP_SECONDS: f64 = 0.0003;

/// HACO's measured step time (see [`Method::step_seconds`]).
// 3,037 s for 30,000 steps (beside another run and, for its last third, a CI build).
const HACO_STEP_SECONDS: f64 = 0.1;

/// Every method of the paper's Table I, in its order.
pub const TABLE1: &[Method] = &[
    Method {
        key: "sac-rs",
        label: "SAC-RS",
        category: "RL",
        algo: "sac-rs",
        train_args: &["--no-human", "--config-set", "layer_acts=false"],
        steps: 200_000,
        step_seconds: SAC_BASELINE_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(2780.0, 970.0),
            tdu: "1M",
            tr: f(384.56, 37.5),
            tsv: f(0.87, 1.47),
            dr: f(0.015, 0.005),
            tsr: f(0.83, 0.32),
        },
        paper_attacks: None,
        issue: 16,
    },
    Method {
        key: "ppo-rs",
        label: "PPO-RS",
        category: "RL",
        algo: "ppo-rs",
        train_args: &["--no-human", "--config-set", "layer_acts=false"],
        steps: 1_000_000,
        step_seconds: ON_POLICY_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(27510.0, 3860.0),
            tdu: "1M",
            tr: f(305.41, 14.23),
            tsv: f(4.12, 1.24),
            dr: f(0.021, 0.014),
            tsr: f(0.67, 0.12),
        },
        paper_attacks: Some(PaperTable3 { can: [0.23, 0.85, 0.62], spoof: [0.49, 0.21, 0.23] }),
        issue: 16,
    },
    Method {
        key: "sac-lag",
        label: "SAC-Lag",
        category: "Safe RL",
        algo: "sac-lag",
        train_args: &["--no-human", "--config-set", "layer_acts=false"],
        steps: 200_000,
        step_seconds: SAC_BASELINE_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(1980.0, 750.0),
            tdu: "1M",
            tr: f(352.46, 108.78),
            tsv: f(0.78, 0.58),
            dr: f(0.019, 0.007),
            tsr: f(0.71, 0.79),
        },
        paper_attacks: None,
        issue: 16,
    },
    Method {
        key: "ppo-lag",
        label: "PPO-Lag",
        category: "Safe RL",
        algo: "ppo-lag",
        train_args: &["--no-human", "--config-set", "layer_acts=false"],
        steps: 1_000_000,
        step_seconds: ON_POLICY_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(15460.0, 5130.0),
            tdu: "1M",
            tr: f(298.98, 50.99),
            tsv: f(3.28, 0.38),
            dr: f(0.025, 0.016),
            tsr: f(0.52, 0.27),
        },
        paper_attacks: None,
        issue: 16,
    },
    Method {
        key: "cpo",
        label: "CPO",
        category: "Safe RL",
        algo: "cpo",
        train_args: &["--no-human", "--config-set", "layer_acts=false"],
        steps: 1_000_000,
        step_seconds: ON_POLICY_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(4360.0, 2220.0),
            tdu: "1M",
            tr: f(194.06, 108.86),
            tsv: f(1.71, 1.02),
            dr: None,
            tsr: f(0.21, 0.29),
        },
        paper_attacks: None,
        issue: 16,
    },
    Method {
        key: "cql",
        label: "CQL",
        category: "Offline RL",
        algo: "cql",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 49_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: None,
            tdu: "49K",
            tr: f(116.45, 34.94),
            tsv: f(3.68, 7.61),
            dr: f(0.007, 0.006),
            tsr: f(0.13, 0.09),
        },
        paper_attacks: None,
        issue: 17,
    },
    Method {
        key: "bc",
        label: "BC",
        category: "IL",
        algo: "bc",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 49_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: None,
            tdu: "49K",
            tr: f(36.13, 10.06),
            tsv: f(1.05, 0.54),
            dr: f(0.012, 0.017),
            tsr: f(0.01, 0.02),
        },
        paper_attacks: None,
        issue: 17,
    },
    Method {
        key: "gail",
        label: "GAIL",
        category: "IL",
        algo: "gail",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 49_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(3680.0, 3170.0),
            tdu: "49K",
            tr: f(108.36, 16.08),
            tsv: f(4.18, 1.25),
            dr: f(0.001, 0.0009),
            tsr: f(0.03, 0.01),
        },
        paper_attacks: None,
        issue: 17,
    },
    Method {
        key: "hg-dagger",
        label: "HG-DAgger",
        category: "Conventional HITL",
        algo: "hg-dagger",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 50_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f1(35.58),
            tdu: "50K",
            tr: f1(106.21),
            tsv: f1(2.63),
            dr: f1(0.108),
            tsr: f1(0.04),
        },
        paper_attacks: None,
        issue: 17,
    },
    Method {
        key: "iwr",
        label: "IWR",
        category: "Conventional HITL",
        algo: "iwr",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 50_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f1(69.74),
            tdu: "50K",
            tr: f1(298.87),
            tsv: f1(3.61),
            dr: f1(0.122),
            tsr: f1(0.61),
        },
        paper_attacks: None,
        issue: 17,
    },
    Method {
        key: "haco",
        label: "HACO",
        category: "Human-AI Copilot",
        algo: "haco",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 30_000,
        step_seconds: HACO_STEP_SECONDS,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(30.05, 10.89),
            tdu: "30K",
            tr: f(350.01, 9.72),
            tsv: f(0.78, 0.85),
            dr: f(0.038, 0.0083),
            tsr: f(0.83, 0.07),
        },
        paper_attacks: Some(PaperTable3 { can: [0.58, 0.90, 0.75], spoof: [0.74, 0.24, 0.29] }),
        issue: 15,
    },
    Method {
        key: "haim-drl",
        label: "HAIM-DRL",
        category: "Human as AI Mentor",
        algo: "haim-drl",
        train_args: &["--config-set", "layer_acts=false"],
        steps: 30_000,
        step_seconds: 0.0,
        layer: false,
        paper: PaperTable1 {
            tsv_train: f(29.84, 10.25),
            tdu: "30K",
            tr: f(354.34, 11.08),
            tsv: f(0.76, 0.28),
            dr: f(0.0023, 0.00072),
            tsr: f(0.85, 0.03),
        },
        paper_attacks: Some(PaperTable3 { can: [0.62, 0.74, 0.65], spoof: [0.77, 0.17, 0.20] }),
        issue: 17,
    },
    Method {
        key: "rail",
        label: "RAIL (Ours)",
        category: "Risk-Aware HITL",
        algo: "sac",
        train_args: &["--preset", "rail"],
        steps: 30_000,
        // 1,078 s for 30,000 steps.
        step_seconds: 0.036,
        layer: true,
        paper: PaperTable1 {
            tsv_train: f(29.07, 11.36),
            tdu: "30K",
            tr: f(360.65, 23.06),
            tsv: f(0.75, 0.03),
            dr: f(0.0027, 0.00052),
            tsr: f(0.85, 0.07),
        },
        paper_attacks: Some(PaperTable3 { can: [0.68, 0.37, 0.34], spoof: [0.80, 0.03, 0.11] }),
        issue: 15,
    },
];

/// A variant of RAIL for the paper's Table IV (ablations): RAIL's `rail train` with
/// `args` added.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variant {
    /// Its name in run directories (`rail-<key>-seed<k>`); empty for the full method,
    /// whose runs are Table I's.
    pub key: &'static str,
    /// Its name in the table.
    pub label: &'static str,
    /// The `rail train` options that make it.
    pub args: &'static [&'static str],
    /// The paper's row: SR, SV, DR, AIRS, AS (km/h).
    pub paper: [f64; 5],
}

/// The bandit replaced by a fixed rule: each arm the shield its cue prior names at the
/// middle gain (so the dominant cue's shield is chosen, at one gain), almost greedy, and
/// nothing learnt.
const FIXED_SHIELD: &str = "layer.bandit={arms=[{shield=\"steering_guard\",gain=0.65},\
{shield=\"steering_guard\",gain=0.65},{shield=\"steering_guard\",gain=0.65},{shield=\"brake_bias\",gain=0.65},\
{shield=\"brake_bias\",gain=0.65},{shield=\"brake_bias\",gain=0.65},{shield=\"speed_cap\",gain=0.65},\
{shield=\"speed_cap\",gain=0.65},{shield=\"speed_cap\",gain=0.65}],learning_rate=0.0,temperature=0.01,\
temperature_min=0.01}";

/// The rows of the paper's Table IV, in its order (the full method last). A cue is
/// removed by giving it weight 0 and the others their paper weights renormalised.
pub const ABLATIONS: &[Variant] = &[
    Variant {
        key: "no-curvature",
        label: "w/o curvature cue",
        args: &["--config-set", "layer.weights={curvature=0.0,ttc=0.5714286,ood=0.4285714}"],
        paper: [0.78, 0.80, 0.0140, 0.17, 22.7],
    },
    Variant {
        key: "no-ttc",
        label: "w/o TTC cue",
        args: &["--config-set", "layer.weights={curvature=0.5,ttc=0.0,ood=0.5}"],
        paper: [0.67, 1.02, 0.0220, 0.12, 22.5],
    },
    Variant {
        key: "no-ood",
        label: "w/o OOD cue",
        args: &["--config-set", "layer.weights={curvature=0.4285714,ttc=0.5714286,ood=0.0}"],
        paper: [0.83, 0.77, 0.0049, 0.15, 23.3],
    },
    Variant {
        key: "fixed-shield",
        label: "w/o bandit (fixed)",
        args: &["--config-set", FIXED_SHIELD],
        paper: [0.79, 1.10, 0.0180, 0.16, 19.7],
    },
    Variant {
        key: "uniform-weights",
        label: "w/o weights (uniform)",
        args: &["--config-set", "layer.weights={curvature=0.3333334,ttc=0.3333333,ood=0.3333333}"],
        paper: [0.81, 0.79, 0.0056, 0.16, 20.4],
    },
    Variant {
        key: "no-shield-penalty",
        label: "w/o shield penalty",
        args: &["--w-shield", "0"],
        paper: [0.74, 0.72, 0.0044, 0.12, 16.6],
    },
    Variant { key: "", label: "RAIL (full)", args: &[], paper: [0.85, 0.75, 0.0027, 0.15, 22.8] },
];

/// The methods of the paper's Table III (robustness), in its order.
pub fn table3() -> impl Iterator<Item = &'static Method> {
    TABLE1.iter().filter(|m| m.paper_attacks.is_some())
}

/// The methods of the paper's Figure 3 (training curves), in its order.
pub const CURVES: &[&str] = &["rail", "haim-drl", "haco"];

/// The method named `key`.
pub fn method(key: &str) -> Option<&'static Method> {
    TABLE1.iter().find(|m| m.key == key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_catalogue_has_the_papers_rows_and_knows_which_learners_exist() {
        assert_eq!(TABLE1.len(), 13);
        let keys: Vec<_> = TABLE1.iter().map(|m| m.key).collect();
        let mut unique = keys.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), keys.len(), "one row per key");
        assert_eq!(table3().map(|m| m.key).collect::<Vec<_>>(), ["ppo-rs", "haco", "haim-drl", "rail"]);
        assert!(method("rail").unwrap().available() && method("haco").unwrap().available());
        assert!(method("cpo").unwrap().available() && method("sac-lag").unwrap().available());
        assert!(!method("cql").unwrap().available(), "no CQL trainer yet");
        assert!(
            TABLE1.iter().all(|m| (m.step_seconds > 0.0) == m.available()),
            "a measured step time for each learner"
        );
        assert!(CURVES.iter().all(|k| method(k).is_some()));
        // Only RAIL keeps its layer at test time, and only RAIL's acts in training.
        assert_eq!(TABLE1.iter().filter(|m| m.layer).map(|m| m.key).collect::<Vec<_>>(), ["rail"]);
        for m in TABLE1.iter().filter(|m| !m.layer) {
            assert!(m.train_args.windows(2).any(|w| w == ["--config-set", "layer_acts=false"]), "{}", m.key);
        }
    }

    #[test]
    fn every_ablation_is_a_valid_run_config() {
        use crate::cli::{Cli, Command};
        use clap::Parser;
        assert_eq!(ABLATIONS.len(), 7);
        assert_eq!(ABLATIONS.last().unwrap().key, "", "the full method shares Table I's runs");
        for v in ABLATIONS {
            let argv = ["rail", "train", "--preset", "rail"].into_iter().chain(v.args.iter().copied());
            let Command::Train(t) = Cli::try_parse_from(argv).unwrap().command else { unreachable!() };
            let cfg = t.apply(t.base().unwrap()).unwrap_or_else(|e| panic!("{}: {e}", v.label));
            let w = cfg.layer.weights;
            match v.key {
                "no-curvature" => assert_eq!(w[0], 0.0),
                "no-ttc" => assert_eq!(w[1], 0.0),
                "no-ood" => assert_eq!(w[2], 0.0),
                "uniform-weights" => assert!(w.iter().all(|x| (x - 1.0 / 3.0).abs() < 1e-6)),
                "fixed-shield" => {
                    assert_eq!(cfg.layer.bandit.learning_rate, 0.0);
                    assert!(cfg.layer.bandit.arms.iter().all(|a| a.gain == 0.65));
                    assert_eq!(cfg.layer.bandit.theta0, rail_core::BanditConfig::standard().theta0);
                }
                "no-shield-penalty" => assert_eq!(cfg.reward.shield_use, 0.0),
                _ => assert_eq!(cfg, crate::rail_loop::LoopConfig::rail()),
            }
        }
    }
}
