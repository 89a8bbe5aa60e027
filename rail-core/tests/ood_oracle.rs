//! The whitening-factor Mahalanobis distance against nalgebra's direct inverse.

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use rail_core::OodModel;

const N: usize = 12;

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    #[test]
    fn whitened_distance_matches_inverse(a in prop::collection::vec(-1.0f64..1.0, N * N),
                                         mean in prop::array::uniform12(0.2f32..0.8),
                                         z in prop::array::uniform12(0.0f32..=1.0)) {
        // Sigma = A A^T / N + 0.05 I: symmetric positive definite.
        let a = DMatrix::from_row_slice(N, N, &a);
        let sigma = &a * a.transpose() / N as f64 + DMatrix::identity(N, N) * 0.05;
        let l = sigma.clone().cholesky().unwrap().l();
        let w = l.try_inverse().unwrap();
        let mut rows = [[0.0f32; N]; N];
        for i in 0..N { for j in 0..=i { rows[i][j] = w[(i, j)] as f32; } }
        let model = OodModel::<N>::new(mean, rows, 3.0, 1.0).unwrap();
        let e = DVector::from_iterator(N, z.iter().zip(&mean).map(|(z, m)| (*z - *m) as f64));
        let want = (e.transpose() * sigma.try_inverse().unwrap() * &e)[(0, 0)].sqrt();
        let got = model.distance(&z).unwrap() as f64;
        prop_assert!((got - want).abs() <= 1e-3 * want.max(1.0), "{got} vs {want}");
        #[allow(clippy::needless_range_loop)] // (i, j) is the matrix position checked
        for i in 0..N { for j in 0..N {
            let expect = if j <= i { rows[i][j] } else { 0.0 };
            prop_assert_eq!(model.whitening_at(i, j), expect);
            prop_assert_eq!(model.whitening()[i][j], expect);
        } }
    }
}

/// The documented summation order, written out plainly: `y_i = (s_0 + s_1) + (s_2 + s_3)`
/// with `s_k` summing `W_ij e_j` over `j = k, k + 4, ...` (j <= i) from `0.0`, then
/// `sqrt(dot(y, y))`.
fn reference_distance<const N: usize>(rows: &[[f32; N]; N], mean: &[f32; N], z: &[f32; N]) -> f32 {
    let e: [f32; N] = core::array::from_fn(|j| z[j] - mean[j]);
    let y: [f32; N] = core::array::from_fn(|i| {
        let mut s = [0.0f32; 4];
        for j in 0..=i {
            s[j % 4] += rows[i][j] * e[j];
        }
        (s[0] + s[1]) + (s[2] + s[3])
    });
    libm::sqrtf(rail_core::math::dot(&y, &y))
}

/// Both layouts (panels on the host and the M4F, rows on the M3) and the plain reference
/// give the same bits, and both layouts hand back the same factor.
fn layouts_agree<const N: usize>(w: &[f32], z: &[f32]) -> Result<(), TestCaseError> {
    let mut rows = [[0.0f32; N]; N];
    for i in 0..N {
        for j in 0..=i {
            rows[i][j] = if i == j { w[i * N + j].abs() + 0.1 } else { w[i * N + j] };
        }
    }
    let mean = [0.5; N];
    let a = OodModel::<N>::new(mean, rows, 8.0, 2.0).unwrap();
    let b = a.clone().with_other_layout();
    let z: [f32; N] = z.try_into().unwrap();
    let want = reference_distance(&rows, &mean, &z).to_bits();
    prop_assert_eq!(a.distance(&z).unwrap().to_bits(), want);
    prop_assert_eq!(b.distance(&z).unwrap().to_bits(), want);
    prop_assert_eq!(a.whitening(), rows);
    prop_assert_eq!(b.whitening(), rows);
    prop_assert_eq!(a.clone().with_other_layout().with_other_layout(), a);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
    /// 72 beams: whole tiles of every width.
    #[test]
    fn both_layouts_agree_bit_for_bit(w in prop::collection::vec(-2.0f32..2.0, 72 * 72),
                                      z in prop::collection::vec(0.0f32..=1.0, 72)) {
        layouts_agree::<72>(&w, &z)?;
    }

    /// Beam counts that leave rows for the narrower tiles and columns past the last
    /// group of four.
    #[test]
    fn odd_beam_counts_agree_bit_for_bit(w in prop::collection::vec(-2.0f32..2.0, 37 * 37),
                                         z in prop::collection::vec(0.0f32..=1.0, 37)) {
        layouts_agree::<37>(&w, &z)?;
        layouts_agree::<5>(&w[..25], &z[..5])?;
        layouts_agree::<1>(&w[..1], &z[..1])?;
        layouts_agree::<19>(&w[..19 * 19], &z[..19])?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Wide scans: two 64-row tiles on AVX-512 hosts, the second starting past a full
    /// block of columns (133 = 2 x 64 + 4 + 1), and every height of the ladder once
    /// (120 = 64 + 32 + 16 + 8).
    #[test]
    fn wide_beam_counts_agree_bit_for_bit(w in prop::collection::vec(-2.0f32..2.0, 133 * 133),
                                          z in prop::collection::vec(0.0f32..=1.0, 133)) {
        layouts_agree::<133>(&w, &z)?;
        layouts_agree::<120>(&w[..120 * 120], &z[..120])?;
    }
}
