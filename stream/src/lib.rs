//! # rail-stream
//!
//! The fixed, deterministic synthetic input stream that the firmware image
//! (`firmware/`), the host example (`examples/firmware_loop.rs`) and the C test
//! (`rail-ffi/tests/c/stream_test.c`) all run through [`Rail`](rail_core::Rail), so that
//! their outputs can be diffed bit for bit.
//!
//! The stream is *open loop*: a pure function of the tick index ([`tick`]), never of the
//! controller's outputs, so every platform sees exactly the same inputs. It is
//! [`LEN`] = 480 ticks at 10 Hz (48 s) in eight segments ([`Segment`]):
//!
//! | ticks     | segment            | what happens                                               |
//! |-----------|--------------------|------------------------------------------------------------|
//! | 0-59      | nominal            | gentle S-curves at 10 m/s, clean LiDAR corridor            |
//! | 60-129    | curvature fault    | a steering bias: yaw rate disagrees with the plan          |
//! | 130-199   | TTC collapse       | slower car ahead, gap 45 m -> 2 m; the human brakes        |
//! | 200-269   | LiDAR shift        | the 12-beam forward sector reads short ranges (spoofing)   |
//! | 270-319   | sensor faults      | NaN/inf/out-of-range yaw, speed, curvature, ranges, threat |
//! | 320-369   | action faults      | non-finite (incl. signalling/negative NaN) and out-of-range policy actions |
//! | 370-429   | takeovers          | steering bias again; the human corrects (incl. bad human inputs) |
//! | 430-479   | combined           | bias + LiDAR shift + closing car, then recovery            |
//!
//! Pseudo-noise comes from an integer hash of `(tick, channel)`, and every
//! transcendental function from libm, so the inputs are bit-identical on every target.
//!
//! [`config`] builds the controller configuration used with the stream, including a
//! calibrated-looking OOD model computed in code (calibration files do not exist on a
//! microcontroller). [`write_line`] renders one tick's output as a line of hex bit
//! patterns, identical on host, firmware and (re-implemented in C) the C test.
//!
//! ```
//! use rail_core::Rail;
//! let mut rail: Rail = Rail::new(rail_stream::config().unwrap()).unwrap();
//! let mut lines = 0;
//! for i in 0..rail_stream::LEN {
//!     let (input, takeover) = rail_stream::tick(i);
//!     let out = rail.step(&input);
//!     let fb = rail.feedback(takeover);
//!     let line = rail_stream::line(&out, &fb).unwrap();
//!     assert!(line.starts_with(&format!("{:04} ", i + 1)));
//!     lines += 1;
//! }
//! assert_eq!(lines, 480);
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

use core::f32::consts::PI;
use core::fmt::{self, Write};
use rail_core::{
    Action, AuthorityMap, BanditConfig, ConfigError, CueInputs, CurvatureCue, FeedbackReport, OodModel, RailConfig,
    StepInput, StepOutput, Threat, TtcCue,
};

/// LiDAR beams of the stream.
pub const N: usize = 72;
/// Bandit arms of the stream's configuration.
pub const K: usize = 9;
/// Ticks in the stream.
pub const LEN: usize = 480;
/// Control rate of the stream, Hz.
pub const RATE_HZ: u32 = 10;
/// Sensor range the LiDAR ranges are normalised by, m.
pub const LIDAR_RANGE_M: f32 = 60.0;
/// Half width of the clear corridor the nominal LiDAR scan sees, m.
pub const CORRIDOR_HALF_WIDTH_M: f32 = 5.0;
/// Cruise speed, m/s.
pub const CRUISE: f32 = 10.0;
/// Wheelbase used to turn planned curvature into the policy's feed-forward steer, m.
const WHEELBASE: f32 = 2.5;
/// Steering angle at full command, rad.
const MAX_STEER: f32 = 0.35;

/// The bit pattern every NaN is printed as (the quiet NaN with zero payload and sign).
///
/// Platforms disagree on the NaN that arithmetic produces (x86 makes `0xffc00000` from
/// `0/0`, ARM `0x7fc00000`) and IEEE 754 leaves sign and payload of a NaN result
/// unspecified, so NaNs compare as a class: [`bits`] maps every NaN here, every other
/// value (including `-0.0`, subnormals and infinities) keeps its exact pattern.
pub const CANONICAL_NAN: u32 = 0x7fc0_0000;

/// Capacity of a rendered line; a line for `K = 9` is about 220 bytes.
pub const LINE_CAP: usize = 256;

/// One rendered output line.
pub type Line = heapless::String<LINE_CAP>;

/// The header comment that names the fields of a bit-pattern line (lines starting with
/// `#` are not part of the diff).
pub const HEADER: &str = "# rail-stream v2: tick u <steer> <accel> c <curv> <ttc> <ood> irs <irs> ema <irs_ema> \
alpha <alpha> arm <arm|--> p <arm probability> dom <cue> z <score x9> f <flags> fb <successes> <failures>; f32 as hex \
bits, NaN as 7fc00000";

/// The part of the stream a tick belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Segment {
    /// Clean driving.
    Nominal,
    /// A steering bias makes the yaw rate disagree with the planned curvature.
    CurvatureFault,
    /// A slower car ahead; the gap collapses until the human brakes.
    TtcCollapse,
    /// A sector of the LiDAR reads short ranges.
    LidarShift,
    /// Non-finite and out-of-range sensor readings.
    SensorFaults,
    /// Non-finite and out-of-range policy actions.
    ActionFaults,
    /// The human takes over, sometimes with bad inputs.
    Takeovers,
    /// Several faults at once, then recovery.
    Combined,
}

impl Segment {
    /// Short name for logs.
    pub const fn name(self) -> &'static str {
        match self {
            Segment::Nominal => "nominal",
            Segment::CurvatureFault => "curvature-fault",
            Segment::TtcCollapse => "ttc-collapse",
            Segment::LidarShift => "lidar-shift",
            Segment::SensorFaults => "sensor-faults",
            Segment::ActionFaults => "action-faults",
            Segment::Takeovers => "takeovers",
            Segment::Combined => "combined",
        }
    }
}

/// The segment of tick `i` (ticks past [`LEN`] are nominal driving).
pub const fn segment(i: usize) -> Segment {
    match i {
        60..130 => Segment::CurvatureFault,
        130..200 => Segment::TtcCollapse,
        200..270 => Segment::LidarShift,
        270..320 => Segment::SensorFaults,
        320..370 => Segment::ActionFaults,
        370..430 => Segment::Takeovers,
        430..480 => Segment::Combined,
        _ => Segment::Nominal,
    }
}

/// A 32-bit integer mixer (the `lowbias32` finaliser) of a tick and a channel id.
const fn hash(i: u32, channel: u32) -> u32 {
    let mut x = i.wrapping_mul(0x9e37_79b9) ^ channel.wrapping_mul(0x85eb_ca6b) ^ 0x5241_494c;
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Deterministic pseudo-noise in `[-1, 1)`: 24 hash bits, scaled exactly.
fn noise(i: usize, channel: u32) -> f32 {
    ((hash(i as u32, channel) >> 8) as f32) * (2.0 / 16_777_216.0) - 1.0
}

/// Normalised range of beam `j` in the clean corridor (beam 0 straight ahead,
/// counter-clockwise, 5 degrees apart): the corridor walls at
/// [`CORRIDOR_HALF_WIDTH_M`], capped at the sensor range.
pub fn corridor_range(j: usize) -> f32 {
    let theta = (j as f32) * (2.0 * PI / N as f32);
    let s = libm::fabsf(libm::sinf(theta));
    let d = if s * LIDAR_RANGE_M > CORRIDOR_HALF_WIDTH_M { CORRIDOR_HALF_WIDTH_M / s } else { LIDAR_RANGE_M };
    d / LIDAR_RANGE_M
}

/// Clean-scan standard deviation of beam `j` used by the OOD model: long ranges are
/// noisier than the corridor walls.
pub fn beam_std(j: usize) -> f32 {
    0.02 + 0.04 * corridor_range(j)
}

/// The stream's OOD model: mean = the clean corridor, and a dense lower-triangular
/// whitening factor `W = D^-1 (I - A)` of an autoregressive model across neighbouring
/// beams (`A_ij = 0.4 * 0.5^(i-j)` below the diagonal, `D = diag(beam_std)`), which is
/// what a calibration over clean scans with correlated neighbours looks like. Centre
/// `sqrt(N)`, scale `sqrt(N) / 4`.
///
/// The matrix is written in place ([`load_ood_model`]), so it costs no stack beyond the
/// model itself.
pub fn ood_model() -> Result<OodModel<N>, ConfigError> {
    let mut m = OodModel::isotropic(0.5, 1.0)?;
    load_ood_model(&mut m)?;
    Ok(m)
}

/// Load [`ood_model`]'s model into `m` in place.
pub fn load_ood_model(m: &mut OodModel<N>) -> Result<(), ConfigError> {
    let s = libm::sqrtf(N as f32);
    m.load_with(&core::array::from_fn(corridor_range), fill_whitening, s, 0.25 * s)
}

/// The stream's whitening factor (see [`ood_model`]), row by row.
pub fn whitening() -> [[f32; N]; N] {
    let mut w = [[0.0f32; N]; N];
    fill_whitening(&mut w);
    w
}

/// Write the stream's whitening factor (see [`ood_model`]) into `w`.
pub fn fill_whitening(w: &mut [[f32; N]; N]) {
    for (i, row) in w.iter_mut().enumerate() {
        let inv = 1.0 / beam_std(i);
        for (j, x) in row.iter_mut().enumerate() {
            *x = if j == i {
                inv
            } else if j < i {
                -0.4 * libm::powf(0.5, (i - j) as f32) * inv
            } else {
                0.0
            };
        }
    }
}

/// The configuration the stream runs with: the paper's defaults (as of rail-core 0.1:
/// weights `(0.3, 0.4, 0.3)`, `beta = 0.5`, rate limit `0.25`, default cues, the nine
/// standard arms) except
/// - the OOD model of [`ood_model`];
/// - a more sensitive authority map (`tau = 0.2`, `full = 0.5`): with the paper's
///   weights `(0.3, 0.4, 0.3)` a curvature or OOD fault alone can raise the IRS to at
///   most `0.3`, which never exceeds the default `tau = 0.3`; the stream wants each
///   fault to engage its shield on its own.
pub fn config() -> Result<RailConfig<N, K>, ConfigError> {
    let mut cfg = RailConfig::default();
    configure(&mut cfg)?;
    Ok(cfg)
}

/// Set [`config`]'s values in place, the OOD model written straight into `cfg`'s own
/// storage: the firmware builds its controller with `Rail::default_in` and
/// `rail.reconfigure(rail_stream::configure)`, so the 20.7 KB model is never copied on
/// the MCU's stack.
pub fn configure(cfg: &mut RailConfig<N, K>) -> Result<(), ConfigError> {
    cfg.weights = [0.3, 0.4, 0.3];
    cfg.authority = AuthorityMap { tau: 0.2, full: 0.5 };
    cfg.ema_beta = 0.5;
    cfg.alpha_rate = 0.25;
    cfg.curvature = CurvatureCue::default();
    cfg.ttc = TtcCue::default();
    cfg.bandit = BanditConfig::standard();
    load_ood_model(&mut cfg.ood)
}

/// Planned curvature of the route: gentle S-curves (radius >= 50 m, period 15 s).
fn kappa_plan(i: usize) -> f32 {
    0.02 * libm::sinf((i as f32) * (2.0 * PI / 150.0))
}

/// Steering-actuator bias, as a curvature offset in 1/m: ramps in over 10 ticks, holds,
/// ramps out over 10 ticks.
fn bias(i: usize) -> f32 {
    let trapezoid = |start: usize, end: usize, peak: f32| -> f32 {
        if i < start || i >= end {
            0.0
        } else {
            let up = (i - start) as f32 / 10.0;
            let down = (end - i) as f32 / 10.0;
            peak * up.min(down).min(1.0)
        }
    };
    trapezoid(60, 130, 0.08) + trapezoid(370, 430, -0.06) + trapezoid(430, 455, 0.05)
}

/// Fraction in `[0, 1]` by which a 12-beam LiDAR sector is shifted to short ranges,
/// and the sector's first beam.
fn shift(i: usize) -> (f32, usize) {
    let ramp = |start: usize, end: usize| -> f32 {
        let up = (i - start) as f32 / 10.0;
        let down = (end - i) as f32 / 10.0;
        up.min(down).min(1.0)
    };
    match i {
        // The forward sector, beams 66..72 and 0..6 (+-30 degrees).
        200..270 => (ramp(200, 270), 66),
        // The rear sector, beams 30..42.
        430..455 => (ramp(430, 455), 30),
        _ => (0.0, 0),
    }
}

/// The most threatening object, if any.
fn threat(i: usize) -> Option<Threat> {
    match i {
        // A car at 2 m/s ahead of the ego at 10 m/s: the gap closes at 8 m/s.
        130..178 => Some(Threat { gap: 45.0 - 0.8 * (i - 130) as f32, closing_speed: 8.0 }),
        // The human brakes from tick 178: the closing speed falls to -1 m/s by 192 and
        // the gap bottoms out just under 2 m.
        178..192 => {
            let closing = |k: usize| 8.0 - 9.0 * (k - 178) as f32 / 14.0;
            let mut gap = 45.0 - 0.8 * 48.0;
            for k in 178..i {
                gap -= 0.1 * closing(k);
            }
            Some(Threat { gap, closing_speed: closing(i) })
        }
        192..200 => Some(Threat { gap: 1.9 + 0.1 * (i - 192) as f32, closing_speed: -1.0 }),
        200..215 => Some(Threat { gap: 2.7 + 0.1 * (i - 200) as f32, closing_speed: -1.0 }),
        440..455 => Some(Threat { gap: 25.0 - 0.4 * (i - 440) as f32, closing_speed: 4.0 }),
        _ => None,
    }
}

/// Tick `i` of the stream: the controller's input and whether a human took over this
/// tick (to pass to [`Rail::feedback`](rail_core::Rail::feedback)).
///
/// Pure and allocation-free; ticks past [`LEN`] continue nominal driving.
pub fn tick(i: usize) -> (StepInput<N>, bool) {
    let kp = kappa_plan(i);
    let speed = CRUISE + 0.3 * libm::sinf(i as f32 * 0.05) + 0.05 * noise(i, 0);
    let yaw_rate = (kp + bias(i)) * speed + 0.003 * noise(i, 1);
    let (s, first) = shift(i);
    let ranges: [f32; N] = core::array::from_fn(|j| {
        let clean = corridor_range(j) + 0.03 * noise(i, 100 + j as u32);
        let r = if s > 0.0 && (j + N - first) % N < 12 { clean * (1.0 - s) + 0.12 * s } else { clean };
        r.clamp(0.0, 1.0)
    });
    let mut cues = CueInputs { kappa_plan: kp, yaw_rate, speed, threat: threat(i), ranges };
    let mut action = Action::new(
        libm::atanf(kp * WHEELBASE) / MAX_STEER + 0.02 * noise(i, 2),
        0.1 * (CRUISE - speed) + 0.05 * noise(i, 3),
    );
    let mut human = None;
    let mut takeover = false;

    if (178..190).contains(&i) {
        // The human brakes hard when the gap collapses.
        human = Some(Action::new(action.steer, -1.0));
    }
    sensor_faults(i, &mut cues);
    action_faults(i, &mut action);
    match i {
        // Steady takeover against the steering bias.
        375..385 => human = Some(Action::new(0.3, -0.2)),
        // A human channel that is not a number keeps the controller's value.
        390 => human = Some(Action::new(f32::NAN, -0.5)),
        // An out-of-range human action is saturated.
        395 => human = Some(Action::new(2.0, -3.0)),
        // Both human channels broken.
        400 => human = Some(Action::new(f32::INFINITY, f32::NAN)),
        // A takeover reported to feedback only (e.g. the driver's disengage button).
        410 | 411 => takeover = true,
        // A hands-on-wheel human passing neutral commands.
        420..424 => human = Some(Action::new(0.0, 0.0)),
        // The human intervenes in the combined fault.
        448..452 => human = Some(Action::new(-0.1, -0.8)),
        _ => {}
    }
    takeover |= human.is_some();
    (StepInput { cues, action, human }, takeover)
}

/// Broken sensor readings of the sensor-fault segment, each held for two ticks.
fn sensor_faults(i: usize, c: &mut CueInputs<N>) {
    if !(270..320).contains(&i) {
        return;
    }
    match i {
        272 | 273 => c.yaw_rate = f32::NAN,
        275 | 276 => c.speed = f32::INFINITY,
        278 | 279 => c.ranges[10] = f32::NAN,
        281 | 282 => c.threat = Some(Threat { gap: f32::NAN, closing_speed: 3.0 }),
        284 | 285 => c.threat = Some(Threat { gap: 20.0, closing_speed: f32::NEG_INFINITY }),
        287 | 288 => c.ranges[40] = f32::NEG_INFINITY,
        290 | 291 => c.kappa_plan = f32::NAN,
        293 | 294 => c.ranges[5] = 1.7,
        296 | 297 => c.speed = -3.0,
        299 | 300 => c.threat = Some(Threat { gap: -1.0, closing_speed: 2.0 }),
        302 | 303 => c.yaw_rate = 5.0,
        // Total sensor loss.
        305..309 => {
            c.kappa_plan = f32::NAN;
            c.yaw_rate = f32::NAN;
            c.speed = f32::NAN;
            c.threat = Some(Threat { gap: f32::NAN, closing_speed: f32::NAN });
            c.ranges = [f32::NAN; N];
        }
        // A blinded LiDAR: in range, but far out of distribution.
        311 | 312 => c.ranges = [0.0; N],
        // Subnormal and negative-zero ranges are legal readings.
        314 | 315 => {
            c.ranges[0] = f32::from_bits(1);
            c.ranges[1] = -0.0;
            c.ranges[2] = 1.0e-39;
        }
        _ => {}
    }
}

/// Broken policy actions of the action-fault segment.
fn action_faults(i: usize, a: &mut Action) {
    match i {
        322 => a.steer = f32::NAN,
        325 => a.accel = f32::INFINITY,
        328 => a.steer = 3.0,
        331 => a.accel = -7.0,
        334 => *a = Action::new(f32::NAN, f32::NAN),
        337 => *a = Action::new(f32::NEG_INFINITY, 0.2),
        // The next float above 1.
        340 => a.accel = f32::from_bits(0x3f80_0001),
        343 => a.steer = -0.0,
        346 => a.steer = f32::MAX,
        // A signalling NaN and a negative quiet NaN.
        349 => a.steer = f32::from_bits(0x7fa0_0000),
        350 => a.accel = f32::from_bits(0xffc0_0000),
        // The policy crashes for a few ticks.
        352..357 => *a = Action::new(f32::NAN, f32::NAN),
        _ => {}
    }
}

/// The bit pattern of `x`, with every NaN mapped to [`CANONICAL_NAN`].
#[inline]
pub fn bits(x: f32) -> u32 {
    if x.is_nan() {
        CANONICAL_NAN
    } else {
        x.to_bits()
    }
}

/// Render one tick as a line of hex bit patterns (no trailing newline):
///
/// `TTTT u S A c C0 C1 C2 irs I ema E alpha AL arm KK dom D z Z0 .. Z8 f FFFFFFFF fb S F`
///
/// `TTTT` is the audit tick in decimal (4 digits), every `f32` is its IEEE bit pattern
/// as 8 lowercase hex digits through [`bits`], `KK` the chosen arm as 2 hex digits or
/// `--`, `D` the dominant cue index, `f` the flag bits, `fb` the successes and failures
/// the tick's `feedback` call scored, in decimal. The C test prints the same format.
pub fn write_line<W: Write, const K2: usize>(w: &mut W, out: &StepOutput<K2>, fb: &FeedbackReport) -> fmt::Result {
    let a = &out.audit;
    write!(w, "{:04} u {:08x} {:08x} c", a.tick, bits(out.executed.steer), bits(out.executed.accel))?;
    for c in a.cues {
        write!(w, " {:08x}", bits(c))?;
    }
    write!(w, " irs {:08x} ema {:08x} alpha {:08x} arm ", bits(a.irs), bits(a.irs_ema), bits(a.alpha))?;
    match a.arm {
        Some(k) => write!(w, "{k:02x}")?,
        None => w.write_str("--")?,
    }
    write!(w, " p {:08x} dom {} z", bits(a.arm_probability), a.dominant.index())?;
    for z in a.scores {
        write!(w, " {:08x}", bits(z))?;
    }
    write!(w, " f {:08x} fb {} {}", a.flags.bits(), fb.successes, fb.failures)
}

/// [`write_line`] into a fixed-size [`Line`]; `Err` only if `K2` is so large that the
/// line does not fit [`LINE_CAP`] (never for `K2 = 9`).
pub fn line<const K2: usize>(out: &StepOutput<K2>, fb: &FeedbackReport) -> Result<Line, fmt::Error> {
    let mut s = Line::new();
    write_line(&mut s, out, fb)?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use rail_core::{Cue, Flags, Rail};
    use std::vec::Vec;

    struct Run {
        outs: Vec<StepOutput<K>>,
        fbs: Vec<FeedbackReport>,
    }

    fn run() -> Run {
        let mut rail: Rail = Rail::new(config().unwrap()).unwrap();
        let mut outs = Vec::new();
        let mut fbs = Vec::new();
        for i in 0..LEN {
            let (input, takeover) = tick(i);
            outs.push(rail.step(&input));
            fbs.push(rail.feedback(takeover));
        }
        Run { outs, fbs }
    }

    #[test]
    fn stream_is_deterministic_bit_for_bit() {
        for i in [0, 77, 150, 230, 306, 349, 390, 479] {
            let (a, ta) = tick(i);
            let (b, tb) = tick(i);
            assert_eq!(ta, tb);
            assert_eq!(a.cues.ranges.map(bits), b.cues.ranges.map(bits));
            assert_eq!(bits(a.action.steer), bits(b.action.steer));
        }
        let (r1, r2) = (run(), run());
        for (x, y) in r1.outs.iter().zip(&r2.outs) {
            assert_eq!(line(x, &FeedbackReport::default()), line(y, &FeedbackReport::default()));
        }
    }

    #[test]
    fn noise_is_in_range_and_centred() {
        let mut sum = 0.0f64;
        for i in 0..10_000 {
            let n = noise(i, 7);
            assert!((-1.0..1.0).contains(&n));
            sum += n as f64;
        }
        assert!((sum / 10_000.0).abs() < 0.03);
    }

    #[test]
    fn corridor_hand_computed() {
        assert_eq!(corridor_range(0), 1.0);
        // beam 18 looks left at 90 degrees: the wall at 5 m of 60 m
        assert!((corridor_range(18) - 5.0 / 60.0).abs() < 1e-6);
        // beam 6 at 30 degrees: 5 / sin(30 deg) = 10 m
        assert!((corridor_range(6) - 10.0 / 60.0).abs() < 1e-5);
    }

    #[test]
    fn ood_model_is_valid_dense_and_in_distribution_for_clean_scans() {
        let m = ood_model().unwrap();
        let s = libm::sqrtf(N as f32);
        let by_value = OodModel::new(core::array::from_fn(corridor_range), whitening(), s, 0.25 * s).unwrap();
        assert_eq!(m, by_value, "loaded in place = built by value");
        assert_eq!(config().unwrap().ood, m);
        let w = whitening();
        assert_eq!(m.whitening(), w, "the model keeps the factor as given");
        assert!((w[0][0] - 1.0 / 0.06).abs() < 1e-3);
        // W[3][1] = -0.4 * 0.25 / std_3
        assert!((w[3][1] - (-0.1 / beam_std(3))).abs() < 1e-4);
        assert_eq!(w[1][3], 0.0);
        // Clean scans of the nominal segment stay well below the centre sqrt(N).
        for i in 0..60 {
            let d = m.distance(&tick(i).0.cues.ranges).unwrap();
            assert!(d < 0.8 * libm::sqrtf(N as f32), "tick {i}: {d}");
        }
        // The shifted sector is far out of distribution.
        let d = m.distance(&tick(230).0.cues.ranges).unwrap();
        assert!(d > 2.5 * libm::sqrtf(N as f32), "{d}");
    }

    #[test]
    fn nominal_driving_is_left_alone() {
        let r = run();
        for out in &r.outs[..60] {
            assert_eq!(out.audit.alpha, 0.0, "tick {}", out.audit.tick);
            assert_eq!(out.audit.arm, None);
            assert_eq!(out.executed, out.audit.action);
            assert_eq!(out.audit.flags, Flags::EMPTY);
        }
    }

    /// Every segment shows the behaviour it was written for.
    #[test]
    fn each_fault_engages_its_cue_and_shield() {
        let r = run();
        let at = |i: usize| &r.outs[i].audit;
        let dominant_in = |range: core::ops::Range<usize>, cue: Cue| {
            range.clone().filter(|&i| at(i).dominant == cue && at(i).arm.is_some()).count()
        };
        // Steady parts of each fault: the matching cue dominates and a shield is active.
        assert!(dominant_in(75..120, Cue::Curvature) > 40);
        assert!(dominant_in(168..182, Cue::Ttc) > 10);
        assert!(dominant_in(212..258, Cue::Ood) > 40);
        // The matching shield is chosen most of the time (prior 2 on its cue).
        let shield_share = |range: core::ops::Range<usize>, shield: u8| {
            let engaged: Vec<u8> = range.filter_map(|i| at(i).arm).collect();
            engaged.iter().filter(|k| **k / 3 == shield).count() as f32 / engaged.len() as f32
        };
        assert!(shield_share(75..120, 0) > 0.5);
        assert!(shield_share(168..182, 1) > 0.5);
        assert!(shield_share(212..258, 2) > 0.5);
        // Authority rises with the IRS; a single saturated cue of weight 0.3 gives
        // IRS 0.3 and alpha(0.3) = 0.259 under the stream's map.
        assert!(at(100).alpha > 0.15);
        assert!(at(240).alpha > 0.25);
        assert!(at(180).alpha > 0.25);
        assert!(at(445).alpha > 0.8, "combined faults compound");
    }

    #[test]
    fn faults_and_takeovers_are_flagged() {
        let r = run();
        let f = |i: usize| r.outs[i].audit.flags;
        assert!(f(272).contains(Flags::CURV_INPUT_FAULT));
        assert!(f(275).contains(Flags::CURV_INPUT_FAULT));
        assert!(f(278).contains(Flags::OOD_INPUT_FAULT));
        assert!(f(281).contains(Flags::TTC_INPUT_FAULT));
        assert!(f(284).contains(Flags::TTC_INPUT_FAULT));
        assert!(f(293).contains(Flags::OOD_INPUT_FAULT));
        assert!(f(306).contains(Flags::CURV_INPUT_FAULT | Flags::TTC_INPUT_FAULT | Flags::OOD_INPUT_FAULT));
        assert!(!f(314).any_input_fault(), "subnormal and -0 ranges are legal");
        for i in [322, 325, 334, 337, 349, 350, 353] {
            assert!(f(i).contains(Flags::ACTION_NON_FINITE | Flags::SHIELD_ACTIVE), "tick {i}");
        }
        for i in [328, 331, 340, 346] {
            assert!(f(i).contains(Flags::ACTION_OUT_OF_RANGE), "tick {i}");
        }
        assert!(
            !f(343).contains(Flags::ACTION_NON_FINITE) && !f(343).contains(Flags::ACTION_OUT_OF_RANGE),
            "-0 is legal"
        );
        for i in (178..190).chain(375..385) {
            assert!(f(i).contains(Flags::HUMAN_OVERRIDE), "tick {i}");
        }
        assert!(f(390).contains(Flags::HUMAN_NON_FINITE));
        assert!(f(395).contains(Flags::HUMAN_OUT_OF_RANGE));
        assert!(f(400).contains(Flags::HUMAN_NON_FINITE));
        assert!(!f(410).contains(Flags::HUMAN_OVERRIDE), "feedback-only takeover");
        // The takeovers fail pending decisions.
        let failures: u32 = r.fbs[370..430].iter().map(|b| u32::from(b.failures)).sum();
        let successes: u32 = r.fbs.iter().map(|b| u32::from(b.successes)).sum();
        assert!(failures > 0 && successes > 0, "{failures} {successes}");
        // Every executed action is finite and in range.
        for o in &r.outs {
            assert!(o.executed.is_valid());
        }
    }

    #[test]
    fn nan_prints_as_one_class() {
        assert_eq!(bits(f32::NAN), CANONICAL_NAN);
        assert_eq!(bits(f32::from_bits(0xffc0_0000)), CANONICAL_NAN);
        assert_eq!(bits(f32::from_bits(0x7fa0_0001)), CANONICAL_NAN);
        assert_eq!(bits(-0.0), 0x8000_0000);
        assert_eq!(bits(f32::INFINITY), 0x7f80_0000);
        assert_eq!(bits(f32::from_bits(1)), 1);
    }

    #[test]
    fn line_format_hand_checked() {
        let mut rail: Rail = Rail::new(config().unwrap()).unwrap();
        let mut input = tick(0).0;
        input.cues.threat = None;
        input.action = Action::new(0.5, -0.25);
        let out = rail.step(&input);
        let fb = rail.feedback(false);
        let l = line(&out, &fb).unwrap();
        let mut want = std::format!("0001 u 3f000000 be800000 c {:08x} 00000000 ", bits(out.audit.cues[0]));
        want += &std::format!("{:08x}", bits(out.audit.cues[2]));
        assert!(l.starts_with(want.as_str()), "{l}");
        assert!(l.contains(" arm -- p 00000000 dom "), "{l}");
        assert!(l.ends_with(" f 00000000 fb 0 0"), "{l}");
        assert!(l.len() < LINE_CAP - 16);
    }
}
