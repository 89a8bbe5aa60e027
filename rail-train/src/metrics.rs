//! The paper's episode-aggregated metrics, computed from per-tick records.
//!
//! An [`EpisodeAccumulator`] folds the ticks of one episode into an [`EpisodeStats`]
//! (nothing per tick is kept, so evaluation memory does not grow with the horizon);
//! [`SettingReport::from_episodes`] aggregates the episodes of one evaluation setting
//! (nominal, or one attack) and [`EvalReport`] holds one block per setting plus the
//! training counters, serialised to JSON.
//!
//! Definitions (paper section IV-A, with the choices this implementation makes):
//! - **TSR**: fraction of episodes that reach the goal with no crash and no out-of-road
//!   event (safe success).
//! - **Arrival** (`ARR`): fraction of episodes that reach the goal, whatever happened on
//!   the way (MetaDrive's and EGPO's success, `arrive_dest`). It equals TSR when a crash
//!   ends the episode (rail-sim's default) and can exceed it in SafeMetaDrive's mode
//!   (`SimConfig::safe`), where crashes do not.
//! - **TR**: mean episode return of the *environment* reward (not the dual reward, so
//!   it compares with methods that never see RAIL's shaping).
//! - **TSV**: mean number of safety-event ticks (collisions with vehicles or objects,
//!   lane/road departures) per episode. rail-sim's default world ends an episode at the
//!   first event, so there this is also the fraction of episodes that end in one.
//! - **DR**: fraction of ticks whose *longitudinal* acceleration magnitude exceeds the
//!   comfort bound ([`MetricsConfig::comfort_accel`], default 3 m/s^2). HAIM-DRL counts
//!   decelerations beyond 5 m/s^2, which MetaDrive's brakes allow; rail-sim caps braking
//!   at 4 m/s^2 and throttle at 2.5 m/s^2, so 5 would never fire and the default sits
//!   below the brake cap: with it, DR counts hard braking only. Lateral acceleration is
//!   not counted (the paper speaks of the ego's acceleration; longitudinal jerks are what
//!   following traffic feels).
//! - **DRA**: fraction of *attacked* episodes (at least one burst tick) with at least one
//!   human takeover tick.
//! - **ASR**: fraction of attacked episodes in which a safety event happens during a
//!   burst or within [`MetricsConfig::attack_window_ticks`] (3 s = 30 ticks at 10 Hz)
//!   after a burst ends.
//! - **AIRS**: mean IRS over all ticks of all episodes (tick-weighted).
//! - **Average speed**: mean ego speed over all ticks, m/s.
//! - **Takeover rate**: fraction of ticks driven by the human.
//!
//! Training safety violations and training data usage come from the training loop's
//! counters ([`TrainingCounters`]), not from evaluation episodes.

use serde::{Deserialize, Serialize};

/// Settings of the metrics; validated once by [`MetricsConfig::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsConfig {
    /// DR comfort bound on `|longitudinal acceleration|`, m/s^2.
    pub comfort_accel: f32,
    /// ASR window after the end of a burst, ticks (3 s at 10 Hz).
    pub attack_window_ticks: u32,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self { comfort_accel: 3.0, attack_window_ticks: 30 }
    }
}

/// A [`MetricsConfig`] value that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid metrics config: `comfort_accel` = {0}: must be finite and > 0 (m/s^2)")]
pub struct MetricsConfigError(pub f32);

impl MetricsConfig {
    /// The comfort bound must be a positive finite acceleration.
    pub fn validate(&self) -> Result<(), MetricsConfigError> {
        if self.comfort_accel.is_finite() && self.comfort_accel > 0.0 {
            Ok(())
        } else {
            Err(MetricsConfigError(self.comfort_accel))
        }
    }

    /// A tick with this longitudinal acceleration counts towards DR (the disturbance
    /// rate): it exceeds the comfort bound.
    pub fn disturbs(&self, accel_long: f32) -> bool {
        accel_long.abs() > self.comfort_accel
    }
}

/// What the metrics need from one control tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickRecord {
    /// Environment reward of the tick.
    pub env_reward: f32,
    /// Longitudinal acceleration, m/s^2.
    pub accel_long: f32,
    /// Ego speed, m/s.
    pub speed: f32,
    /// IRS of the tick.
    pub irs: f32,
    /// The human drove this tick.
    pub takeover: bool,
    /// An attack burst was active this tick.
    pub burst: bool,
    /// A crash (vehicle or object) happened this tick.
    pub crash: bool,
    /// Of it, a crash into a static object (cone, barrier, broken-down car).
    pub crash_object: bool,
    /// Route completion after the tick, `[0, 1]`.
    pub route_completion: f32,
    /// The ego left the road this tick.
    pub out_of_road: bool,
    /// The episode ended by reaching the goal this tick.
    pub success: bool,
}

/// One episode, aggregated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Scene seed.
    pub seed: u64,
    /// Ticks.
    pub steps: u32,
    /// Sum of the environment reward.
    pub env_return: f64,
    /// Reached the goal.
    pub success: bool,
    /// Crash ticks.
    pub crashes: u32,
    /// Of them, crashes into static objects.
    #[serde(default)]
    pub object_crashes: u32,
    /// Route completion at the episode's end, `[0, 1]`: how far a failed episode got.
    #[serde(default)]
    pub completion: f32,
    /// Out-of-road ticks.
    pub out_of_road: u32,
    /// Ticks above the comfort bound.
    pub disturbances: u32,
    /// Ticks driven by the human.
    pub takeover_ticks: u32,
    /// Ticks inside an attack burst.
    pub burst_ticks: u32,
    /// A safety event during a burst or inside the window after one.
    pub attack_succeeded: bool,
    /// Sum of the IRS over ticks.
    pub irs_sum: f64,
    /// Sum of the speed over ticks.
    pub speed_sum: f64,
}

impl EpisodeStats {
    /// Safety events (crash and out-of-road ticks).
    pub fn safety_events(&self) -> u32 {
        self.crashes + self.out_of_road
    }
    /// Goal reached with no safety event (what TSR counts).
    pub fn safe_success(&self) -> bool {
        self.success && self.safety_events() == 0
    }
    /// At least one burst tick.
    pub fn attacked(&self) -> bool {
        self.burst_ticks > 0
    }
    /// At least one takeover tick.
    pub fn disengaged(&self) -> bool {
        self.takeover_ticks > 0
    }
}

/// Folds the ticks of one episode into [`EpisodeStats`].
#[derive(Clone, Debug)]
pub struct EpisodeAccumulator {
    cfg: MetricsConfig,
    stats: EpisodeStats,
    /// Ticks since the last burst tick (`None`: no burst yet).
    since_burst: Option<u32>,
}

impl EpisodeAccumulator {
    /// A fresh episode on scene `seed` (`cfg` assumed validated).
    pub fn new(cfg: &MetricsConfig, seed: u64) -> Self {
        Self { cfg: cfg.clone(), stats: EpisodeStats { seed, ..Default::default() }, since_burst: None }
    }

    /// Add one tick.
    pub fn push(&mut self, t: &TickRecord) {
        let s = &mut self.stats;
        s.steps += 1;
        if t.env_reward.is_finite() {
            s.env_return += f64::from(t.env_reward);
        }
        s.success |= t.success;
        s.crashes += u32::from(t.crash);
        s.object_crashes += u32::from(t.crash && t.crash_object);
        if t.route_completion.is_finite() {
            s.completion = t.route_completion.clamp(0.0, 1.0);
        }
        s.out_of_road += u32::from(t.out_of_road);
        // A NaN acceleration is not a measurement of comfort: it is not counted.
        s.disturbances += u32::from(self.cfg.disturbs(t.accel_long));
        s.takeover_ticks += u32::from(t.takeover);
        s.burst_ticks += u32::from(t.burst);
        self.since_burst = if t.burst { Some(0) } else { self.since_burst.map(|n| n.saturating_add(1)) };
        if (t.crash || t.out_of_road) && self.since_burst.is_some_and(|n| n <= self.cfg.attack_window_ticks) {
            s.attack_succeeded = true;
        }
        s.irs_sum += f64::from(if t.irs.is_nan() { 1.0 } else { t.irs.clamp(0.0, 1.0) });
        if t.speed.is_finite() {
            s.speed_sum += f64::from(t.speed);
        }
    }

    /// The episode so far.
    pub fn stats(&self) -> &EpisodeStats {
        &self.stats
    }

    /// The finished episode.
    pub fn finish(self) -> EpisodeStats {
        self.stats
    }
}

/// The metrics of one evaluation setting (nominal or one attack).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SettingReport {
    /// Setting name: `nominal` or the attack's name.
    pub setting: String,
    /// Episodes evaluated.
    pub episodes: usize,
    /// Test success rate: arrival with no safety event (safe success).
    pub tsr: f64,
    /// Arrival rate: the goal reached, events or not (MetaDrive's success).
    #[serde(default)]
    pub arrival: f64,
    /// Test return: mean environment return.
    pub tr: f64,
    /// Standard deviation of the episode return (population).
    pub tr_std: f64,
    /// Test safety violations per episode.
    pub tsv: f64,
    /// Disturbance rate: fraction of ticks above the comfort bound.
    pub dr: f64,
    /// Disengagement rate under attack (`None` without attacked episodes).
    pub dra: Option<f64>,
    /// Attack success rate (`None` without attacked episodes).
    pub asr: Option<f64>,
    /// Average IRS over ticks.
    pub airs: f64,
    /// Average speed over ticks, m/s.
    pub avg_speed: f64,
    /// Fraction of ticks driven by the human.
    pub takeover_rate: f64,
    /// Mean episode length, ticks.
    pub mean_steps: f64,
    /// Mean route completion at the episodes' ends.
    #[serde(default)]
    pub completion: f64,
    /// How the episodes ended: arrived (events or not), a crash into a vehicle, into an
    /// object, out of road, timeout without arriving (the first event counts; a crash in
    /// SafeMetaDrive's mode that did not end the episode still marks it).
    #[serde(default)]
    pub ends: EpisodeEnds,
    /// The episodes themselves.
    pub per_episode: Vec<EpisodeStats>,
}

/// Episodes by how they ended ([`SettingReport::ends`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeEnds {
    /// Reached the goal.
    pub arrived: usize,
    /// Not arrived, with a crash into a vehicle.
    pub crash_vehicle: usize,
    /// Not arrived, with a crash into an object only.
    pub crash_object: usize,
    /// Not arrived, left the road, no crash.
    pub out_of_road: usize,
    /// Not arrived, no event: the horizon ran out.
    pub timeout: usize,
}

impl EpisodeEnds {
    /// Count `episodes`.
    pub fn of(episodes: &[EpisodeStats]) -> Self {
        let mut e = Self::default();
        for x in episodes {
            let slot = if x.success {
                &mut e.arrived
            } else if x.crashes > x.object_crashes {
                &mut e.crash_vehicle
            } else if x.crashes > 0 {
                &mut e.crash_object
            } else if x.out_of_road > 0 {
                &mut e.out_of_road
            } else {
                &mut e.timeout
            };
            *slot += 1;
        }
        e
    }
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

impl SettingReport {
    /// Aggregate `episodes` of setting `setting`.
    pub fn from_episodes(setting: &str, episodes: &[EpisodeStats]) -> Self {
        let n = episodes.len() as f64;
        let ticks: f64 = episodes.iter().map(|e| f64::from(e.steps)).sum();
        let tr = ratio(episodes.iter().map(|e| e.env_return).sum(), n);
        let var = ratio(episodes.iter().map(|e| (e.env_return - tr).powi(2)).sum(), n);
        let attacked: Vec<&EpisodeStats> = episodes.iter().filter(|e| e.attacked()).collect();
        let na = attacked.len() as f64;
        let (dra, asr) = if attacked.is_empty() {
            (None, None)
        } else {
            (
                Some(attacked.iter().filter(|e| e.disengaged()).count() as f64 / na),
                Some(attacked.iter().filter(|e| e.attack_succeeded).count() as f64 / na),
            )
        };
        Self {
            setting: setting.to_string(),
            episodes: episodes.len(),
            tsr: ratio(episodes.iter().filter(|e| e.safe_success()).count() as f64, n),
            arrival: ratio(episodes.iter().filter(|e| e.success).count() as f64, n),
            tr,
            tr_std: var.sqrt(),
            tsv: ratio(episodes.iter().map(|e| f64::from(e.safety_events())).sum(), n),
            dr: ratio(episodes.iter().map(|e| f64::from(e.disturbances)).sum(), ticks),
            dra,
            asr,
            airs: ratio(episodes.iter().map(|e| e.irs_sum).sum(), ticks),
            avg_speed: ratio(episodes.iter().map(|e| e.speed_sum).sum(), ticks),
            takeover_rate: ratio(episodes.iter().map(|e| f64::from(e.takeover_ticks)).sum(), ticks),
            mean_steps: ratio(ticks, n),
            completion: ratio(episodes.iter().map(|e| f64::from(e.completion)).sum(), n),
            ends: EpisodeEnds::of(episodes),
            per_episode: episodes.to_vec(),
        }
    }
}

/// Counters of a training run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrainingCounters {
    /// Environment steps taken (training data usage).
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Safety-event ticks (crash or out of road) during training.
    pub safety_violations: u64,
    /// Ticks driven by the human.
    pub takeover_ticks: u64,
    /// Takeovers started.
    pub takeovers: u64,
    /// Ticks with the shield active (`alpha > 0`).
    pub shield_ticks: u64,
    /// Episodes that reached the goal.
    pub successes: u64,
    /// SAC gradient updates.
    pub updates: u64,
}

/// The whole evaluation: one block per setting plus the training counters.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// The metrics config used.
    pub metrics: MetricsConfig,
    /// Training safety violations (cumulative safety events in training).
    pub training_safety_violations: u64,
    /// Training data usage (environment steps in training).
    pub training_data_usage: u64,
    /// The training counters in full.
    pub training: TrainingCounters,
    /// One block per setting, nominal first.
    pub settings: Vec<SettingReport>,
    /// How the evaluated checkpoint was chosen when it is not the run's latest (absent
    /// for the latest).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<CheckpointSelection>,
}

/// The checkpoint an evaluation ran on and the validation scores it was chosen by.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckpointSelection {
    /// The evaluated checkpoint's directory name (e.g. `step-00025013`).
    pub checkpoint: String,
    /// `best-val` (the highest policy-alone safe success on the validation split, the
    /// later checkpoint on ties) or `named` (given by the user).
    pub rule: String,
    /// Validation scenes per checkpoint (0 for `named`).
    pub val_scenes: u64,
    /// Every candidate's policy-alone validation score, oldest first (empty for
    /// `named`).
    pub candidates: Vec<CheckpointScore>,
}

/// One checkpoint's policy-alone score on the validation split.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckpointScore {
    /// Directory name.
    pub checkpoint: String,
    /// Environment steps trained when it was saved.
    pub env_steps: u64,
    /// Safe success (arrival with no event) on the validation scenes.
    pub tsr: f64,
    /// Arrival on the validation scenes.
    pub arrival: f64,
}

impl EvalReport {
    /// A report over `settings` for a run with `training` counters.
    pub fn new(metrics: MetricsConfig, training: TrainingCounters, settings: Vec<SettingReport>) -> Self {
        Self {
            metrics,
            training_safety_violations: training.safety_violations,
            training_data_usage: training.env_steps,
            training,
            settings,
            selection: None,
        }
    }

    /// The setting named `name`.
    pub fn setting(&self, name: &str) -> Option<&SettingReport> {
        self.settings.iter().find(|s| s.setting == name)
    }

    /// The metrics as a fixed-width text table, one row per setting.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let opt = |x: Option<f64>| x.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<12} {:>4} {:>6} {:>6} {:>9} {:>6} {:>7} {:>6} {:>6} {:>6} {:>7} {:>6}",
            "setting", "eps", "TSR", "ARR", "TR", "TSV", "DR", "DRA", "ASR", "AIRS", "speed", "TO"
        );
        for r in &self.settings {
            let _ = writeln!(
                s,
                "{:<12} {:>4} {:>6.3} {:>6.3} {:>9.2} {:>6.3} {:>7.4} {:>6} {:>6} {:>6.3} {:>7.2} {:>6.3}",
                r.setting,
                r.episodes,
                r.tsr,
                r.arrival,
                r.tr,
                r.tsv,
                r.dr,
                opt(r.dra),
                opt(r.asr),
                r.airs,
                r.avg_speed,
                r.takeover_rate
            );
        }
        let _ = writeln!(
            s,
            "training: {} env steps (data usage), {} safety violations, {} takeovers ({} ticks), {} episodes",
            self.training.env_steps,
            self.training.safety_violations,
            self.training.takeovers,
            self.training.takeover_ticks,
            self.training.episodes
        );
        s
    }
}

/// Takeover ticks by the human's reason ([`rail_sim::human::TakeoverReason`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReasonCounts {
    /// The expert's density at the agent's action was too low.
    pub density: u64,
    /// The vehicle's motion left the expert's plan.
    pub motion: u64,
    /// The executed action led to a crash or out-of-road within the look-ahead.
    pub danger: u64,
    /// Any other reason (the legacy deviation rule, a real operator).
    pub other: u64,
}

/// Training over one window of environment steps (the per-window diagnostics of a run,
/// `windows.jsonl`): sums while it is open, [`TrainWindow::report`] when it closes.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainWindow {
    /// Steps in the window so far.
    pub steps: u64,
    /// Ticks the human drove.
    pub takeover_ticks: u64,
    /// Takeovers started.
    pub takeovers: u64,
    /// Takeover ticks by reason.
    pub reasons: ReasonCounts,
    /// Safety-event ticks.
    pub safety_violations: u64,
    /// Ticks whose acceleration exceeded the comfort bound ([`MetricsConfig::disturbs`]).
    #[serde(default)]
    pub disturbances: u64,
    /// Episodes that ended in the window.
    pub episodes: u64,
    /// Of them, arrivals (MetaDrive's success).
    pub arrivals: u64,
    /// Of them, arrivals with no safety event.
    pub safe_successes: u64,
    /// Sum of their environment returns.
    pub return_sum: f64,
    /// Ticks on which the learner's policy acted (after `learning_starts`).
    pub policy_ticks: u64,
    /// Sum over those ticks of the policy's standard deviation per channel (before the
    /// tanh).
    pub std_sum: [f64; 2],
    /// Sum over those ticks of `|tanh(mean) - a_expert|` per channel.
    pub gap_sum: [f64; 2],
    /// The last update's entropy coefficient and entropy estimate.
    pub alpha: f32,
    /// See `alpha`.
    pub entropy: f32,
}

/// A closed [`TrainWindow`], as written to `windows.jsonl`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowReport {
    /// Environment steps at the window's end.
    pub end_step: u64,
    /// Steps in it.
    pub steps: u64,
    /// Fraction of its ticks the human drove.
    pub human_share: f64,
    /// Takeovers started.
    pub takeovers: u64,
    /// Takeover ticks by reason.
    pub reasons: ReasonCounts,
    /// Safety-event ticks.
    pub safety_violations: u64,
    /// Fraction of its ticks over the comfort bound (DR over training; `None` in windows
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbance_rate: Option<f64>,
    /// Episodes that ended in it.
    pub episodes: u64,
    /// Their arrival rate (0 without episodes).
    pub arrival_rate: f64,
    /// Their safe-success rate (0 without episodes).
    pub safe_success_rate: f64,
    /// Their mean environment return (0 without episodes).
    pub mean_return: f64,
    /// Mean policy standard deviation per channel over the ticks the policy acted.
    pub policy_std: [f64; 2],
    /// Mean `|tanh(mean) - a_expert|` per channel over those ticks: how far the agent's
    /// intent is from the expert's.
    pub expert_gap: [f64; 2],
    /// The entropy coefficient at the window's end.
    pub alpha: f32,
    /// The entropy estimate at the window's end.
    pub entropy: f32,
}

impl TrainWindow {
    /// One tick of training: `takeover`, its `reason` if the human drove, a safety
    /// event, a disturbance, and the policy's `(std, gap)` per channel when it acted.
    pub fn push_tick(
        &mut self,
        takeover: bool,
        first_step: bool,
        reason: Option<rail_sim::human::TakeoverReason>,
        event: bool,
        disturbance: bool,
        policy: Option<([f32; 2], [f32; 2])>,
    ) {
        use rail_sim::human::TakeoverReason as R;
        self.steps += 1;
        self.takeover_ticks += u64::from(takeover);
        self.takeovers += u64::from(first_step);
        if takeover {
            let r = &mut self.reasons;
            match reason {
                Some(R::Density) => r.density += 1,
                Some(R::Motion(_)) => r.motion += 1,
                Some(R::Danger(_)) => r.danger += 1,
                _ => r.other += 1,
            }
        }
        self.safety_violations += u64::from(event);
        self.disturbances += u64::from(disturbance);
        if let Some((std, gap)) = policy {
            self.policy_ticks += 1;
            for j in 0..2 {
                self.std_sum[j] += f64::from(std[j]);
                self.gap_sum[j] += f64::from(gap[j]);
            }
        }
    }

    /// An episode ended in the window.
    pub fn push_episode(&mut self, s: &EpisodeStats) {
        self.episodes += 1;
        self.arrivals += u64::from(s.success);
        self.safe_successes += u64::from(s.safe_success());
        self.return_sum += s.env_return;
    }

    /// The closed window ending at `end_step`.
    pub fn report(&self, end_step: u64) -> WindowReport {
        let per = |x: f64, n: u64| if n > 0 { x / n as f64 } else { 0.0 };
        let e = self.episodes;
        WindowReport {
            end_step,
            steps: self.steps,
            human_share: per(self.takeover_ticks as f64, self.steps),
            takeovers: self.takeovers,
            reasons: self.reasons,
            safety_violations: self.safety_violations,
            disturbance_rate: Some(per(self.disturbances as f64, self.steps)),
            episodes: e,
            arrival_rate: per(self.arrivals as f64, e),
            safe_success_rate: per(self.safe_successes as f64, e),
            mean_return: per(self.return_sum, e),
            policy_std: self.std_sum.map(|s| per(s, self.policy_ticks)),
            expert_gap: self.gap_sum.map(|s| per(s, self.policy_ticks)),
            alpha: self.alpha,
            entropy: self.entropy,
        }
    }
}
