//! The experiments' outputs, built from the run directories that exist: a Markdown
//! table in the paper's layout (the paper's figure in brackets beside ours), a JSON file
//! with every number (per seed and aggregated), and for Figure 3 an SVG plot.
//!
//! Aggregates are the mean and the population standard deviation (numpy's default)
//! over the seeds found. A method with no finished seed shows as missing, with why:
//! not run yet, or no learner in `rail train` yet (and the issue that brings it).

use super::catalog::{Figure, Method};
use super::job::{ABLATION_EVAL, ROBUSTNESS_EVAL, TABLE1_EVAL};
use super::{Experiment, Options};
use crate::cli::CliError;
use crate::metrics::{EvalReport, SettingReport, WindowReport};
use crate::run_dir::{RunDir, WINDOWS_FILE};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Mean and spread of one metric over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// The per-seed values, in seed order.
    pub values: Vec<f64>,
}

impl Stat {
    /// Over `values`; `None` when there are none.
    pub fn of(values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        Some(Self { mean, std: var.sqrt(), values })
    }
}

/// Why a method's row has no numbers, or which seeds it has.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RowStatus {
    /// `rail train` has no learner for it yet.
    NotImplemented {
        /// The issue that brings it.
        issue: u32,
    },
    /// Some or all seeds have results.
    Seeds {
        /// Seeds with results.
        found: Vec<u64>,
        /// Seeds without (not run, or not finished).
        missing: Vec<u64>,
    },
}

impl RowStatus {
    fn of(m: &Method, found: Vec<u64>, opts: &Options) -> Self {
        if !m.available() {
            return Self::NotImplemented { issue: m.issue };
        }
        let missing = opts.seeds.iter().copied().filter(|s| !found.contains(s)).collect();
        Self::Seeds { found, missing }
    }

    fn any(&self) -> bool {
        matches!(self, Self::Seeds { found, .. } if !found.is_empty())
    }

    fn cell(&self) -> String {
        match self {
            Self::NotImplemented { issue } => format!("missing: no learner yet (issue {issue})"),
            Self::Seeds { found, missing } if found.is_empty() => format!("missing: {} seeds not run", missing.len()),
            Self::Seeds { found, missing } if missing.is_empty() => format!("{}", found.len()),
            Self::Seeds { found, missing } => format!("{} ({} missing)", found.len(), missing.len()),
        }
    }
}

/// The JSON file `p` as a `T`; an error names the file.
fn read_json<T: serde::de::DeserializeOwned>(p: &Path) -> Result<T, CliError> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
    Ok(serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?)
}

/// The evaluations `file` of `m`'s seeds that exist: `(seed, report)`.
fn reports(m: &Method, opts: &Options, file: &str) -> Result<Vec<(u64, EvalReport)>, CliError> {
    let mut out = Vec::new();
    for &seed in &opts.seeds {
        let p = opts.run_dir(m, seed).join(file);
        if p.is_file() {
            out.push((seed, read_json::<EvalReport>(&p)?));
        }
    }
    Ok(out)
}

/// One row of our Table I.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Table1Row {
    /// Method key.
    pub method: String,
    /// Its label.
    pub label: String,
    /// Its category.
    pub category: String,
    /// The evaluation setting the numbers come from (`agent-alone`: the policy behind
    /// RAIL's layer, no human; `policy-alone`: the policy by itself).
    pub setting: String,
    /// Seeds found or why none.
    pub status: RowStatus,
    /// Training safety violations (to the evaluated checkpoint).
    pub tsv_train: Option<Stat>,
    /// Training data usage (environment steps to the evaluated checkpoint).
    pub tdu: Option<Stat>,
    /// Test return.
    pub tr: Option<Stat>,
    /// Test safety violations per episode.
    pub tsv: Option<Stat>,
    /// Disturbance rate.
    pub dr: Option<Stat>,
    /// Test success rate (arrival with no safety event).
    pub tsr: Option<Stat>,
    /// Arrival rate (MetaDrive's success: collisions allowed).
    pub arrival: Option<Stat>,
}

fn row_of(m: &Method, setting: &str, label: String, runs: &[(u64, EvalReport)], opts: &Options) -> Table1Row {
    let blocks: Vec<(&EvalReport, &SettingReport)> =
        runs.iter().filter_map(|(_, r)| r.setting(setting).map(|s| (r, s))).collect();
    let found = runs.iter().filter(|(_, r)| r.setting(setting).is_some()).map(|(s, _)| *s).collect();
    let col = |f: &dyn Fn(&EvalReport, &SettingReport) -> f64| Stat::of(blocks.iter().map(|(r, s)| f(r, s)).collect());
    Table1Row {
        method: m.key.into(),
        label,
        category: m.category.into(),
        setting: setting.into(),
        status: RowStatus::of(m, found, opts),
        tsv_train: col(&|r, _| r.training_safety_violations as f64),
        tdu: col(&|r, _| r.training_data_usage as f64),
        tr: col(&|_, s| s.tr),
        tsv: col(&|_, s| s.tsv),
        dr: col(&|_, s| s.dr),
        tsr: col(&|_, s| s.tsr),
        arrival: col(&|_, s| s.arrival),
    }
}

/// Table I from the run directories under `opts`: one row per method (RAIL twice: behind
/// its layer, its deployed form, and its policy alone, comparable with the rest).
pub fn table1(opts: &Options) -> Result<Vec<Table1Row>, CliError> {
    let mut rows = Vec::new();
    for m in Experiment::Table1.methods() {
        let runs = reports(m, opts, TABLE1_EVAL)?;
        if m.layer {
            rows.push(row_of(m, "agent-alone", m.label.into(), &runs, opts));
            rows.push(row_of(m, "policy-alone", format!("{} policy alone", m.label), &runs, opts));
        } else {
            rows.push(row_of(m, "policy-alone", m.label.into(), &runs, opts));
        }
    }
    Ok(rows)
}

fn fmt_stat(s: &Option<Stat>, digits: usize) -> String {
    match s {
        Some(s) if s.values.len() > 1 => format!("{:.*} ± {:.*}", digits, s.mean, digits, s.std),
        Some(s) => format!("{:.*}", digits, s.mean),
        None => "-".into(),
    }
}

fn fmt_fig(f: &Option<Figure>, digits: usize) -> String {
    match f {
        Some(Figure { mean, std: Some(s) }) => format!("{mean:.digits$} ± {s:.digits$}"),
        Some(Figure { mean, std: None }) => format!("{mean:.digits$}"),
        None => "--".into(),
    }
}

/// Table I as Markdown: ours, and the paper's figure in brackets.
pub fn table1_markdown(rows: &[Table1Row], opts: &Options) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Table I: RL, safe RL, offline RL, IL and HITL methods on rail-sim\n");
    let _ = writeln!(
        s,
        "Ours: mean ± std over the seeds found (of {:?}), {} test scenes, the checkpoint with the best \
         policy-alone safe success on {} validation scenes; in brackets, the paper's (MetaDrive, five seeds).\n",
        opts.seeds, opts.scenes, opts.val_scenes
    );
    s.push_str("| Category | Method | Seeds | Training safety violations | Training data usage | Test return | Test safety violations | Disturbance rate | Test success rate | Arrival |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let m = super::catalog::method(&r.method).expect("rows come from the catalogue");
        let p = &m.paper;
        let ours_paper =
            |o: &Option<Stat>, f: &Option<Figure>, d: usize| format!("{} ({})", fmt_stat(o, d), fmt_fig(f, d));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} ({}) | {} | {} | {} | {} | {} |",
            r.category,
            r.label,
            r.status.cell(),
            ours_paper(&r.tsv_train, &p.tsv_train, 2),
            fmt_stat(&r.tdu, 0),
            p.tdu,
            ours_paper(&r.tr, &p.tr, 2),
            ours_paper(&r.tsv, &p.tsv, 2),
            ours_paper(&r.dr, &p.dr, 4),
            ours_paper(&r.tsr, &p.tsr, 2),
            fmt_stat(&r.arrival, 2),
        );
    }
    s
}

/// One row of our Table III.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobustnessRow {
    /// Method key.
    pub method: String,
    /// Its label.
    pub label: String,
    /// Seeds found or why none.
    pub status: RowStatus,
    /// Under CAN injection: TSR, DRA, ASR.
    pub can: [Option<Stat>; 3],
    /// Under LiDAR spoofing: TSR, DRA, ASR.
    pub spoof: [Option<Stat>; 3],
}

/// Table III from the run directories under `opts`.
pub fn robustness(opts: &Options) -> Result<Vec<RobustnessRow>, CliError> {
    let mut rows = Vec::new();
    for m in Experiment::Robustness.methods() {
        let runs = reports(m, opts, ROBUSTNESS_EVAL)?;
        let three = |name: &str| -> [Option<Stat>; 3] {
            let blocks: Vec<&SettingReport> = runs.iter().filter_map(|(_, r)| r.setting(name)).collect();
            [
                Stat::of(blocks.iter().map(|b| b.tsr).collect()),
                Stat::of(blocks.iter().filter_map(|b| b.dra).collect()),
                Stat::of(blocks.iter().filter_map(|b| b.asr).collect()),
            ]
        };
        let found = runs.iter().map(|(s, _)| *s).collect();
        rows.push(RobustnessRow {
            method: m.key.into(),
            label: m.label.into(),
            status: RowStatus::of(m, found, opts),
            can: three("can"),
            spoof: three("spoof"),
        });
    }
    Ok(rows)
}

/// Table III as Markdown.
pub fn robustness_markdown(rows: &[RobustnessRow], opts: &Options) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Table III: robustness under CAN injection and LiDAR spoofing\n");
    let _ = writeln!(
        s,
        "Each cell: TSR / DRA / ASR with the simulated human supervising, mean over the seeds found (of {:?}), \
         {} test scenes per attack; in brackets, the paper's. Methods other than RAIL are tested without \
         RAIL's layer.\n",
        opts.seeds, opts.scenes
    );
    s.push_str("| Method | Seeds | CAN injection | LiDAR spoof |\n|---|---|---|---|\n");
    for r in rows {
        let m = super::catalog::method(&r.method).expect("rows come from the catalogue");
        let p = m.paper_attacks.expect("Table III's methods have the paper's row");
        let cell = |o: &[Option<Stat>; 3], p: [f64; 3]| {
            let ours: Vec<String> =
                o.iter().map(|x| x.as_ref().map_or("-".into(), |x| format!("{:.2}", x.mean))).collect();
            format!("{} ({:.2} / {:.2} / {:.2})", ours.join(" / "), p[0], p[1], p[2])
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            r.label,
            r.status.cell(),
            cell(&r.can, p.can),
            cell(&r.spoof, p.spoof)
        );
    }
    s
}

/// One row of our Table IV.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AblationRow {
    /// The variant's key (empty: the full method).
    pub variant: String,
    /// Its label.
    pub label: String,
    /// Seeds found or why none.
    pub status: RowStatus,
    /// Success rate (safe success of the agent behind RAIL's layer, no human).
    pub sr: Option<Stat>,
    /// Safety violations per episode.
    pub sv: Option<Stat>,
    /// Disturbance rate.
    pub dr: Option<Stat>,
    /// Average IRS per episode.
    pub airs: Option<Stat>,
    /// Average speed, km/h.
    pub avg_speed_kmh: Option<Stat>,
}

/// Table IV from the run directories under `opts`: each variant's agent behind its
/// layer with no human (`agent-alone`).
pub fn ablations(opts: &Options) -> Result<Vec<AblationRow>, CliError> {
    let rail = super::catalog::method("rail").expect("RAIL is in the catalogue");
    let mut rows = Vec::new();
    for v in super::catalog::ABLATIONS {
        let mut found = Vec::new();
        let mut blocks = Vec::new();
        for &seed in &opts.seeds {
            let p = opts.variant_dir(v, seed).join(ABLATION_EVAL);
            if p.is_file() {
                let r: EvalReport = read_json(&p)?;
                if let Some(b) = r.setting("agent-alone") {
                    found.push(seed);
                    blocks.push(b.clone());
                }
            }
        }
        let col = |f: fn(&SettingReport) -> f64| Stat::of(blocks.iter().map(f).collect());
        rows.push(AblationRow {
            variant: v.key.into(),
            label: v.label.into(),
            status: RowStatus::of(rail, found, opts),
            sr: col(|b| b.tsr),
            sv: col(|b| b.tsv),
            dr: col(|b| b.dr),
            airs: col(|b| b.airs),
            avg_speed_kmh: col(|b| b.avg_speed * 3.6),
        });
    }
    Ok(rows)
}

/// Table IV as Markdown.
pub fn ablations_markdown(rows: &[AblationRow], opts: &Options) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Table IV: RAIL ablations
"
    );
    let _ = writeln!(
        s,
        "RAIL's agent behind its layer with no human, mean ± std over the seeds found (of {:?}), {} test scenes, the best validation checkpoint; in brackets, the paper's.
",
        opts.seeds, opts.scenes
    );
    s.push_str(
        "| Variant | Seeds | SR | SV | DR | AIRS | AS (km/h) |
|---|---|---|---|---|---|---|
",
    );
    for (r, v) in rows.iter().zip(super::catalog::ABLATIONS) {
        let p = v.paper;
        let _ = writeln!(
            s,
            "| {} | {} | {} ({:.2}) | {} ({:.2}) | {} ({:.4}) | {} ({:.2}) | {} ({:.1}) |",
            r.label,
            r.status.cell(),
            fmt_stat(&r.sr, 2),
            p[0],
            fmt_stat(&r.sv, 2),
            p[1],
            fmt_stat(&r.dr, 4),
            p[2],
            fmt_stat(&r.airs, 2),
            p[3],
            fmt_stat(&r.avg_speed_kmh, 1),
            p[4]
        );
    }
    s
}

/// One method's training curves: per window, each metric over the seeds found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curves {
    /// Method key.
    pub method: String,
    /// Its label.
    pub label: String,
    /// Seeds found or why none.
    pub status: RowStatus,
    /// Environment steps at each window's end (windows every seed has).
    pub steps: Vec<u64>,
    /// Takeover rate: the human's share of the window's ticks.
    pub takeover_rate: Vec<Stat>,
    /// Disturbance rate in the window, over the seeds that recorded it (empty when
    /// none did).
    pub disturbance_rate: Vec<Stat>,
    /// Training cost: safety violations since the start of training.
    pub training_cost: Vec<Stat>,
    /// Safe success of the training episodes that ended in the window.
    pub success: Vec<Stat>,
}

/// Figure 3's curves from the run directories under `opts`.
pub fn curves(opts: &Options) -> Result<Vec<Curves>, CliError> {
    let mut out = Vec::new();
    for m in Experiment::Curves.methods() {
        let mut runs: Vec<(u64, Vec<WindowReport>)> = Vec::new();
        for &seed in &opts.seeds {
            let dir = opts.run_dir(m, seed);
            if dir.join(WINDOWS_FILE).is_file() && finished(&dir, m, opts)? {
                runs.push((seed, crate::cli::report::read_windows(&RunDir::open(&dir)?)?));
            }
        }
        let n = runs.iter().map(|(_, w)| w.len()).min().unwrap_or(0);
        let at = |k: usize, f: &dyn Fn(&[WindowReport], usize) -> f64| {
            Stat::of(runs.iter().map(|(_, w)| f(w, k)).collect()).expect("at least one run when n > 0")
        };
        // Over the runs that recorded it (windows written before it have none).
        let dist = |k: usize| Stat::of(runs.iter().filter_map(|(_, w)| w[k].disturbance_rate).collect());
        let cum = |w: &[WindowReport], k: usize| w[..=k].iter().map(|x| x.safety_violations as f64).sum::<f64>();
        out.push(Curves {
            method: m.key.into(),
            label: m.label.into(),
            status: RowStatus::of(m, runs.iter().map(|(s, _)| *s).collect(), opts),
            steps: runs.first().map(|(_, w)| w[..n].iter().map(|x| x.end_step).collect()).unwrap_or_default(),
            takeover_rate: (0..n).map(|k| at(k, &|w, k| w[k].human_share)).collect(),
            disturbance_rate: (0..n).map_while(dist).collect(),
            training_cost: (0..n).map(|k| at(k, &cum)).collect(),
            success: (0..n).map(|k| at(k, &|w, k| w[k].safe_success_rate)).collect(),
        });
    }
    Ok(out)
}

/// The run in `dir` trained to `m`'s budget (a run still training is left out of the
/// curves, which would otherwise end early).
fn finished(dir: &Path, m: &Method, opts: &Options) -> Result<bool, CliError> {
    Ok(super::job::trained_steps(dir)? >= opts.steps(m))
}

/// Figure 3's curves as Markdown (the last window's values) and an SVG of every curve.
pub fn curves_markdown(c: &[Curves], opts: &Options) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Figure 3: training curves\n");
    let _ = writeln!(
        s,
        "Per window of training steps, mean over the seeds found (of {:?}; the disturbance rate over those whose \
         windows record it); the plot is `curves.svg`. At the end of training:\n",
        opts.seeds
    );
    s.push_str(
        "| Method | Seeds | Takeover rate | Disturbance rate | Training cost | Success |\n|---|---|---|---|---|---|\n",
    );
    for m in c {
        let last = |v: &[Stat], d: usize| fmt_stat(&v.last().cloned(), d);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            m.label,
            m.status.cell(),
            last(&m.takeover_rate, 3),
            last(&m.disturbance_rate, 4),
            last(&m.training_cost, 1),
            last(&m.success, 2)
        );
    }
    s
}

/// Draw Figure 3 into `out` (SVG): four panels, a line per method (mean) and its band
/// (mean ± std).
pub fn draw_curves(c: &[Curves], out: &Path) -> Result<(), CliError> {
    use plotters::prelude::*;
    let colours = [RED, BLUE, GREEN, MAGENTA, BLACK];
    type Pick = fn(&Curves) -> &Vec<Stat>;
    let panels: [(&str, Pick); 4] = [
        ("takeover rate", |c| &c.takeover_rate),
        ("disturbance rate", |c| &c.disturbance_rate),
        ("training cost (safety violations)", |c| &c.training_cost),
        ("success rate of training episodes", |c| &c.success),
    ];
    let root = SVGBackend::new(out, (1200, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let x_max = c.iter().filter_map(|m| m.steps.last()).max().copied().unwrap_or(1).max(1) as f64;
    for (area, (title, pick)) in root.split_evenly((2, 2)).iter().zip(panels) {
        let hi = c.iter().flat_map(|m| pick(m).iter().map(|s| s.mean + s.std)).fold(0.0f64, f64::max).max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, 0.0..hi * 1.05)
            .map_err(|e| e.to_string())?;
        chart.configure_mesh().x_desc("environment steps").draw().map_err(|e| e.to_string())?;
        for (m, colour) in c.iter().zip(colours.iter().cycle()) {
            let v = pick(m);
            if v.is_empty() {
                continue;
            }
            let x: Vec<f64> = m.steps.iter().map(|&s| s as f64).collect();
            let mut band: Vec<(f64, f64)> = x.iter().zip(v).map(|(&x, s)| (x, s.mean + s.std)).collect();
            band.extend(x.iter().zip(v).rev().map(|(&x, s)| (x, (s.mean - s.std).max(0.0))));
            chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15)))).map_err(|e| e.to_string())?;
            let c = *colour;
            chart
                .draw_series(LineSeries::new(x.iter().copied().zip(v.iter().map(|s| s.mean)), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(m.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
        chart.configure_series_labels().border_style(BLACK).draw().map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Build `exp`'s outputs from the run directories under `opts` into its table
/// directory; returns the files written.
pub fn write(exp: Experiment, opts: &Options) -> Result<Vec<PathBuf>, CliError> {
    let dir = opts.table_dir(exp);
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: create: {e}", dir.display()))?;
    let put = |name: &str, text: String| -> Result<PathBuf, CliError> {
        let p = dir.join(name);
        rail_std::fsutil::write_atomic(&p, text.as_bytes()).map_err(|e| format!("cannot write {e}"))?;
        Ok(p)
    };
    let mut files = Vec::new();
    match exp {
        Experiment::Table1 => {
            let rows = table1(opts)?;
            files.push(put("table.md", table1_markdown(&rows, opts))?);
            files.push(put("table.json", json(&rows)?)?);
        }
        Experiment::Robustness => {
            let rows = robustness(opts)?;
            files.push(put("table.md", robustness_markdown(&rows, opts))?);
            files.push(put("table.json", json(&rows)?)?);
        }
        Experiment::Ablations => {
            let rows = ablations(opts)?;
            files.push(put("table.md", ablations_markdown(&rows, opts))?);
            files.push(put("table.json", json(&rows)?)?);
        }
        Experiment::Cues => {
            let rail = super::catalog::method("rail").expect("RAIL is in the catalogue");
            let seed = opts.seeds.first().copied().unwrap_or(0);
            let p = opts.run_dir(rail, seed).join(super::job::CUES_TRACE);
            let source = format!("RAIL, seed {seed}");
            let traces: Vec<super::cues::Trace> = if p.is_file() { read_json(&p)? } else { vec![] };
            let mut md = super::cues::markdown(&traces, &source);
            if traces.is_empty() {
                md.push_str("\nmissing: the run has not been traced yet\n");
            }
            files.push(put("table.md", md)?);
            files.push(put("cues.json", json(&traces)?)?);
            for tr in &traces {
                let svg = dir.join(format!("cues-{}.svg", tr.attack));
                super::cues::draw(tr, &svg)?;
                files.push(svg);
            }
        }
        Experiment::Curves => {
            let c = curves(opts)?;
            files.push(put("table.md", curves_markdown(&c, opts))?);
            files.push(put("curves.json", json(&c)?)?);
            if c.iter().any(|m| m.status.any()) {
                let p = dir.join("curves.svg");
                draw_curves(&c, &p)?;
                files.push(p);
            }
        }
    }
    Ok(files)
}

/// Copy `exp`'s outputs and the small files of its jobs' run directories (config,
/// the experiment's evaluations, training windows; not the checkpoints) into `results`:
/// `results/<experiment>/` and `results/runs/<run>/`. What a repository commits.
pub fn export(exp: Experiment, opts: &Options, jobs: &[super::Job], results: &Path) -> Result<Vec<PathBuf>, CliError> {
    let copy = |from: &Path, to: &Path| -> Result<(), CliError> {
        if let Some(d) = to.parent() {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: create: {e}", d.display()))?;
        }
        std::fs::copy(from, to).map_err(|e| format!("copy {} to {}: {e}", from.display(), to.display()))?;
        Ok(())
    };
    let mut out = Vec::new();
    let tables = opts.table_dir(exp);
    for entry in std::fs::read_dir(&tables).map_err(|e| format!("{}: {e}", tables.display()))? {
        let p = entry.map_err(|e| format!("{}: {e}", tables.display()))?.path();
        let to = results.join(exp.name()).join(p.file_name().expect("a directory entry has a name"));
        copy(&p, &to)?;
        out.push(to);
    }
    for j in jobs {
        let name = j.dir.file_name().expect("run directories have names");
        let mut files = vec!["config.json".to_string(), WINDOWS_FILE.to_string()];
        files.extend(j.evals.iter().map(|e| e.output.clone()));
        for f in files {
            let from = j.dir.join(&f);
            if from.is_file() {
                let to = results.join("runs").join(name).join(&f);
                copy(&from, &to)?;
                out.push(to);
            }
        }
    }
    Ok(out)
}

fn json<T: Serialize>(v: &T) -> Result<String, CliError> {
    Ok(serde_json::to_string_pretty(v)? + "\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_are_the_mean_and_population_deviation() {
        let s = Stat::of(vec![0.7, 0.8, 0.9]).unwrap();
        assert!((s.mean - 0.8).abs() < 1e-12);
        assert!((s.std - (0.02f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(vec![]), None);
        assert_eq!(fmt_stat(&Some(s), 2), "0.80 ± 0.08");
        assert_eq!(fmt_stat(&Stat::of(vec![0.5]), 2), "0.50", "one seed: no spread shown");
        assert_eq!(fmt_fig(&None, 2), "--");
    }

    #[test]
    fn an_empty_root_gives_every_row_missing_and_nothing_invented() {
        let opts = Options::new(std::env::temp_dir().join(format!("rail-tables-empty-{}", std::process::id())), true);
        let rows = table1(&opts).unwrap();
        assert_eq!(rows.len(), super::super::TABLE1.len() + 1, "RAIL has two rows");
        assert!(rows.iter().all(|r| r.tsr.is_none() && r.tsv_train.is_none()));
        let md = table1_markdown(&rows, &opts);
        assert!(md.contains("| RL | SAC-RS | missing: 1 seeds not run | - (2780.00 ± 970.00)"), "{md}");
        assert!(md.contains("| Offline RL | CQL | missing: no learner yet (issue 17) |"), "{md}");
        assert!(md.contains("| Risk-Aware HITL | RAIL (Ours) | missing: 1 seeds not run | - (29.07 ± 11.36)"), "{md}");
        let r = robustness(&opts).unwrap();
        assert!(robustness_markdown(&r, &opts)
            .contains("| HACO | missing: 1 seeds not run | - / - / - (0.58 / 0.90 / 0.75)"));
        let c = curves(&opts).unwrap();
        assert!(c.iter().all(|m| m.steps.is_empty()));
    }
}
