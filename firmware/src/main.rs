//! rail-core on a microcontroller: runs `Rail` over the rail-stream input and prints
//! every tick's bit-pattern line over semihosting, then the measured budgets as `#`
//! lines, and exits with status 0 (1 on an internal error or panic).
//!
//! Budgets:
//! - instructions per `step` and per `feedback`: SysTick on the processor clock under
//!   QEMU `-icount shift=0` (one instruction = 1 ns of guest time; the MPS2 boards clock
//!   SysTick at 25 MHz, so one SysTick count = 40 instructions). The factor and the
//!   measuring overhead are calibrated at boot against a loop of known length.
//! - RAM: `.data` + `.bss` from the linker symbols, plus the stack high-water mark:
//!   the free stack is painted with a pattern at boot and scanned after the run.
//! - flash: `.vector_table` + `.text` + `.rodata` (+ the `.data` load image).
#![no_std]
#![no_main]

use core::fmt::Write;
use core::mem::MaybeUninit;
use core::panic::PanicInfo;
use core::ptr::addr_of;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio};
use rail_core::{ConfigError, Rail};

#[cfg(feature = "profile")]
mod variants;

/// Painted into the free stack at boot; a word that still holds it was never used.
const PAINT: u32 = 0xdead_beef;
/// SysTick is a 24-bit down-counter.
const SYST_MASK: u32 = 0x00ff_ffff;
/// Iterations of the calibration loop (2 instructions each).
const CALIB_ITERS: u32 = 20_000;

extern "C" {
    // cortex-m-rt's linker script symbols.
    static _stack_start: u32;
    static __sheap: u32;
    static __stext: u32;
    static __etext: u32;
    static __srodata: u32;
    static __erodata: u32;
    static __sdata: u32;
    static __edata: u32;
    static __sbss: u32;
    static __ebss: u32;
}

fn sym(s: &u32) -> usize {
    s as *const u32 as usize
}

/// Paint every word from the end of static RAM up to `margin` bytes below the current
/// stack pointer.
#[inline(never)]
fn paint_stack(margin: usize) {
    let lo = sym(unsafe { &*addr_of!(__sheap) });
    let sp = cortex_m::register::msp::read() as usize;
    let mut p = lo;
    while p + 4 <= sp - margin {
        // SAFETY: [__sheap, sp - margin) is RAM that lies below every live stack frame
        // (the stack grows down from _stack_start) and above every static; nothing
        // references it, so overwriting it is unobservable.
        unsafe { core::ptr::write_volatile(p as *mut u32, PAINT) };
        p += 4;
    }
}

/// Bytes of stack ever used: from the top of the stack down to the lowest word that no
/// longer holds the paint.
#[inline(never)]
fn stack_high_water() -> usize {
    let lo = sym(unsafe { &*addr_of!(__sheap) });
    let top = sym(unsafe { &*addr_of!(_stack_start) });
    let mut p = lo;
    // SAFETY: reads of RAM between the statics and the stack top, word-aligned.
    while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == PAINT {
        p += 4;
    }
    top - p
}

/// A loop of exactly `2 * n` instructions (`subs` + `bne`), to calibrate SysTick.
#[inline(never)]
fn known_loop(n: u32) {
    // SAFETY: register-only arithmetic; no memory, no stack.
    unsafe {
        core::arch::asm!(
            "2:",
            "subs {0}, {0}, #1",
            "bne 2b",
            inout(reg) n => _,
            options(nomem, nostack),
        );
    }
}

#[inline(always)]
fn now() -> u32 {
    SYST::get_current()
}

/// Elapsed SysTick counts between two readings of the down-counter.
#[inline(always)]
fn elapsed(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & SYST_MASK
}

struct Out(hio::HostStream);

impl Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        self.0.write_all(s.as_bytes()).map_err(|_| core::fmt::Error)
    }
}

fn fail(out: &mut Out, what: &dyn core::fmt::Display) -> ! {
    let _ = writeln!(out, "# error: {what}");
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Build the controller in `slot` with the stream's configuration, in place.
#[inline(never)]
fn build(slot: &'static mut MaybeUninit<Rail>) -> Result<&'static mut Rail, ConfigError> {
    // Straight into the slot, then configured in place: no copy of the 20.7 KB model on
    // the stack (`Rail::new(rail_stream::config()?)` would make several).
    let rail = Rail::default_in(slot)?;
    rail.reconfigure(rail_stream::configure)?;
    Ok(rail)
}

#[entry]
fn main() -> ! {
    paint_stack(256);
    let Ok(host) = hio::hstdout() else {
        debug::exit(debug::EXIT_FAILURE);
        #[allow(clippy::empty_loop)]
        loop {}
    };
    let mut out = Out(host);
    let Some(mut cp) = cortex_m::Peripherals::take() else { fail(&mut out, &"peripherals taken twice") };
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(SYST_MASK);
    cp.SYST.clear_current();
    cp.SYST.enable_counter();

    // Calibration: the cost of a bare measurement, and counts per instruction.
    let t0 = now();
    let t1 = now();
    let overhead = elapsed(t0, t1);
    let t0 = now();
    known_loop(core::hint::black_box(CALIB_ITERS));
    let t1 = now();
    let calib = elapsed(t0, t1).saturating_sub(overhead);
    // Instructions per SysTick count (40 on QEMU's MPS2 at 25 MHz with shift=0).
    let ipc = (2 * CALIB_ITERS + calib / 2).checked_div(calib).unwrap_or(0);

    let _ = writeln!(out, "{}", rail_stream::HEADER);

    // The controller (about 23 KB, most of it the 72 x 72 whitening matrix) lives in a
    // static; it is built in its own stack frame, which is gone before the loop starts.
    let Some(slot) = cortex_m::singleton!(: MaybeUninit<Rail> = MaybeUninit::uninit()) else {
        fail(&mut out, &"controller allocated twice")
    };
    let t0 = now();
    let rail = match build(slot) {
        Ok(r) => r,
        Err(e) => fail(&mut out, &e),
    };
    let init = elapsed(t0, now()).saturating_sub(overhead);
    // Construction moves the ~22 KB configuration by value several times; the loop
    // itself needs far less. Take the construction's peak, then repaint for the loop's.
    let stack_init = stack_high_water();
    paint_stack(256);

    let (mut step_worst, mut step_worst_tick, mut step_total) = (0u32, 0usize, 0u64);
    let (mut fb_worst, mut fb_total) = (0u32, 0u64);
    for i in 0..rail_stream::LEN {
        let (input, takeover) = rail_stream::tick(i);
        let input = core::hint::black_box(input);
        let t0 = now();
        let step = rail.step(&input);
        let t1 = now();
        let fb = rail.feedback(core::hint::black_box(takeover));
        let t2 = now();
        let step = core::hint::black_box(step);
        let ds = elapsed(t0, t1).saturating_sub(overhead);
        let df = elapsed(t1, t2).saturating_sub(overhead);
        if ds > step_worst {
            step_worst = ds;
            step_worst_tick = i;
        }
        fb_worst = fb_worst.max(df);
        step_total += u64::from(ds);
        fb_total += u64::from(df);

        let line = match rail_stream::line(&step, &fb) {
            Ok(l) => l,
            Err(_) => fail(&mut out, &"line buffer overflow"),
        };
        let _ = out.write_str(&line);
        let _ = out.write_str("\n");
    }

    // Measured before `profile`, whose scratch matrices live on the stack.
    let stack_loop = stack_high_water();
    let stack = stack_init.max(stack_loop);

    #[cfg(feature = "profile")]
    profile(&mut out, rail, overhead, ipc);

    let (text, rodata, data, bss, vectors) = unsafe {
        (
            sym(&*addr_of!(__etext)) - sym(&*addr_of!(__stext)),
            sym(&*addr_of!(__erodata)) - sym(&*addr_of!(__srodata)),
            sym(&*addr_of!(__edata)) - sym(&*addr_of!(__sdata)),
            sym(&*addr_of!(__ebss)) - sym(&*addr_of!(__sbss)),
            sym(&*addr_of!(__stext)),
        )
    };
    let len = rail_stream::LEN as u64;
    let ipc64 = u64::from(ipc);
    let _ = writeln!(
        out,
        "# icount step: worst {} insns (tick {}), mean {} insns; feedback: worst {} insns, mean {} insns; \
         init {} insns; resolution {} insns/SysTick count, overhead {} counts",
        u64::from(step_worst) * ipc64,
        step_worst_tick + 1,
        step_total * ipc64 / len,
        u64::from(fb_worst) * ipc64,
        fb_total * ipc64 / len,
        u64::from(init) * ipc64,
        ipc,
        overhead,
    );
    let _ = writeln!(
        out,
        "# memory: flash {} B (.vector_table {} + .text {} + .rodata {} + .data image {}); \
         RAM {} B (.data {} + .bss {} + stack high-water {}: construction {}, control loop {}); \
         size_of::<Rail>() = {} B",
        vectors + text + rodata + data,
        vectors,
        text,
        rodata,
        data,
        data + bss + stack,
        data,
        bss,
        stack,
        stack_init,
        stack_loop,
        core::mem::size_of::<Rail>(),
    );
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Time the pieces of `step` one by one, and variants of the OOD product (see
/// `variants`), and print them as `#` lines. Runs after the stack high-water mark was
/// taken: its scratch copies of the whitening factor (3 x 20.7 KB) live on its own frame.
#[cfg(feature = "profile")]
#[inline(never)]
fn profile(out: &mut Out, rail: &Rail, overhead: u32, ipc: u32) {
    let cfg = rail.config();
    let scan = core::hint::black_box(rail_stream::tick(230).0);
    let measure = |f: &mut dyn FnMut()| -> u64 {
        let t0 = now();
        f();
        u64::from(elapsed(t0, now()).saturating_sub(overhead)) * u64::from(ipc)
    };
    let mut w = [[0.0f32; rail_stream::N]; rail_stream::N];
    rail_stream::fill_whitening(&mut w);
    let mut cols = [[0.0f32; rail_stream::N]; rail_stream::N];
    for (i, row) in w.iter().enumerate() {
        for (j, x) in row.iter().enumerate() {
            cols[j][i] = *x;
        }
    }
    let w = core::hint::black_box(&w);
    let cols = core::hint::black_box(&cols);
    let p_ood = measure(&mut || {
        core::hint::black_box(cfg.ood.evaluate(core::hint::black_box(&scan.cues.ranges)));
    });
    let row = &w[rail_stream::N - 1];
    let p_dot = measure(&mut || {
        core::hint::black_box(rail_core::math::dot(core::hint::black_box(row), &scan.cues.ranges));
    });
    let p_curv = measure(&mut || {
        let c = &scan.cues;
        core::hint::black_box(cfg.curvature.evaluate(c.kappa_plan, c.yaw_rate, c.speed));
    });
    let p_ttc = measure(&mut || {
        core::hint::black_box(
            cfg.ttc.evaluate(core::hint::black_box(Some(&rail_core::Threat { gap: 5.0, closing_speed: 8.0 }))),
        );
    });
    let mut bandit = *rail.state().bandit();
    let ctx = core::hint::black_box([0.2f32, 0.5, 0.9]);
    let p_scores = measure(&mut || {
        core::hint::black_box(bandit.scores(&ctx));
    });
    let z = bandit.scores(&ctx);
    let p_sample = measure(&mut || {
        core::hint::black_box(bandit.sample(core::hint::black_box(&z)));
    });
    let e: [f32; rail_stream::N] = core::array::from_fn(|j| scan.cues.ranges[j] - cfg.ood.mean()[j]);
    let e = core::hint::black_box(e);
    let v_core = measure(&mut || {
        core::hint::black_box(variants::core_rows(w, &e));
    });
    let v_serial = measure(&mut || {
        core::hint::black_box(variants::serial_rows(w, &e));
    });
    let v_four = measure(&mut || {
        core::hint::black_box(variants::four_rows(w, &e));
    });
    let mut packed = [0.0f32; rail_stream::N * (rail_stream::N + 1) / 2];
    let mut k = 0;
    for (i, row) in w.iter().enumerate() {
        for x in &row[..=i] {
            packed[k] = *x;
            k += 1;
        }
    }
    let v_packed = measure(&mut || {
        core::hint::black_box(variants::packed_rows(core::hint::black_box(&packed[..]), &e));
    });
    let v_pad4 = measure(&mut || {
        core::hint::black_box(variants::padded_rows::<{ rail_stream::N }, 4>(w, &e));
    });
    let v_pad8 = measure(&mut || {
        core::hint::black_box(variants::padded_rows::<{ rail_stream::N }, 8>(w, &e));
    });
    let v_blk16 = measure(&mut || {
        core::hint::black_box(variants::blocked_axpy::<{ rail_stream::N }, 16>(cols, &e));
    });
    let v_blk8 = measure(&mut || {
        core::hint::black_box(variants::blocked_axpy::<{ rail_stream::N }, 8>(cols, &e));
    });
    let same = variants::axpy_y(cols, &e).map(f32::to_bits)
        == variants::blocked_axpy_y::<{ rail_stream::N }, 16>(cols, &e).map(f32::to_bits);
    let v_axpy = measure(&mut || {
        core::hint::black_box(variants::axpy_columns(cols, &e));
    });
    let _ = writeln!(
        out,
        "# variants of |W e|^2 (insns): rail-core rows {v_core}; serial rows {v_serial}; 4 partial sums {v_four}; \
         4 partial sums, packed triangle {v_packed}; axpy over columns {v_axpy}; rows padded to 4 {v_pad4}, to 8 {v_pad8}; register-blocked axpy, 16 rows {v_blk16}, 8 rows {v_blk8} (y bit-identical to axpy: {same})"
    );
    let _ = writeln!(
        out,
        "# profile (insns): ood.evaluate {p_ood} (one 72-long dot {p_dot}); curvature {p_curv}; ttc {p_ttc}; \
         bandit scores {p_scores}, sample {p_sample}"
    );
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    if let Ok(host) = hio::hstdout() {
        let _ = writeln!(Out(host), "# panic: {info}");
    }
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}
