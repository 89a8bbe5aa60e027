//! The one place that calls the GEMM kernel: a safe, bounds-checked wrapper around
//! `gemm::gemm` (faer's matrix-multiply crate, runtime-dispatched kernels), with the inner
//! dimension cut into fixed blocks so that results do not depend on the CPU's caches.
//!
//! `gemm::gemm` takes raw pointers and strides. Every view here is built from a slice and
//! checked once, so that the farthest element the kernel can touch lies inside that slice;
//! with that checked, the call is sound.
#![allow(unsafe_code)]

/// How many threads one matrix product may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Par {
    /// The calling thread only.
    Seq,
    /// Split the product over this many threads of the current rayon pool.
    Threads(usize),
}

impl Par {
    fn to_gemm(self) -> gemm::Parallelism {
        match self {
            Par::Seq | Par::Threads(0) | Par::Threads(1) => gemm::Parallelism::None,
            Par::Threads(n) => gemm::Parallelism::Rayon(n),
        }
    }
}

/// A read-only strided matrix view over a slice (non-negative strides).
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

impl<'a> MatRef<'a> {
    /// A `rows x cols` row-major matrix stored at the start of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols` (a programming error in the caller).
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// A view with explicit row and column strides.
    ///
    /// # Panics
    /// If the farthest element the view names lies outside `data`.
    pub fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize, cs: usize) -> Self {
        if rows > 0 && cols > 0 {
            let last = (rows - 1) * rs + (cols - 1) * cs;
            assert!(
                last < data.len(),
                "matrix view {rows}x{cols} (rs {rs}, cs {cs}) exceeds its slice of {}",
                data.len()
            );
        }
        Self { data, rows, cols, rs, cs }
    }

    /// The transposed view (no copy).
    pub fn t(self) -> Self {
        Self { data: self.data, rows: self.cols, cols: self.rows, rs: self.cs, cs: self.rs }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// The longest inner dimension handed to one `gemm::gemm` call.
///
/// `gemm` splits the inner dimension into blocks sized from the L1 cache it reads from
/// the machine (never below 512), and each block's partial sums are added to the output
/// in turn: the same product rounds differently on CPUs with different caches (a batch of
/// 1024 rows is one block with a 48 KiB, 12-way L1 and two with a 32 KiB, 8-way one).
/// Splitting the inner dimension here into blocks of at most this length fixes the order
/// of summation, so a seeded run gives the same bits on any x86-64 CPU with FMA.
pub const K_BLOCK: usize = 512;

/// `c = a * b` (or `c += a * b` when `accumulate`), `c` row-major `m x n` at the start of
/// its slice. The inner dimension is summed in blocks of [`K_BLOCK`], in order.
///
/// # Panics
/// On mismatched shapes or a too-short `c` (programming errors in the caller).
pub fn matmul(c: &mut [f32], a: MatRef<'_>, b: MatRef<'_>, accumulate: bool, par: Par) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k, "inner dimensions differ: {}x{} times {}x{}", a.rows, a.cols, b.rows, b.cols);
    assert!(c.len() >= m * n, "output slice of {} is too short for {m}x{n}", c.len());
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(0.0);
        }
        return;
    }
    let mut k0 = 0;
    while k0 < k {
        let kb = K_BLOCK.min(k - k0);
        // Columns k0..k0+kb of `a` and rows k0..k0+kb of `b`: the same strides, starting
        // k0 steps in (re-checked against the shortened slices).
        let ab = MatRef::strided(&a.data[k0 * a.cs..], m, kb, a.rs, a.cs);
        let bb = MatRef::strided(&b.data[k0 * b.rs..], kb, n, b.rs, b.cs);
        gemm_block(c, ab, bb, accumulate || k0 > 0, par);
        k0 += kb;
    }
}

/// One `gemm::gemm` call on views checked by [`matmul`] (inner dimension <= [`K_BLOCK`]).
fn gemm_block(c: &mut [f32], a: MatRef<'_>, b: MatRef<'_>, accumulate: bool, par: Par) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    debug_assert!(k <= K_BLOCK && c.len() >= m * n);
    // SAFETY: `MatRef::strided` checked that (rows-1)*rs + (cols-1)*cs is inside each input
    // slice, and `c` holds at least m*n elements laid out row-major (rs = n, cs = 1), so
    // every element gemm reads or writes is in bounds. `c` is borrowed mutably, so it does
    // not alias the inputs. Strides fit in isize because they index real slices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par.to_gemm(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: MatRef<'_>, b: MatRef<'_>) -> Vec<f32> {
        let mut c = vec![0.0; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                let mut s = 0.0;
                for p in 0..a.cols {
                    s += a.data[i * a.rs + p * a.cs] * b.data[p * b.rs + j * b.cs];
                }
                c[i * b.cols + j] = s;
            }
        }
        c
    }

    #[test]
    fn matches_naive_product_with_transposed_views() {
        let a: Vec<f32> = (0..35).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..35).map(|i| (i as f32 * 0.11).cos()).collect();
        // a: 5x7, b: 7x5; also a^T (7x5) times b^T (5x7).
        let (av, bv) = (MatRef::row_major(&a, 5, 7), MatRef::row_major(&b, 7, 5));
        for (x, y) in [(av, bv), (av.t(), bv.t())] {
            let mut c = vec![9.0; x.rows * y.cols];
            matmul(&mut c, x, y, false, Par::Seq);
            for (u, v) in c.iter().zip(naive(x, y)) {
                assert!((u - v).abs() < 1e-5, "{u} vs {v}");
            }
            let mut acc = vec![1.0; x.rows * y.cols];
            matmul(&mut acc, x, y, true, Par::Threads(2));
            for (u, v) in acc.iter().zip(naive(x, y)) {
                assert!((u - 1.0 - v).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn long_inner_dimensions_sum_in_fixed_blocks() {
        // k = 1300: gemm alone picks its blocks from the machine's L1 cache (at this size
        // it does block); the product must equal, bit for bit, the sum of the
        // K_BLOCK-long pieces taken in order, whatever the machine.
        let (m, k, n) = (128, 1300, 96);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.013).sin() * 1e3).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.007).cos()).collect();
        let (av, bv) = (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n));
        let mut whole = vec![0.0; m * n];
        matmul(&mut whole, av, bv, false, Par::Seq);
        let mut pieces = vec![0.0; m * n];
        for (i, k0) in (0..k).step_by(K_BLOCK).enumerate() {
            let kb = K_BLOCK.min(k - k0);
            let ab = MatRef::strided(&a[k0..], m, kb, k, 1);
            let bb = MatRef::strided(&b[k0 * n..], kb, n, n, 1);
            gemm_block(&mut pieces, ab, bb, i > 0, Par::Seq);
        }
        assert_eq!(whole, pieces);
        for (u, v) in whole.iter().zip(naive(av, bv)) {
            assert!((u - v).abs() < 1e-2 * v.abs().max(1.0), "{u} vs {v}");
        }
        // Transposed views take the same path (the weight gradients: X^T dY).
        let mut t = vec![0.0; n * m];
        matmul(&mut t, bv.t(), av.t(), false, Par::Threads(2));
        for i in 0..m {
            for j in 0..n {
                assert!((t[j * m + i] - whole[i * n + j]).abs() < 1e-3 * whole[i * n + j].abs().max(1.0));
            }
        }
    }

    #[test]
    #[should_panic(expected = "exceeds")]
    fn rejects_a_view_past_its_slice() {
        let a = [0.0f32; 5];
        let _ = MatRef::row_major(&a, 2, 3);
    }
}
