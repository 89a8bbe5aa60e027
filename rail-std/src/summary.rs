//! A summary of an audit log: how risky the drive was, which cue drove the risk, what
//! the shields did and when the human took over.

use rail_core::{AuditRecord, Cue, Flags};
use std::fmt;

/// Bins of the IRS histogram, each `0.1` wide over `[0, 1]`.
pub const IRS_BINS: usize = 10;

/// Aggregates of a log. Ticks count records (one per control tick).
#[derive(Clone, Debug, PartialEq)]
pub struct LogSummary<const K: usize = 9> {
    /// Records summarised.
    pub ticks: usize,
    /// First and last tick counter.
    pub tick_range: Option<(u32, u32)>,
    /// Ticks per IRS bin `[i/10, (i+1)/10)` (the last bin includes 1).
    pub irs_histogram: [usize; IRS_BINS],
    /// Mean and maximum of the instantaneous IRS.
    pub irs_mean: f64,
    /// Largest instantaneous IRS.
    pub irs_max: f32,
    /// Ticks per dominant cue, in cue order (curvature, TTC, OOD), counting only ticks
    /// with a positive IRS (on a zero IRS the "dominant" cue is a tie-break).
    pub dominant: [usize; 3],
    /// Ticks with a shield engaged.
    pub shield_ticks: usize,
    /// Ticks per arm.
    pub arm_use: [usize; K],
    /// Mean and maximum authority, and ticks with `alpha > 0`.
    pub alpha_mean: f64,
    /// Largest authority.
    pub alpha_max: f32,
    /// Ticks with `alpha > 0`.
    pub alpha_active_ticks: usize,
    /// Ticks with the smoothed IRS above the threshold.
    pub above_threshold_ticks: usize,
    /// Ticks on which a human overrode the controller.
    pub override_ticks: usize,
    /// Takeovers: runs of consecutive override ticks.
    pub takeovers: usize,
    /// Ticks with each flag set, in [`Flags::NAMES`] order.
    pub flag_counts: [usize; 12],
}

impl<const K: usize> LogSummary<K> {
    /// Summarise `records` (in log order).
    pub fn from_records(records: &[AuditRecord<K>]) -> Self {
        let mut s = Self {
            ticks: records.len(),
            tick_range: records.first().zip(records.last()).map(|(a, b)| (a.tick, b.tick)),
            irs_histogram: [0; IRS_BINS],
            irs_mean: 0.0,
            irs_max: 0.0,
            dominant: [0; 3],
            shield_ticks: 0,
            arm_use: [0; K],
            alpha_mean: 0.0,
            alpha_max: 0.0,
            alpha_active_ticks: 0,
            above_threshold_ticks: 0,
            override_ticks: 0,
            takeovers: 0,
            flag_counts: [0; 12],
        };
        let mut prev_override = false;
        let (mut irs_sum, mut alpha_sum) = (0.0f64, 0.0f64);
        for r in records {
            let irs = if r.irs.is_nan() { 1.0 } else { r.irs.clamp(0.0, 1.0) };
            s.irs_histogram[((irs * IRS_BINS as f32) as usize).min(IRS_BINS - 1)] += 1;
            irs_sum += f64::from(irs);
            s.irs_max = s.irs_max.max(irs);
            if irs > 0.0 {
                s.dominant[r.dominant.index()] += 1;
            }
            if let Some(k) = r.arm {
                s.shield_ticks += 1;
                if let Some(c) = s.arm_use.get_mut(usize::from(k)) {
                    *c += 1;
                }
            }
            alpha_sum += f64::from(r.alpha);
            s.alpha_max = s.alpha_max.max(r.alpha);
            s.alpha_active_ticks += usize::from(r.alpha > 0.0);
            s.above_threshold_ticks += usize::from(r.flags.contains(Flags::ABOVE_THRESHOLD));
            let o = r.human_override();
            s.override_ticks += usize::from(o);
            s.takeovers += usize::from(o && !prev_override);
            prev_override = o;
            for (i, (f, _)) in Flags::NAMES.iter().enumerate() {
                s.flag_counts[i] += usize::from(r.flags.contains(*f));
            }
        }
        if !records.is_empty() {
            s.irs_mean = irs_sum / records.len() as f64;
            s.alpha_mean = alpha_sum / records.len() as f64;
        }
        s
    }

    /// Ticks with any input fault (each cue's fault is in `flag_counts`).
    pub fn input_fault_ticks(&self) -> [usize; 3] {
        [self.flag_counts[0], self.flag_counts[1], self.flag_counts[2]]
    }
}

fn pct(n: usize, d: usize) -> f64 {
    if d == 0 {
        0.0
    } else {
        100.0 * n as f64 / d as f64
    }
}

impl<const K: usize> fmt::Display for LogSummary<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.ticks;
        match self.tick_range {
            Some((a, b)) => writeln!(f, "{n} ticks (tick {a}..={b})")?,
            None => return writeln!(f, "empty log"),
        }
        writeln!(f, "\nIRS            mean {:.3}, max {:.3}", self.irs_mean, self.irs_max)?;
        let widest = self.irs_histogram.iter().copied().max().unwrap_or(1).max(1);
        for (i, c) in self.irs_histogram.iter().enumerate() {
            let bar = "#".repeat((40 * c).div_ceil(widest));
            writeln!(
                f,
                "  [{:.1}, {:.1}{} {c:>7}  {bar}",
                i as f32 / 10.0,
                (i + 1) as f32 / 10.0,
                if i == 9 { "]" } else { ")" }
            )?;
        }
        writeln!(f, "\nDominant cue (ticks with IRS > 0)")?;
        let risky: usize = self.dominant.iter().sum();
        for c in Cue::ALL {
            let k = self.dominant[c.index()];
            writeln!(f, "  {:<10} {k:>7}  {:>5.1} %", c.name(), pct(k, risky))?;
        }
        writeln!(f, "\nAuthority      mean {:.3}, max {:.3}", self.alpha_mean, self.alpha_max)?;
        writeln!(f, "  alpha > 0    {:>7}  {:>5.1} %", self.alpha_active_ticks, pct(self.alpha_active_ticks, n))?;
        writeln!(f, "  above tau    {:>7}  {:>5.1} %", self.above_threshold_ticks, pct(self.above_threshold_ticks, n))?;
        writeln!(f, "\nShields        {:>7} ticks engaged  {:>5.1} %", self.shield_ticks, pct(self.shield_ticks, n))?;
        for (k, c) in self.arm_use.iter().enumerate().filter(|(_, c)| **c > 0) {
            writeln!(f, "  arm {k:<8} {c:>7}  {:>5.1} %", pct(*c, self.shield_ticks))?;
        }
        writeln!(f, "\nHuman          {} takeovers, {} override ticks", self.takeovers, self.override_ticks)?;
        writeln!(f, "\nFlags")?;
        for (i, (_, name)) in Flags::NAMES.iter().enumerate() {
            writeln!(f, "  {name:<20} {:>7}", self.flag_counts[i])?;
        }
        Ok(())
    }
}
