//! Top-down SVG rendering of a frame and of a whole episode (hand-written SVG, no
//! dependencies): road surface, lane lines (solid at road edges, dashed between lanes),
//! junction areas, objects, traffic, the ego, its LiDAR rays and its path coloured by
//! speed (blue slow, red fast).

use crate::collision::Obb;
use crate::driving::DrivingEnv;
use crate::geometry::Reference;
use crate::lidar::LIDAR_BEAMS;
use crate::map::Map;
use crate::math::V2;
use crate::objects::ObjectKind;
use core::fmt::Write;

/// One recorded ego sample: position and speed (m/s).
pub type PathSample = (V2, f64);

fn samples(r: &Reference, l: f64) -> Vec<V2> {
    let len = r.length();
    let n = match r {
        Reference::Line { .. } => 1,
        Reference::Arc { .. } => (len / 2.0).ceil().max(2.0) as usize,
    };
    (0..=n).map(|i| r.point(len * i as f64 / n as f64, l)).collect()
}

fn points(pts: &[V2]) -> String {
    let mut s = String::with_capacity(pts.len() * 16);
    for p in pts {
        let _ = write!(s, "{:.2},{:.2} ", p.x, -p.y);
    }
    s
}

fn poly(out: &mut String, pts: &[V2], style: &str) {
    let _ = writeln!(out, r#"<polygon points="{}" style="{style}"/>"#, points(pts));
}

fn obb_poly(out: &mut String, b: &Obb, style: &str) {
    poly(out, &b.corners(), style);
}

/// Colour for a speed fraction in [0, 1], blue to red.
fn speed_colour(f: f64) -> String {
    let f = f.clamp(0.0, 1.0);
    let hue = 240.0 * (1.0 - f);
    format!("hsl({hue:.0},90%,50%)")
}

fn header(out: &mut String, map: &Map, extra: &[V2]) {
    let (mut lo, mut hi) = map.bounds();
    for p in extra {
        lo = V2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = V2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let m = 10.0;
    let (w, h) = (hi.x - lo.x + 2.0 * m, hi.y - lo.y + 2.0 * m);
    let scale = (1600.0 / w.max(h)).max(1.0);
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.0}" height="{:.0}" viewBox="{:.2} {:.2} {:.2} {:.2}">"#,
        w * scale,
        h * scale,
        lo.x - m,
        -hi.y - m,
        w,
        h
    );
    let _ = writeln!(
        out,
        r##"<rect x="{:.2}" y="{:.2}" width="{w:.2}" height="{h:.2}" fill="#3c6e3c"/>"##,
        lo.x - m,
        -hi.y - m
    );
}

/// The road network: surfaces, junction areas, lane lines and the route's destination.
pub fn draw_map(out: &mut String, map: &Map) {
    for a in &map.areas {
        let b = Obb { center: a.pose.pos, axis: a.pose.dir(), half: a.half };
        obb_poly(out, &b, "fill:#555;stroke:none");
    }
    for lane in &map.lanes {
        let hw = 0.5 * lane.width;
        let mut pts = samples(&lane.geom, hw);
        let mut right = samples(&lane.geom, -hw);
        right.reverse();
        pts.extend(right);
        poly(out, &pts, "fill:#555;stroke:#555;stroke-width:0.1");
    }
    for lane in &map.lanes {
        let hw = 0.5 * lane.width;
        for (side, nb) in [(1.0, lane.left), (-1.0, lane.right)] {
            let style = if nb.is_some() {
                "fill:none;stroke:#ddd;stroke-width:0.15;stroke-dasharray:3,3"
            } else {
                "fill:none;stroke:#fff;stroke-width:0.2"
            };
            // Shared lines are drawn once, by the lane on their left.
            if nb.is_some() && side > 0.0 {
                continue;
            }
            let _ =
                writeln!(out, r#"<polyline points="{}" style="{style}"/>"#, points(&samples(&lane.geom, side * hw)));
        }
    }
    if let Some(&last) = map.route.roads.last() {
        let l0 = map.lane(map.roads[last as usize].lanes[0]);
        let p = l0.geom.end_pose().pos;
        let _ = writeln!(
            out,
            r#"<circle cx="{:.2}" cy="{:.2}" r="2.5" style="fill:none;stroke:#ff0;stroke-width:0.6"/>"#,
            p.x, -p.y
        );
    }
}

/// Objects, traffic, the ego and (optionally) its LiDAR rays.
pub fn draw_actors(out: &mut String, env: &DrivingEnv, lidar: bool) {
    for o in env.objects() {
        let style = match o.kind {
            ObjectKind::Cone => "fill:#ff7f00;stroke:none",
            ObjectKind::WarningTriangle => "fill:#e00;stroke:#fff;stroke-width:0.05",
            ObjectKind::Barrier => "fill:#ffd700;stroke:#000;stroke-width:0.1",
            ObjectKind::BrokenDownCar => "fill:#8b1a1a;stroke:#000;stroke-width:0.1",
        };
        obb_poly(out, &o.obb, style);
    }
    for v in env.traffic().iter().filter(|v| v.active) {
        let style = if v.dormant {
            "fill:#7ea7d8;stroke:#000;stroke-width:0.1"
        } else if v.slow {
            "fill:#8a2be2;stroke:#000;stroke-width:0.1"
        } else {
            "fill:#1f5fbf;stroke:#000;stroke-width:0.1"
        };
        obb_poly(out, &v.obb(), style);
    }
    let ego = env.ego();
    if lidar {
        let range = env.config().lidar_range_m();
        for (k, r) in env.scan().iter().enumerate().take(LIDAR_BEAMS) {
            let a = ego.pose.heading + 2.0 * core::f64::consts::PI * k as f64 / LIDAR_BEAMS as f64;
            let end = ego.pose.pos + V2::from_angle(a) * (*r as f64 * range);
            let style = if *r < 1.0 {
                "stroke:#f33;stroke-width:0.12"
            } else {
                "stroke:#fff;stroke-opacity:0.15;stroke-width:0.06"
            };
            let _ = writeln!(
                out,
                r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" style="{style}"/>"#,
                ego.pose.pos.x, -ego.pose.pos.y, end.x, -end.y
            );
        }
    }
    obb_poly(out, &ego.obb(env.params()), "fill:#2ecc40;stroke:#000;stroke-width:0.15");
}

/// The ego's path, each segment coloured by speed relative to `max_speed`.
pub fn draw_path(out: &mut String, path: &[PathSample], max_speed: f64) {
    for w in path.windows(2) {
        let (a, b) = (w[0].0, w[1].0);
        let _ = writeln!(
            out,
            r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" style="stroke:{};stroke-width:0.7;stroke-linecap:round"/>"#,
            a.x,
            -a.y,
            b.x,
            -b.y,
            speed_colour(w[0].1 / max_speed)
        );
    }
}

/// SVG of the current frame: map, objects, traffic, ego and LiDAR rays.
pub fn render_frame(env: &DrivingEnv) -> String {
    let mut out = String::new();
    header(&mut out, env.map(), &[]);
    draw_map(&mut out, env.map());
    draw_actors(&mut out, env, true);
    out.push_str("</svg>\n");
    out
}

/// SVG of a whole episode: the map, the ego's path coloured by speed, and the final
/// frame (actors and LiDAR) on top.
pub fn render_episode(env: &DrivingEnv, path: &[PathSample]) -> String {
    let mut out = String::new();
    let pts: Vec<V2> = path.iter().map(|p| p.0).collect();
    header(&mut out, env.map(), &pts);
    draw_map(&mut out, env.map());
    draw_path(&mut out, path, env.config().ego_max_speed_kmh / 3.6);
    draw_actors(&mut out, env, true);
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, SimConfig, OBS_DIM};

    #[test]
    fn frame_and_episode_are_well_formed_svg() {
        let mut env = DrivingEnv::new(SimConfig::default()).unwrap();
        let mut obs = vec![0.0; OBS_DIM];
        env.reset(3, &mut obs);
        let mut path = Vec::new();
        for _ in 0..30 {
            let a = env.expert_action();
            env.step(&[a.steer, a.accel], &mut obs);
            path.push((env.ego().pose.pos, env.ego().speed));
        }
        let f = render_frame(&env);
        assert!(f.starts_with("<svg") && f.trim_end().ends_with("</svg>"));
        assert!(f.matches("<line").count() >= LIDAR_BEAMS);
        let e = render_episode(&env, &path);
        assert!(e.matches("stroke-linecap:round").count() == path.len() - 1);
        assert_eq!(speed_colour(0.0), "hsl(240,90%,50%)");
        assert_eq!(speed_colour(1.0), "hsl(0,90%,50%)");
    }
}
