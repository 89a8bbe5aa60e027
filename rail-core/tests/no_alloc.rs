//! `step` and `feedback` perform zero heap allocations: a counting global allocator
//! watches a long run over clean and faulty inputs.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the thread under test counts: the test harness allocates on its own threads
    // (output capture, progress reports) at times of its choosing.
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

fn note_alloc() {
    if WATCHED.with(|w| w.get()) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note_alloc();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

use rail_core::{Action, CueInputs, Rail, RailConfig, StepInput, Threat};

#[test]
fn step_and_feedback_never_allocate() {
    let mut rail: Box<Rail> = Box::new(Rail::new(RailConfig::default()).unwrap());
    // Inputs prepared before counting.
    let mut inputs = Vec::with_capacity(2000);
    for i in 0..2000u32 {
        let f = i as f32;
        let mut cues = CueInputs::<72>::clear(12.0);
        cues.kappa_plan = 0.01 * libm::sinf(f * 0.01);
        cues.yaw_rate = if i % 300 < 40 { 1.2 } else { 0.1 };
        cues.threat = Some(Threat { gap: 40.0 - (i % 100) as f32 * 0.4, closing_speed: 6.0 });
        if i % 200 < 30 {
            cues.ranges[..12].fill(0.05);
        }
        if i % 97 == 0 {
            cues.speed = f32::NAN;
        }
        let action = if i % 131 == 0 { Action::new(f32::INFINITY, 0.0) } else { Action::new(0.1, 0.5) };
        let human = (i % 250 == 0).then_some(Action::new(0.0, -1.0));
        inputs.push((StepInput { cues, action, human }, i % 170 == 0));
    }
    let mut engaged = 0u32;
    // Self-check: the counter sees an allocation made on this thread.
    WATCHED.with(|w| w.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    drop(std::hint::black_box(vec![1u8; 16]));
    assert_eq!(ALLOCS.load(Ordering::SeqCst) - before, 1, "the counting allocator works");
    let before = ALLOCS.load(Ordering::SeqCst);
    for (inp, takeover) in &inputs {
        let out = rail.step(inp);
        engaged += out.audit.arm.is_some() as u32;
        rail.feedback(*takeover);
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    WATCHED.with(|w| w.set(false));
    assert_eq!(after - before, 0, "step/feedback allocated");
    assert!(engaged > 100, "the run exercised the shield path ({engaged} ticks)");
}
