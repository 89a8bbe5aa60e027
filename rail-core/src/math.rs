//! Small numeric helpers shared by the cues and the bandit, all through libm so host and
//! ECU results agree bit for bit.

/// The standard logistic function `1 / (1 + e^-x)`, accurate at both tails.
#[inline]
pub fn logistic(x: f32) -> f32 {
    // Split on the sign so exp never overflows to a 1/inf that would lose the tail.
    if x >= 0.0 {
        1.0 / (1.0 + libm::expf(-x))
    } else {
        let e = libm::expf(x);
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
/// Sixteen independent partial sums let the compiler vectorise the loop on any SIMD
/// width while the order of additions, and so the result, is the same on every target
/// (Rust never contracts `a * b + c` into an FMA on its own).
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
    let mut tail = 0.0f32;
    for (p, q) in ra.iter().zip(rb) {
        tail += p * q;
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
    acc[0] + tail
}

#[cfg(test)]
mod tests {
    use super::*;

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
