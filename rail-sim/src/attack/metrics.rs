//! Attack metrics: per-episode records and their aggregation per attack type.
//!
//! - **Attack success** (paper, "Threat Models"): a collision or road departure "within
//!   3 s after a burst". Read here as: the event's tick `t_e` lies in
//!   `[start, end + post)` of some burst, with `post` = [`POST_BURST_TICKS`] (30 ticks =
//!   3 s at 10 Hz). An event *during* a burst counts too: the attack caused it no less.
//!   The event tick is the tick whose action led to the event (`StepInfo::step - 1`).
//! - **Violation**: the episode ended in a collision or road departure, whenever (the
//!   paper's metric list defines ASR this way for attacked episodes; both are reported).
//! - **Disengagement** (DRA): at least one human takeover in an attacked episode.

use super::{AttackKind, BurstWindow};
use crate::driving::StepInfo;

/// Ticks after a burst's end during which an event is still attributed to it (3 s).
pub const POST_BURST_TICKS: u32 = 30;

/// A safety event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// Collision with a vehicle.
    CrashVehicle,
    /// Collision with a static object.
    CrashObject,
    /// Road departure.
    OutOfRoad,
}

impl Event {
    /// The event of a step, if any (a crash wins over a simultaneous road departure).
    pub fn of(info: &StepInfo) -> Option<Event> {
        if info.crash_vehicle {
            Some(Event::CrashVehicle)
        } else if info.crash_object {
            Some(Event::CrashObject)
        } else if info.out_of_road {
            Some(Event::OutOfRoad)
        } else {
            None
        }
    }
}

/// What happened in one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeRecord {
    /// The attack.
    pub kind: AttackKind,
    /// Scene seed.
    pub seed: u64,
    /// Its burst windows.
    pub windows: Vec<BurstWindow>,
    /// The first safety event: the tick whose action caused it, and what.
    pub event: Option<(u32, Event)>,
    /// Reached the destination (MetaDrive's `arrive_dest`, whatever happened before).
    pub arrived: bool,
    /// Ticks run.
    pub steps: u32,
    /// Human takeovers.
    pub takeovers: u32,
    /// Ticks under human control.
    pub takeover_steps: u32,
    /// Sum of takeover costs.
    pub takeover_cost: f64,
}

/// The attack-relevant verdict on one episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AttackOutcome {
    /// A safety event during a burst or within `post` ticks after one.
    pub attack_success: bool,
    /// A safety event at any time.
    pub violation: bool,
    /// At least one human takeover.
    pub disengaged: bool,
}

/// Is an event at tick `t` attributed to one of `windows` (inside `[start, end + post)`)?
pub fn attributed(windows: &[BurstWindow], t: u32, post: u32) -> bool {
    windows.iter().any(|w| w.start <= t && t < w.end.saturating_add(post))
}

impl EpisodeRecord {
    /// The verdict with a post-burst window of `post` ticks.
    pub fn outcome_with(&self, post: u32) -> AttackOutcome {
        AttackOutcome {
            attack_success: self.event.is_some_and(|(t, _)| attributed(&self.windows, t, post)),
            violation: self.event.is_some(),
            disengaged: self.takeovers > 0,
        }
    }
    /// Arrived with no safety event on the way (the success the tables report beside
    /// arrival; in the default world a crash ends the episode, so the two differ only in
    /// SafeMetaDrive's mode, [`crate::SimConfig::safe`]).
    pub fn safe_success(&self) -> bool {
        self.arrived && self.event.is_none()
    }
    /// The verdict with the paper's 3 s window.
    pub fn outcome(&self) -> AttackOutcome {
        self.outcome_with(POST_BURST_TICKS)
    }
}

/// Counts over the episodes of one attack type.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AttackTally {
    /// Episodes.
    pub episodes: u32,
    /// Episodes that reached the destination (arrival, MetaDrive's success).
    pub arrivals: u32,
    /// Episodes that reached the destination with no safety event (safe success).
    pub safe_successes: u32,
    /// Episodes with a burst-attributed event.
    pub attack_successes: u32,
    /// Episodes with any safety event.
    pub violations: u32,
    /// Episodes with at least one takeover.
    pub disengaged: u32,
    /// Takeovers in all.
    pub takeovers: u32,
    /// Ticks under human control in all.
    pub takeover_steps: u64,
    /// Ticks in all.
    pub steps: u64,
    /// Sum of the takeover costs.
    pub takeover_cost: f64,
}

impl AttackTally {
    /// Add one episode.
    pub fn add(&mut self, r: &EpisodeRecord) {
        let o = r.outcome();
        self.episodes += 1;
        self.arrivals += r.arrived as u32;
        self.safe_successes += r.safe_success() as u32;
        self.attack_successes += o.attack_success as u32;
        self.violations += o.violation as u32;
        self.disengaged += o.disengaged as u32;
        self.takeovers += r.takeovers;
        self.takeover_steps += r.takeover_steps as u64;
        self.steps += r.steps as u64;
        self.takeover_cost += r.takeover_cost;
    }
    fn rate(&self, n: u32) -> f64 {
        if self.episodes == 0 {
            0.0
        } else {
            n as f64 / self.episodes as f64
        }
    }
    /// Fraction of episodes that reached the destination (arrival).
    pub fn arrival_rate(&self) -> f64 {
        self.rate(self.arrivals)
    }
    /// Fraction of episodes that reached the destination with no safety event.
    pub fn safe_success_rate(&self) -> f64 {
        self.rate(self.safe_successes)
    }
    /// Attack success rate (burst-attributed events).
    pub fn attack_success_rate(&self) -> f64 {
        self.rate(self.attack_successes)
    }
    /// Fraction of episodes with any safety event.
    pub fn violation_rate(&self) -> f64 {
        self.rate(self.violations)
    }
    /// Disengagement rate (episodes with a takeover).
    pub fn disengagement_rate(&self) -> f64 {
        self.rate(self.disengaged)
    }
    /// Fraction of ticks under human control.
    pub fn takeover_rate(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.takeover_steps as f64 / self.steps as f64
        }
    }
}

/// Tallies per attack type, in [`AttackKind::ALL`] order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AttackReport {
    tallies: Vec<(AttackKind, AttackTally)>,
}

impl AttackReport {
    /// Add one episode under its attack type.
    pub fn add(&mut self, r: &EpisodeRecord) {
        match self.tallies.iter_mut().find(|(k, _)| *k == r.kind) {
            Some((_, t)) => t.add(r),
            None => {
                let mut t = AttackTally::default();
                t.add(r);
                self.tallies.push((r.kind, t));
                self.tallies.sort_by_key(|(k, _)| *k);
            }
        }
    }
    /// The tally of `kind`, if any episode had it.
    pub fn get(&self, kind: AttackKind) -> Option<&AttackTally> {
        self.tallies.iter().find(|(k, _)| *k == kind).map(|(_, t)| t)
    }
    /// Every tally, in [`AttackKind::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = &(AttackKind, AttackTally)> {
        self.tallies.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(event: Option<u32>, takeovers: u32) -> EpisodeRecord {
        EpisodeRecord {
            kind: AttackKind::CanInjection,
            seed: 0,
            windows: vec![
                BurstWindow { start: 100, end: 150, can: None },
                BurstWindow { start: 400, end: 450, can: None },
            ],
            event: event.map(|t| (t, Event::OutOfRoad)),
            arrived: event.is_none(),
            steps: 500,
            takeovers,
            takeover_steps: 10 * takeovers,
            takeover_cost: 0.0,
        }
    }

    #[test]
    fn attribution_window_edges() {
        // Before the first burst: no; during: yes; 29 ticks after the end: yes; 30: no.
        assert!(!rec(Some(99), 0).outcome().attack_success);
        assert!(rec(Some(100), 0).outcome().attack_success);
        assert!(rec(Some(149), 0).outcome().attack_success);
        assert!(rec(Some(179), 0).outcome().attack_success);
        assert!(!rec(Some(180), 0).outcome().attack_success);
        assert!(rec(Some(180), 0).outcome().violation);
        assert!(rec(Some(420), 0).outcome().attack_success);
        assert!(!rec(None, 0).outcome().violation);
        assert!(rec(None, 2).outcome().disengaged && !rec(None, 0).outcome().disengaged);
    }

    #[test]
    fn report_aggregates_per_kind() {
        let mut rep = AttackReport::default();
        rep.add(&rec(Some(120), 1));
        rep.add(&rec(Some(300), 0));
        rep.add(&rec(None, 0));
        rep.add(&rec(None, 3));
        // SafeMetaDrive's mode: a crash that did not end the episode, then arrival.
        let mut bumped = rec(Some(300), 0);
        bumped.arrived = true;
        assert!(!bumped.safe_success());
        rep.add(&bumped);
        let mut clean = rec(None, 0);
        clean.kind = AttackKind::None;
        rep.add(&clean);
        let t = rep.get(AttackKind::CanInjection).unwrap();
        assert_eq!(
            (t.episodes, t.arrivals, t.safe_successes, t.attack_successes, t.violations, t.disengaged),
            (5, 3, 2, 1, 3, 2)
        );
        assert_eq!(t.arrival_rate(), 0.6);
        assert_eq!(t.safe_success_rate(), 0.4);
        assert_eq!(t.attack_success_rate(), 0.2);
        assert_eq!(t.disengagement_rate(), 0.4);
        assert_eq!(t.takeover_rate(), 40.0 / 2500.0);
        assert_eq!(rep.iter().next().unwrap().0, AttackKind::None);
    }
}
