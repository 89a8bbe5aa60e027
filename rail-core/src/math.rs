//! Small numeric helpers shared by the cues and the bandit. Everything is plain IEEE
//! `f32` arithmetic in a fixed order (or libm), so host and ECU results agree bit for bit.

/// Below this `exp` returns `0.0`: `e^x` would be subnormal (under `2^-126`).
pub const EXP_MIN: f32 = -87.33654;
/// Above this `exp` returns `+inf`: `e^x` would overflow `f32::MAX`.
pub const EXP_MAX: f32 = 88.72283;

/// `e^x` within 3 ulp of libm's `expf` (a test checks the whole range), in plain `f32`
/// arithmetic.
///
/// Why not `libm::expf`: that routine works in `f64`, which a Cortex-M4F has no
/// hardware for, and it is one opaque call where the bandit needs nine. This one is
/// branch-free (so a loop over it vectorises) and bit-identical on every IEEE target:
/// Cody-Waite reduction `x = n ln 2 + r`, `|r| <= ln 2 / 2`, a degree-6 Taylor
/// polynomial for `e^r` (truncation error under `3e-8`, evaluated by Estrin's scheme for
/// a short dependency chain), and `2^n` built from its exponent bits. Below [`EXP_MIN`]
/// the result is `0.0` (libm would return a subnormal or zero), above [`EXP_MAX`]
/// `+inf`, and NaN stays NaN. `libm::expf` is the oracle in the tests.
#[inline]
pub fn exp(x: f32) -> f32 {
    let mut v = [x];
    exp_lanes(&mut v);
    v[0]
}

/// [`exp`] of every element, eight lanes at a time so that the compiler keeps them in
/// vector registers; each lane's result is exactly `exp` of it.
#[inline]
pub fn exp_in_place(xs: &mut [f32]) {
    let (chunks, rest) = xs.as_chunks_mut::<8>();
    for c in chunks {
        exp_lanes(c);
    }
    let mut pad = [0.0f32; 8];
    for (p, x) in pad.iter_mut().zip(rest.iter()) {
        *p = *x;
    }
    exp_lanes(&mut pad);
    for (x, p) in rest.iter_mut().zip(pad) {
        *x = p;
    }
}

/// The body of [`exp`], written as one loop over the lanes per step so that every step
/// is a vector instruction when `L > 1` (no branches; selects only).
#[inline(always)]
fn exp_lanes<const L: usize>(v: &mut [f32; L]) {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    // ln 2 split so that `n * LN2_HI` is exact for |n| < 2^9.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding and subtracting it rounds to the nearest integer (|t| < 2^22).
    const ROUND: f32 = 12_582_912.0;
    let x = *v;
    // Clamped into the range where the result is a normal float.
    let mut xc = [0.0f32; L];
    for (c, x) in xc.iter_mut().zip(&x) {
        // Compares, not `f32::max`/`min`: those are library calls on a Cortex-M4F (no
        // VMAXNM before Armv8). NaN passes through and is put back by the last select.
        let lo = if *x < EXP_MIN { EXP_MIN } else { *x };
        *c = if lo > EXP_MAX { EXP_MAX } else { lo };
    }
    let mut shifted = [0.0f32; L];
    for (s, c) in shifted.iter_mut().zip(&xc) {
        *s = c * LOG2E + ROUND;
    }
    let mut p = [0.0f32; L];
    for ((p, s), c) in p.iter_mut().zip(&shifted).zip(&xc) {
        let n = s - ROUND;
        let r = (c - n * LN2_HI) - n * LN2_LO;
        // e^r - 1 - r first, so the two large terms are added last and round once each;
        // Estrin's grouping keeps the dependency chain short (the exp of the OOD cue and
        // of the softmax sit on the tick's critical path).
        let r2 = r * r;
        let r4 = r2 * r2;
        let lo = 0.5 + r * (1.0 / 6.0);
        let hi = (1.0 / 24.0 + r * (1.0 / 120.0)) + r2 * (1.0 / 720.0);
        let q = r2 * lo + r4 * hi;
        *p = 1.0 + (r + q);
    }
    // The low mantissa bits of `shifted` hold n (two's complement, |n| <= 127); n + 127
    // is the biased exponent of 2^n. 2^n alone can overflow at the top, so scale in two
    // halves.
    for ((out, (p, s)), x) in v.iter_mut().zip(p.iter().zip(&shifted)).zip(&x) {
        let ni = (s.to_bits() as i32).wrapping_sub(0x4b40_0000);
        let half = ni >> 1;
        let s1 = f32::from_bits((half.wrapping_add(127) as u32) << 23);
        let s2 = f32::from_bits((ni.wrapping_sub(half).wrapping_add(127) as u32) << 23);
        let y = p * s1 * s2;
        let y = if *x < EXP_MIN { 0.0 } else { y };
        let y = if *x > EXP_MAX { f32::INFINITY } else { y };
        *out = if x.is_nan() { *x } else { y };
    }
}

/// The standard logistic function `1 / (1 + e^-x)`, accurate at both tails.
#[inline]
pub fn logistic(x: f32) -> f32 {
    // Split on the sign so exp never overflows to a 1/inf that would lose the tail.
    if x >= 0.0 {
        1.0 / (1.0 + exp(-x))
    } else {
        let e = exp(x);
        e / (1.0 + e)
    }
}

/// Clamp to `[0, 1]`, mapping NaN to `nan_to`.
#[inline]
pub fn unit(x: f32, nan_to: f32) -> f32 {
    if x >= 1.0 {
        1.0
    } else if x >= 0.0 {
        x
    } else if x < 0.0 {
        0.0
    } else {
        nan_to
    }
}

/// Clamp to `[lo, hi]`, mapping NaN to `lo`.
#[inline]
pub fn clamp_nan_lo(x: f32, lo: f32, hi: f32) -> f32 {
    if x >= hi {
        hi
    } else if x >= lo {
        x
    } else {
        lo
    }
}

/// Dot product in a fixed summation order.
///
/// Sixteen independent partial sums, `acc[k]` over the terms `k, k + 16, k + 32, ...`
/// (the last, partial group of sixteen included), then a pairwise tree over them. The
/// compiler can vectorise the loop on any SIMD width while the order of additions, and
/// so the result, is the same on every target (Rust never contracts `a * b + c` into an
/// FMA on its own); no term waits on a serial tail.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ra) = a.as_chunks::<16>();
    let (cb, rb) = b.as_chunks::<16>();
    let mut acc = [0.0f32; 16];
    for (x, y) in ca.iter().zip(cb) {
        for ((s, p), q) in acc.iter_mut().zip(x).zip(y) {
            *s += p * q;
        }
    }
    for ((s, p), q) in acc.iter_mut().zip(ra).zip(rb) {
        *s += p * q;
    }
    // Pairwise tree over the partial sums: fixed order, shallow dependency chain.
    let mut width = 16;
    while width > 1 {
        width /= 2;
        let (lo, hi) = acc.split_at_mut(width);
        for (l, h) in lo.iter_mut().zip(hi.iter()) {
            *l += *h;
        }
    }
    acc[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two positive finite floats.
    fn ulps(a: f32, b: f32) -> u32 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
    }

    #[test]
    fn exp_within_three_ulp_of_libm_everywhere() {
        // Every 97th float of the whole normal range of the result, plus the edges.
        let lo = EXP_MIN.to_bits();
        let mut worst = (0u32, 0.0f32);
        let mut check = |x: f32| {
            let (got, want) = (exp(x), libm::expf(x));
            let u = ulps(got, want);
            if u > worst.0 {
                worst = (u, x);
            }
        };
        // Negative arguments: from -0.0 down to EXP_MIN (bits increase with magnitude).
        let mut b = 0x8000_0000u32;
        while b <= lo {
            check(f32::from_bits(b));
            b += 97;
        }
        let mut x = 0.0f32;
        while x <= EXP_MAX {
            check(x);
            x = f32::from_bits(x.to_bits() + 97);
        }
        for x in [EXP_MIN, EXP_MAX, 0.0, -0.0, 1.0, -1.0, 0.5, core::f32::consts::LN_2] {
            check(x);
        }
        assert!(worst.0 <= 3, "{} ulp at x = {}", worst.0, worst.1);
    }

    #[test]
    fn exp_in_place_is_exp_of_each_lane() {
        for n in [0usize, 1, 7, 8, 9, 17] {
            let xs: [f32; 17] = core::array::from_fn(|i| -3.0 + 0.7 * i as f32);
            let mut v = xs;
            exp_in_place(&mut v[..n]);
            for i in 0..17 {
                let want = if i < n { exp(xs[i]).to_bits() } else { xs[i].to_bits() };
                assert_eq!(v[i].to_bits(), want, "n={n} i={i}");
            }
        }
    }

    #[test]
    fn exp_edges() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(1.0), core::f32::consts::E);
        assert_eq!(exp(-100.0), 0.0);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(100.0), f32::INFINITY);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan());
        assert!(exp(EXP_MIN) >= f32::MIN_POSITIVE);
        assert!(exp(EXP_MAX).is_finite());
        // Monotone across the reduction's interval boundaries.
        let mut prev = 0.0f32;
        let mut x = -20.0f32;
        while x < 20.0 {
            let y = exp(x);
            assert!(y >= prev, "exp not monotone at {x}");
            prev = y;
            x += 0.001;
        }
    }

    #[test]
    fn logistic_matches_closed_form_and_is_symmetric() {
        assert_eq!(logistic(0.0), 0.5);
        let x = 1.3f32;
        let want = 1.0 / (1.0 + libm::expf(-x));
        assert!((logistic(x) - want).abs() < 1e-7);
        assert!((logistic(x) + logistic(-x) - 1.0).abs() < 1e-6);
        assert_eq!(logistic(200.0), 1.0);
        assert_eq!(logistic(-200.0), 0.0);
        assert!(logistic(-30.0) > 0.0, "tail keeps precision");
    }

    #[test]
    fn unit_clamps_and_maps_nan() {
        assert_eq!(unit(-0.5, 1.0), 0.0);
        assert_eq!(unit(0.25, 1.0), 0.25);
        assert_eq!(unit(7.0, 1.0), 1.0);
        assert_eq!(unit(f32::NAN, 1.0), 1.0);
        assert_eq!(unit(f32::NAN, 0.0), 0.0);
    }

    #[test]
    fn dot_sums_in_the_documented_order() {
        for n in [0usize, 3, 16, 20, 72] {
            let a: [f32; 72] = core::array::from_fn(|i| libm::sinf(i as f32 * 1.37) * 1e3);
            let b: [f32; 72] = core::array::from_fn(|i| libm::cosf(i as f32 * 0.61) * 1e-2);
            let mut lane = [0.0f32; 16];
            for i in 0..n {
                lane[i % 16] += a[i] * b[i];
            }
            let mut w = 16;
            while w > 1 {
                w /= 2;
                for k in 0..w {
                    lane[k] += lane[k + w];
                }
            }
            assert_eq!(dot(&a[..n], &b[..n]).to_bits(), lane[0].to_bits(), "n={n}");
        }
    }

    #[test]
    fn dot_agrees_with_naive_sum() {
        for n in [0usize, 1, 5, 16, 17, 33, 72] {
            let a: [f32; 72] = core::array::from_fn(|i| libm::sinf(i as f32 * 0.37));
            let b: [f32; 72] = core::array::from_fn(|i| libm::cosf(i as f32 * 0.11));
            let naive: f64 = a[..n].iter().zip(&b[..n]).map(|(x, y)| *x as f64 * *y as f64).sum();
            let got = dot(&a[..n], &b[..n]);
            assert!((got as f64 - naive).abs() < 1e-4, "n={n}: {got} vs {naive}");
        }
    }
}
