//! Alternative formulations of the OOD cue's triangular product `|W (z - mu)|^2`, timed
//! next to rail-core's own to show where the worst tick's instructions go and what a
//! rail-core change would buy. Each variant sums in a different (fixed) order, so its
//! bits differ from rail-core's: they are measured, never used for the output lines.

/// rail-core's formulation: one `rail_core::math::dot` (16 partial sums + tree) per row.
#[inline(never)]
pub fn core_rows<const N: usize>(w: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    for (i, row) in w.iter().enumerate() {
        let y = rail_core::math::dot(&row[..=i], &e[..=i]);
        d2 += y * y;
    }
    d2
}

/// One accumulator per row, strictly left to right.
#[inline(never)]
pub fn serial_rows<const N: usize>(w: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    for (i, row) in w.iter().enumerate() {
        let mut y = 0.0f32;
        for (a, b) in row[..=i].iter().zip(&e[..=i]) {
            y += a * b;
        }
        d2 += y * y;
    }
    d2
}

/// Four partial sums per row over chunks of four, then `(s0 + s1) + (s2 + s3)` and a
/// serial tail: fits the M4F's register file and lets LLVM use `vldmia` + `vmla`.
#[inline(never)]
pub fn four_rows<const N: usize>(w: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    for (i, row) in w.iter().enumerate() {
        let (ca, ra) = row[..=i].as_chunks::<4>();
        let (cb, rb) = e[..=i].as_chunks::<4>();
        let mut s = [0.0f32; 4];
        for (x, y) in ca.iter().zip(cb) {
            s[0] += x[0] * y[0];
            s[1] += x[1] * y[1];
            s[2] += x[2] * y[2];
            s[3] += x[3] * y[3];
        }
        let mut t = (s[0] + s[1]) + (s[2] + s[3]);
        for (a, b) in ra.iter().zip(rb) {
            t += a * b;
        }
        d2 += t * t;
    }
    d2
}

/// Column-oriented (`y += e_j W[:, j]`, "axpy") over a packed triangle, as a calibrator
/// could store it: row `i` of the triangle starts at `i (i + 1) / 2`.
#[inline(never)]
pub fn packed_rows<const N: usize>(packed: &[f32], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    let mut start = 0usize;
    for i in 0..N {
        let row = &packed[start..start + i + 1];
        start += i + 1;
        let (ca, ra) = row.as_chunks::<4>();
        let (cb, rb) = e[..=i].as_chunks::<4>();
        let mut s = [0.0f32; 4];
        for (x, y) in ca.iter().zip(cb) {
            s[0] += x[0] * y[0];
            s[1] += x[1] * y[1];
            s[2] += x[2] * y[2];
            s[3] += x[3] * y[3];
        }
        let mut t = (s[0] + s[1]) + (s[2] + s[3]);
        for (a, b) in ra.iter().zip(rb) {
            t += a * b;
        }
        d2 += t * t;
    }
    d2
}

/// Column-oriented axpy updates `y[j..] += W[j.., j] e_j` over the transposed factor,
/// then `|y|^2` (what rail-core switched to for host SIMD): every `y_i` is loaded and
/// stored once per column, so the M4F pays two loads and a store per multiply-add.
#[inline(never)]
pub fn axpy_columns<const N: usize>(columns: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut y = [0.0f32; N];
    for (j, (col, ej)) in columns.iter().zip(e).enumerate() {
        for (yi, ci) in y[j..].iter_mut().zip(&col[j..]) {
            *yi += ci * ej;
        }
    }
    rail_core::math::dot(&y, &y)
}

/// `P` partial sums over each row padded up to a multiple of `P` with the zeros that
/// `OodModel::new` keeps above the diagonal (`0 * e_j = ±0` adds nothing exactly, as
/// `e` is finite), then a pairwise tree: no tail loop, one regular inner loop.
#[inline(never)]
pub fn padded_rows<const N: usize, const P: usize>(w: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    for (i, row) in w.iter().enumerate() {
        let len = ((i + P) / P * P).min(N);
        let (ca, _) = row[..len].as_chunks::<P>();
        let (cb, _) = e[..len].as_chunks::<P>();
        let mut s = [0.0f32; P];
        for (x, y) in ca.iter().zip(cb) {
            for k in 0..P {
                s[k] += x[k] * y[k];
            }
        }
        let mut width = P;
        while width > 1 {
            width /= 2;
            for k in 0..width {
                s[k] += s[k + width];
            }
        }
        d2 += s[0] * s[0];
    }
    d2
}

/// [`axpy_columns`] register-blocked: `B` entries of `y` stay in FPU registers while
/// every column updates them, so each multiply-add costs one load (the factor entry)
/// instead of two loads and a store. Every `y_i` still sums its terms in ascending `j`,
/// and the extra terms of the diagonal blocks are `0 * e_j = ±0`, which leave a sum
/// that starts at `+0` bit-for-bit unchanged: the result is identical to
/// [`axpy_columns`] (checked at run time by the firmware).
#[inline(never)]
pub fn blocked_axpy<const N: usize, const B: usize>(columns: &[[f32; N]; N], e: &[f32; N]) -> f32 {
    let mut d2 = 0.0f32;
    let mut lo = 0;
    while lo < N {
        let hi = (lo + B).min(N);
        let mut y = [0.0f32; B];
        if hi - lo == B {
            for (col, ej) in columns[..hi].iter().zip(e) {
                let c: &[f32; B] = col[lo..hi].try_into().unwrap_or(&[0.0; B]);
                for k in 0..B {
                    y[k] += c[k] * ej;
                }
            }
        } else {
            for (col, ej) in columns[..hi].iter().zip(e) {
                for (yk, ck) in y.iter_mut().zip(&col[lo..hi]) {
                    *yk += ck * ej;
                }
            }
        }
        // Same order as rail-core's final `dot(&y, &y)` needs the whole y; here the
        // blocks are summed in a fixed order of their own.
        for yk in &y[..hi - lo] {
            d2 += yk * yk;
        }
        lo = hi;
    }
    d2
}

/// `y = W e` by [`blocked_axpy`]'s scheme, written out for a bit-for-bit comparison
/// with the plain axpy.
#[inline(never)]
pub fn blocked_axpy_y<const N: usize, const B: usize>(columns: &[[f32; N]; N], e: &[f32; N]) -> [f32; N] {
    let mut out = [0.0f32; N];
    let mut lo = 0;
    while lo < N {
        let hi = (lo + B).min(N);
        let mut y = [0.0f32; B];
        for (col, ej) in columns[..hi].iter().zip(e) {
            for (yk, ck) in y.iter_mut().zip(&col[lo..hi]) {
                *yk += ck * ej;
            }
        }
        out[lo..hi].copy_from_slice(&y[..hi - lo]);
        lo = hi;
    }
    out
}

/// `y = W e` by plain axpy over the columns.
#[inline(never)]
pub fn axpy_y<const N: usize>(columns: &[[f32; N]; N], e: &[f32; N]) -> [f32; N] {
    let mut y = [0.0f32; N];
    for (j, (col, ej)) in columns.iter().zip(e).enumerate() {
        for (yi, ci) in y[j..].iter_mut().zip(&col[j..]) {
            *yi += ci * ej;
        }
    }
    y
}
