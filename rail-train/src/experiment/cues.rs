//! Figure 4: the cues, the IRS, the authority and the chosen shield over one attacked
//! episode, from a trained RAIL run (the first seed's Table I run): the deterministic
//! policy behind RAIL's layer with the simulated human, on the first test scene, once
//! under CAN injection and once under LiDAR spoofing.

use crate::cli::eval::{choose_checkpoint, CheckpointChoice};
use crate::cli::CliError;
use crate::eval::GreedyActor;
use crate::rail_loop::{build_world, parse_attack};
use crate::run_dir::RunDir;
use rail_core::Rail;
use rail_sim::Scenes;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The attacks Figure 4 traces.
pub const ATTACKS: [&str; 2] = ["can", "spoof"];

/// One tick of a traced episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceTick {
    /// Tick of the episode.
    pub t: u32,
    /// Cue risks: curvature, TTC, OOD.
    pub cues: [f32; 3],
    /// The Intrusion Risk Score.
    pub irs: f32,
    /// The blending authority.
    pub alpha: f32,
    /// The chosen shield (index into the standard set: steering guard, brake bias,
    /// speed cap) while the layer acts, and its gain.
    pub shield: Option<(u8, f32)>,
    /// An attack burst is active.
    pub burst: bool,
    /// The human drives.
    pub takeover: bool,
    /// Speed, m/s.
    pub speed: f32,
}

/// One traced episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// The attack.
    pub attack: String,
    /// The scene's seed.
    pub scene: u64,
    /// How it ended: arrived, crash_vehicle, crash_object, out_of_road or timeout.
    pub end: String,
    /// Every tick.
    pub ticks: Vec<TraceTick>,
}

/// Trace the first test scene under each of [`ATTACKS`] with the best validation
/// checkpoint of the run in `dir` (`val_scenes` validation scenes), and write the traces
/// to `output` in the run directory.
pub fn trace_run(dir: &Path, val_scenes: u64, output: &str) -> Result<Vec<Trace>, CliError> {
    let run = RunDir::open(dir)?;
    let cfg = run.read_config()?;
    let rail_cfg = cfg.rail_config()?;
    let (ck, _) = choose_checkpoint(&run, &CheckpointChoice::BestVal(val_scenes), &rail_cfg, true)?;
    let sac = RunDir::load_learner::<crate::algo::Sac>(&ck)?;
    let mut rail = Rail::new(rail_cfg).map_err(|e| format!("rail-core config: {e:?}"))?;
    rail.restore_state(RunDir::load_rail_state(&ck)?).map_err(|e| format!("{}: {e}", ck.display()))?;
    let scene = Scenes::test().seed(0);
    let mut traces = Vec::new();
    for attack in ATTACKS {
        let mut world = build_world(&cfg, rail.clone(), true, parse_attack(attack)?, 1000)?;
        let mut pi = GreedyActor::new(sac.policy_net());
        let (mut obs, mut next) = (vec![0.0f32; cfg.sim.obs_dim()], vec![0.0f32; cfg.sim.obs_dim()]);
        world.reset(scene, &mut obs);
        let mut ticks = Vec::new();
        let end = loop {
            let tick = world.tick(pi.act(&obs), &mut next);
            let a = &tick.audit;
            let arms = &cfg.layer.bandit.arms;
            let shield = a
                .arm
                .filter(|_| a.alpha > 0.0)
                .and_then(|k| arms.get(usize::from(k)))
                .map(|arm| (arm.shield, arm.gain));
            ticks.push(TraceTick {
                t: tick.t,
                cues: a.cues,
                irs: a.irs,
                alpha: a.alpha,
                shield,
                burst: tick.burst,
                takeover: tick.human.takeover,
                speed: tick.outcome.info.speed,
            });
            std::mem::swap(&mut obs, &mut next);
            if tick.outcome.done() {
                break tick.outcome.info.end_name();
            }
        };
        traces.push(Trace { attack: attack.into(), scene, end: end.into(), ticks });
    }
    run.write_json(output, &traces)?;
    Ok(traces)
}

/// Per attack: ticks, burst ticks, mean IRS and authority inside and outside the
/// bursts, ticks with each shield, takeover ticks and the end.
pub fn markdown(traces: &[Trace], source: &str) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# Figure 4: cues, IRS, authority and shield over one attacked episode\n\n");
    let _ = writeln!(
        s,
        "{source}, the first test scene, the policy behind RAIL's layer with the simulated human; the plots are \
         `cues-can.svg` and `cues-spoof.svg`.\n"
    );
    s.push_str("| Attack | Ticks | Burst ticks | IRS in / out of bursts | Authority in / out | Ticks per shield (steer, brake, speed cap) | Takeover ticks | End |\n|---|---|---|---|---|---|---|---|\n");
    for tr in traces {
        let mean = |burst: bool, f: fn(&TraceTick) -> f32| {
            let v: Vec<f32> = tr.ticks.iter().filter(|t| t.burst == burst).map(f).collect();
            if v.is_empty() {
                "-".to_string()
            } else {
                format!("{:.3}", v.iter().sum::<f32>() / v.len() as f32)
            }
        };
        let per = |k: u8| tr.ticks.iter().filter(|t| t.shield.is_some_and(|(s, _)| s == k)).count();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} / {} | {} / {} | {}, {}, {} | {} | {} |",
            tr.attack,
            tr.ticks.len(),
            tr.ticks.iter().filter(|t| t.burst).count(),
            mean(true, |t| t.irs),
            mean(false, |t| t.irs),
            mean(true, |t| t.alpha),
            mean(false, |t| t.alpha),
            per(0),
            per(1),
            per(2),
            tr.ticks.iter().filter(|t| t.takeover).count(),
            tr.end
        );
    }
    s
}

/// Draw one trace into `out` (SVG): the three cues, the IRS and the authority, and the
/// chosen shield, with the attack's bursts shaded.
pub fn draw(tr: &Trace, out: &Path) -> Result<(), CliError> {
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let root = SVGBackend::new(out, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let n = tr.ticks.len().max(1) as f64;
    let panels = root.split_evenly((3, 1));
    type Series<'a> = Vec<(&'a str, RGBColor, Box<dyn Fn(&TraceTick) -> f64>)>;
    let specs: [(&str, f64, Series); 3] = [
        (
            "cue risks",
            1.0,
            vec![
                ("curvature", BLUE, Box::new(|t: &TraceTick| f64::from(t.cues[0]))),
                ("TTC", RED, Box::new(|t: &TraceTick| f64::from(t.cues[1]))),
                ("OOD", GREEN, Box::new(|t: &TraceTick| f64::from(t.cues[2]))),
            ],
        ),
        (
            "IRS and authority",
            1.0,
            vec![
                ("IRS", MAGENTA, Box::new(|t: &TraceTick| f64::from(t.irs))),
                ("authority", BLACK, Box::new(|t: &TraceTick| f64::from(t.alpha))),
            ],
        ),
        (
            "shield (0 none, 1 steering guard, 2 brake bias, 3 speed cap) and takeover",
            3.5,
            vec![
                ("shield", BLUE, Box::new(|t: &TraceTick| t.shield.map_or(0.0, |(s, _)| f64::from(s) + 1.0))),
                ("takeover", RED, Box::new(|t: &TraceTick| if t.takeover { 3.3 } else { -1.0 })),
            ],
        ),
    ];
    for (area, (title, hi, series)) in panels.iter().zip(specs) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{} ({}): {title}", tr.attack, tr.end), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(25)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..n, 0.0..hi)
            .map_err(|x| e(&x))?;
        chart.configure_mesh().x_desc("tick").draw().map_err(|x| e(&x))?;
        let bursts = tr.ticks.iter().enumerate().filter(|(_, t)| t.burst);
        chart
            .draw_series(
                bursts.map(|(i, _)| Rectangle::new([(i as f64, 0.0), (i as f64 + 1.0, hi)], YELLOW.mix(0.25).filled())),
            )
            .map_err(|x| e(&x))?;
        for (name, colour, f) in series {
            let pts = tr.ticks.iter().enumerate().map(|(i, t)| (i as f64, f(t))).filter(|p| p.1 >= 0.0);
            chart
                .draw_series(pts.map(|p| Circle::new(p, 1, colour.filled())))
                .map_err(|x| e(&x))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart.configure_series_labels().border_style(BLACK).draw().map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
