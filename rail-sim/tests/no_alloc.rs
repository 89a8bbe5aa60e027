//! `DrivingEnv::step`, the cue inputs and the expert allocate nothing once warmed up.
//! (Its own test binary: the counting allocator must not see other tests' threads.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_does_not_allocate() {
    use rail_sim::{DrivingEnv, Env, SimConfig};
    // Both observation versions in one test: a second test would run on another thread
    // of this binary and be counted here.
    let v1 = SimConfig { traffic_density: 0.2, ..SimConfig::default() };
    for cfg in [v1.clone(), v1.with_obs_v2()] {
        let version = cfg.observation;
        let mut env = DrivingEnv::new(cfg).unwrap();
        let mut obs = vec![0.0f32; env.obs_dim()];
        env.reset(1000, &mut obs);
        // Warm up: buffers reach their working size.
        for _ in 0..50 {
            let a = env.expert_action();
            env.step(&[a.steer, a.accel], &mut obs);
        }
        let before = ALLOCS.load(Ordering::Relaxed);
        let mut steps = 0;
        for _ in 0..300 {
            let a = env.expert_action();
            let c = env.cue_inputs();
            assert!(c.speed >= 0.0);
            steps += 1;
            if env.step(&[a.steer, a.accel], &mut obs).done() {
                break;
            }
        }
        let after = ALLOCS.load(Ordering::Relaxed);
        assert!(steps > 100);
        assert_eq!(after - before, 0, "observation {version}: {} allocations in {steps} steps", after - before);
    }
}
