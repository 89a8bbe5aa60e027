//! `rail report RUN`: the training curves of a run, per diagnostics window
//! (`windows.jsonl`), drawn with plotters into `report.svg`: the human's share of ticks,
//! safety violations, the training episodes' arrival and safe-success rates, their mean
//! return, the policy's standard deviation per channel and the distance of its mean
//! action from the expert's.

use super::CliError;
use crate::metrics::WindowReport;
use crate::run_dir::{RunDir, WINDOWS_FILE};
use clap::Args;
use plotters::prelude::*;
use std::path::PathBuf;

/// Options of `rail report`.
#[derive(Debug, Clone, Args)]
pub struct ReportArgs {
    /// The run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Output file (default: `report.svg` in the run directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The windows of a run, in order; an unreadable line is an error naming its number.
pub fn read_windows(dir: &RunDir) -> Result<Vec<WindowReport>, CliError> {
    let p = dir.file(WINDOWS_FILE);
    let s = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    s.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| format!("{} line {}: {e}", p.display(), i + 1).into()))
        .collect()
}

/// One panel: a title and its series `(name, colour, y per window)`.
type Panel<'a> = (&'a str, Vec<(&'a str, RGBColor, Vec<f64>)>);

/// Draw the curves of `windows` into the SVG file `out`.
pub fn draw(windows: &[WindowReport], out: &std::path::Path) -> Result<(), CliError> {
    if windows.is_empty() {
        return Err("no training windows to draw".into());
    }
    let x: Vec<f64> = windows.iter().map(|w| w.end_step as f64).collect();
    let col = |f: fn(&WindowReport) -> f64| windows.iter().map(f).collect::<Vec<_>>();
    let panels: Vec<Panel> = vec![
        ("human share of ticks", vec![("share", RED, col(|w| w.human_share))]),
        ("safety violations per window", vec![("ticks", BLACK, col(|w| w.safety_violations as f64))]),
        (
            "training episodes",
            vec![("arrival", BLUE, col(|w| w.arrival_rate)), ("safe success", GREEN, col(|w| w.safe_success_rate))],
        ),
        ("mean episode return", vec![("return", MAGENTA, col(|w| w.mean_return))]),
        ("policy std", vec![("steer", BLUE, col(|w| w.policy_std[0])), ("accel", RED, col(|w| w.policy_std[1]))]),
        (
            "|mean action - expert|",
            vec![("steer", BLUE, col(|w| w.expert_gap[0])), ("accel", RED, col(|w| w.expert_gap[1]))],
        ),
    ];
    let root = SVGBackend::new(out, (1200, 1100)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((3, 2));
    let x_max = x.last().copied().unwrap_or(1.0).max(1.0);
    for (area, (title, series)) in areas.iter().zip(&panels) {
        let ys = series.iter().flat_map(|s| s.2.iter().copied()).filter(|v| v.is_finite());
        let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo.is_finite() { (lo.min(0.0), if hi > lo { hi } else { lo + 1.0 }) } else { (0.0, 1.0) };
        let mut chart = ChartBuilder::on(area)
            .caption(*title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, lo..hi * 1.05)
            .map_err(|e| e.to_string())?;
        chart.configure_mesh().x_desc("environment steps").draw().map_err(|e| e.to_string())?;
        for (name, colour, y) in series {
            let c = *colour;
            chart
                .draw_series(LineSeries::new(x.iter().copied().zip(y.iter().copied()), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
        chart.configure_series_labels().border_style(BLACK).draw().map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// `rail report`.
pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    let dir = RunDir::open(&args.run)?;
    let windows = read_windows(&dir)?;
    let out = args.out.clone().unwrap_or_else(|| dir.file("report.svg"));
    draw(&windows, &out)?;
    let last = windows.last().expect("draw refuses an empty run");
    println!(
        "{} windows to step {}: human share {:.3} -> {:.3}; written {}",
        windows.len(),
        last.end_step,
        windows[0].human_share,
        last.human_share,
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_every_panel_and_refuses_an_empty_run() {
        let w = |k: u64| WindowReport {
            end_step: 1000 * k,
            steps: 1000,
            human_share: 0.5 / k as f64,
            safety_violations: 3 - k.min(3),
            episodes: 2,
            arrival_rate: 0.5,
            safe_success_rate: 0.25 * k as f64,
            mean_return: 100.0 * k as f64,
            policy_std: [0.5, 0.4],
            expert_gap: [0.2, 0.1],
            ..WindowReport::default()
        };
        let dir = std::env::temp_dir().join(format!("rail-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("r.svg");
        draw(&[w(1), w(2), w(3)], &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        for title in ["human share of ticks", "safety violations", "training episodes", "policy std", "expert"] {
            assert!(svg.contains(title), "panel `{title}` missing");
        }
        assert!(svg.matches("<polyline").count() >= 9, "one line per series");
        assert!(draw(&[], &out).unwrap_err().to_string().contains("no training windows"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
