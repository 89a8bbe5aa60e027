//! The v1 observation is bit-identical to the one recorded before observation v2 existed:
//! old runs (configs without an `observation` key) see exactly what they were trained on.
//!
//! The scenes have no traffic and the ego follows fixed actions or is placed by hand, so
//! the recorded hashes depend on the map, the objects, the ego model and the observation
//! alone, not on the traffic model or the expert (which may change without changing v1).

use rail_sim::math::Pose;
use rail_sim::{DrivingEnv, Env, SimConfig, OBS_DIM};

struct Fnv(u64);

impl Fnv {
    fn eat(&mut self, xs: &[f32]) {
        for x in xs {
            for b in x.to_bits().to_le_bytes() {
                self.0 ^= b as u64;
                self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
}

fn config() -> SimConfig {
    SimConfig { traffic_density: 0.0, ..SimConfig::default() }
}

/// Hash of the observation and scan with the ego placed at a quarter, half and three
/// quarters of every lane of every route road, 8 m/s, heading along the lane.
fn placed_hash(seed: u64) -> u64 {
    let mut env = DrivingEnv::new(config()).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    env.reset(seed, &mut obs);
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    let map = env.map().clone();
    for &r in &map.route.roads {
        for &lane in &map.roads[r as usize].lanes {
            let g = &map.lane(lane).geom;
            for f in [0.25, 0.5, 0.75] {
                let s = f * map.lane(lane).length();
                env.set_ego(Pose { pos: g.point(s, 0.3), heading: g.heading(s) + 0.05 }, 8.0);
                env.write_observation(&mut obs);
                h.eat(&obs);
                h.eat(env.scan());
            }
        }
    }
    h.0
}

/// Hash of a drive of at most 200 steps with a fixed action sequence, four entries at
/// step 10 and the steps driven.
fn drive_hash(seed: u64) -> (u64, [f32; 4], u32) {
    let mut env = DrivingEnv::new(config()).unwrap();
    let mut obs = vec![0.0f32; OBS_DIM];
    env.reset(seed, &mut obs);
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    let mut probe = [0.0f32; 4];
    let mut steps = 0;
    for t in 0..200 {
        steps += 1;
        h.eat(&obs);
        if t == 10 {
            probe = [obs[3], obs[9], obs[20], obs[23]];
        }
        let steer = 0.15 * libm::sinf(t as f32 / 12.0);
        let out = env.step(&[steer, 0.4], &mut obs);
        h.eat(&[out.reward]);
        if out.done() {
            break;
        }
    }
    (h.0, probe, steps)
}

#[test]
fn v1_observation_is_bit_identical_to_the_recorded_one() {
    let placed: Vec<u64> = (1000..1004).map(placed_hash).collect();
    let (d, p, n) = drive_hash(1001);
    println!("placed {placed:#018x?} drive {d:#018x} {p:?} {n}");
    assert_eq!(placed, [0xfb6f_de84_e49c_a8f9, 0x6c83_c486_5aa9_bf28, 0xab11_42be_d690_087a, 0x6082_7f2c_0fd6_5e2d]);
    assert_eq!((d, n), (0x45b2_b313_1733_217b, 38));
    assert_eq!(p, [0.045, 0.922_418_4, 0.0, 1.0]);
}
