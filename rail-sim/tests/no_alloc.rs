//! `DrivingEnv::step`, the cue inputs and the expert allocate nothing once warmed up.
//! (Its own test binary, and only the test's own thread is counted: the test harness's
//! main thread may allocate while it waits, more so on a loaded machine.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Const-initialised and without a destructor: reading it never allocates.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.with(Cell::get) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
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
        COUNTED.with(|c| c.set(true));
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
        COUNTED.with(|c| c.set(false));
        assert!(steps > 100);
        assert_eq!(after - before, 0, "observation {version}: {} allocations in {steps} steps", after - before);
    }
}
