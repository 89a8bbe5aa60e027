//! LiDAR observation-shift cue: is this scan plausible under the clean-sensor model?
//!
//! `r_ood = logistic((sqrt((z-mu)^T (Sigma + eps I)^-1 (z-mu)) - mu_m) / delta_m)`.
//!
//! The inverse is never formed at run time. Calibration (rail-std) factors
//! `Sigma + eps I = L L^T` (Cholesky) and stores the lower-triangular whitening factor
//! `W = L^-1`; then `(z-mu)^T (Sigma + eps I)^-1 (z-mu) = |W (z-mu)|^2`, one triangular
//! matrix-vector product of `N (N + 1) / 2` multiply-adds (2,628 for 72 beams).

use super::CueReading;
use crate::config::{ConfigError, ConfigErrorKind, ConfigField};
use crate::math::{dot, logistic};

/// Packed panels everywhere except soft-float Arm (Cortex-M3), where every multiply-add
/// is a library call and the row form does the fewest.
const DEFAULT_PANELS: bool = !cfg!(all(target_arch = "arm", not(target_abi = "eabihf")));

/// Independent partial sums per output: `y_i = (s_0 + s_1) + (s_2 + s_3)` where `s_k`
/// sums the terms `j = k, k + 4, k + 8, ...` in ascending order from `0.0`. This is the
/// one summation order of the product on every target and in both layouts; four chains
/// instead of one let a superscalar core overlap the adds instead of waiting on each.
const CHAINS: usize = 4;

/// Rows per register tile, chosen so that `CHAINS` accumulator sets fill, but do not
/// overflow, the vector registers: sixteen of AVX-512's 32 512-bit registers, eight
/// 256-bit (AVX) or eight 128-bit (SSE2, Neon) registers; on the Cortex-M4F 4 x 4 of its
/// 32 single-precision registers. Narrower tiles take the rows a wide tile leaves over.
const TILE: usize = if cfg!(target_arch = "arm") {
    4
} else if cfg!(target_feature = "avx512f") {
    64
} else if cfg!(target_feature = "avx") {
    16
} else {
    8
};

/// Tile heights from the widest down; each takes the whole tiles that fit in the rows
/// the wider ones left (a repeated height takes none).
const LADDER: [usize; 6] = [TILE, 32, 16, 8, 4, 1];

/// `(s_0 + s_1) + (s_2 + s_3)`: the fixed final combination of the partial sums.
#[inline(always)]
fn combine(s0: f32, s1: f32, s2: f32, s3: f32) -> f32 {
    (s0 + s1) + (s2 + s3)
}

/// The tile that holds row `i` in the panel layout: `(first row, rows)`, the heights of
/// [`LADDER`] from the widest down.
fn tile_of<const N: usize>(i: usize) -> (usize, usize) {
    let mut i0 = 0;
    for t in LADDER {
        // `max(1)`: the heights are constants >= 1, but the optimiser must see that no
        // division below can be by zero (no panic path).
        let t = t.max(1);
        if t > TILE {
            continue;
        }
        let end = i0 + (N - i0) / t * t;
        if i < end {
            return (i0 + (i - i0) / t * t, t);
        }
        i0 = end;
    }
    (i, 1)
}

/// Panel layout: the rows `i0 .. i0 + T` of a tile occupy the same `T * N` slots as in
/// row storage (so the tile's panel starts `i0 * N` floats in, 64-byte aligned for 72
/// beams), but column by column: slot `i0 * N + j * T + (i - i0)` holds `W[i][j]` for
/// the `i0 + T` columns up to the tile's last row. The product then streams each panel
/// front to back with aligned vector loads.
fn panel_slot<const N: usize>(i: usize, j: usize) -> Option<usize> {
    let (i0, t) = tile_of::<N>(i);
    if j < i0 + t {
        Some(i0 * N + j * t + (i - i0))
    } else {
        None
    }
}

/// Rearrange the rows of one tile between row storage and its panel (`to_panel`) or back.
fn repack_tile<const N: usize, const T: usize>(flat: &mut [f32], i0: usize, to_panel: bool) {
    let Some(block) = flat.get_mut(i0 * N..(i0 + T) * N) else { return };
    let mut tmp = [[0.0f32; N]; T];
    let cols = (i0 + T).min(N);
    if to_panel {
        for (r, row) in tmp.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = block.get(r * N + j).copied().unwrap_or(0.0);
            }
        }
        block.fill(0.0);
        for (r, row) in tmp.iter().enumerate() {
            for (j, x) in row.iter().enumerate().take(cols) {
                if let Some(slot) = block.get_mut(j * T + r) {
                    *slot = *x;
                }
            }
        }
    } else {
        for (r, row) in tmp.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate().take(cols) {
                *x = block.get(j * T + r).copied().unwrap_or(0.0);
            }
        }
        for (r, row) in tmp.iter().enumerate() {
            if let Some(dst) = block.get_mut(r * N..(r + 1) * N) {
                for (d, x) in dst.iter_mut().zip(row) {
                    *d = *x;
                }
            }
        }
    }
}

/// `e_j` as the product multiplies it: plain (`L = 1`), or already broadcast into a
/// whole SSE register (`L = 4`) on x86 without AVX, where a broadcast at every column
/// would cost one shuffle per four multiply-adds.
const SPLAT: usize =
    if cfg!(all(any(target_arch = "x86", target_arch = "x86_64"), not(target_feature = "avx"))) { 4 } else { 1 };

/// Rows per step of the skip over the zeros of each tile's diagonal block (0: no skip):
/// column `i0 + d` of the tile at row `i0` is zero in the rows above `d`, so from the
/// `q`-th step of columns on, the first `q` steps of rows are left out. One register of
/// rows per step: SSE2's 4 (half of its 8-row tiles) and AVX-512's 16 (its 64-row tile
/// then loads 160 of its 256 diagonal-block vectors). Off with AVX's 16-row tiles, where
/// the skip's extra loop structure outweighs the loads it saves.
const SKIP_STEP: usize = if SPLAT > 1 {
    4
} else if cfg!(target_feature = "avx512f") {
    16
} else {
    0
};

/// Does the `T`-row tile skip the zeros of its diagonal block ([`SKIP_STEP`])?
const fn skips<const T: usize>() -> bool {
    SKIP_STEP > 0 && T >= 2 * SKIP_STEP && T.is_multiple_of(SKIP_STEP)
}

/// Column groups of the `T`-row tile at row `i0` that need every row: those left of the
/// diagonal block and of its first step (all of them, `groups`, without a skip). The
/// divisions are exact: a tile that skips has at least 8 rows and starts at a multiple
/// of its height (the ladder's heights are powers of two, widest first).
#[inline(always)]
fn full_groups<const T: usize>(i0: usize, groups: usize) -> usize {
    if skips::<T>() {
        (i0 + SKIP_STEP) / CHAINS
    } else {
        groups
    }
}

/// Column groups in step `Q` of the diagonal block of a `T`-row tile: those whose rows
/// above `Q * SKIP_STEP` are zero. The steps `1 ..= 3` are spelled out at each tile,
/// each with its row offset a constant, so that the accumulators stay in registers; the
/// last of them takes all the groups left (`usize::MAX`), which is exact for any tile
/// (further columns are zero in those rows too) and leaves no loop behind it.
#[inline(always)]
fn step_groups<const T: usize, const Q: usize>() -> usize {
    let lo = Q * SKIP_STEP;
    if !skips::<T>() || lo >= T {
        0
    } else if lo + SKIP_STEP >= T || Q == 3 {
        usize::MAX
    } else {
        SKIP_STEP / CHAINS
    }
}

/// Step `Q` of the diagonal block in [`panel_pass`].
#[inline(always)]
fn pass_step<'a, const T: usize, const L: usize, const Q: usize>(
    cols: &mut impl Iterator<Item = (&'a [[f32; T]; CHAINS], &'a [[f32; L]; CHAINS])>,
    [s0, s1, s2, s3]: [&mut [f32; T]; CHAINS],
) {
    for ([c0, c1, c2, c3], [e0, e1, e2, e3]) in cols.take(step_groups::<T, Q>()) {
        axpy_from::<T, L, Q>(s0, c0, e0);
        axpy_from::<T, L, Q>(s1, c1, e1);
        axpy_from::<T, L, Q>(s2, c2, e2);
        axpy_from::<T, L, Q>(s3, c3, e3);
    }
}

/// Step `Q` of the wide tile's diagonal block in [`panel_pair`], the narrow tile's
/// columns alongside in full.
#[inline(always)]
fn pair_step<'a, const T: usize, const U: usize, const L: usize, const Q: usize>(
    cols: &mut impl Iterator<Item = (&'a [[f32; T]; CHAINS], (&'a [[f32; U]; CHAINS], &'a [[f32; L]; CHAINS]))>,
    [a0, a1, a2, a3]: [&mut [f32; T]; CHAINS],
    [b0, b1, b2, b3]: [&mut [f32; U]; CHAINS],
) {
    for ([c0, c1, c2, c3], ([d0, d1, d2, d3], [e0, e1, e2, e3])) in cols.take(step_groups::<T, Q>()) {
        axpy_from::<T, L, Q>(a0, c0, e0);
        axpy(b0, d0, e0);
        axpy_from::<T, L, Q>(a1, c1, e1);
        axpy(b1, d1, e1);
        axpy_from::<T, L, Q>(a2, c2, e2);
        axpy(b2, d2, e2);
        axpy_from::<T, L, Q>(a3, c3, e3);
        axpy(b3, d3, e3);
    }
}

/// Sweep the last wide tile and the first narrow one together ([`panel_pair`])? Not with
/// AVX-512's 64-row tiles: there the compiler merges the narrow tile's accumulators
/// across the chains, with shuffles, which costs more than the pairing saves; the wide
/// tile's stream is then long enough that the narrow tile's chain is a small tail.
const PAIR: bool = TILE < 64;

/// `e` with every entry repeated `L` times, 16-byte aligned for the SSE loads.
#[repr(C, align(16))]
struct Splat<const N: usize, const L: usize>([[f32; L]; N]);

/// `y_i` for the tiles of `T` rows from row `i0` on, while whole tiles fit below row
/// `end`: `CHAINS x T` accumulators stay in registers while the panel's columns stream
/// past. Zeros above the diagonal inside a tile add exact zeros (a partial sum starts
/// at `+0.0` and so is never `-0.0`), so a tile's result is the row form's bit for bit.
/// Returns the first row it did not do.
#[inline(always)]
fn panel_pass<const N: usize, const T: usize, const L: usize>(
    flat: &[f32],
    e: &Splat<N, L>,
    y: &mut [f32; N],
    mut i0: usize,
    end: usize,
) -> usize {
    while let Some(tile) = y.get_mut(i0..end.min(N)).and_then(|r| r.first_chunk_mut::<T>()) {
        let cols = i0 + T;
        let panel = flat.get(i0 * N..i0 * N + cols * T).unwrap_or(&[]);
        let (columns, _) = panel.as_chunks::<T>();
        // Four named accumulator sets, not an array of them: the compiler then
        // vectorises along the tile's rows, never across the chains.
        let (mut s0, mut s1, mut s2, mut s3) = ([0.0f32; T], [0.0f32; T], [0.0f32; T], [0.0f32; T]);
        let (groups, rest) = columns.as_chunks::<CHAINS>();
        let (egroups, _) = e.0.as_chunks::<CHAINS>();
        // Exact zeros of the diagonal block skipped (`pass_step`), so the result
        // is the same bits.
        let mut g = groups.iter().zip(egroups);
        for ([c0, c1, c2, c3], [e0, e1, e2, e3]) in g.by_ref().take(full_groups::<T>(i0, groups.len())) {
            axpy(&mut s0, c0, e0);
            axpy(&mut s1, c1, e1);
            axpy(&mut s2, c2, e2);
            axpy(&mut s3, c3, e3);
        }
        pass_step::<T, L, 1>(&mut g, [&mut s0, &mut s1, &mut s2, &mut s3]);
        pass_step::<T, L, 2>(&mut g, [&mut s0, &mut s1, &mut s2, &mut s3]);
        pass_step::<T, L, 3>(&mut g, [&mut s0, &mut s1, &mut s2, &mut s3]);
        finish_tile(tile, [&mut s0, &mut s1, &mut s2, &mut s3], rest, e, groups.len() * CHAINS);
        i0 += T;
    }
    i0
}

/// The `T`-row tile at row `i0` and the `U`-row tile right below it in one sweep over
/// their columns, each column's `e_j` loaded once for both. The narrow tile has few
/// accumulators, each with a long chain of additions; done on its own after the wide
/// tiles, that chain is the product's tail, while here it runs alongside the wide
/// tile's stream. Every `y_i` sums exactly as in [`panel_pass`], so the same bits.
#[inline(always)]
fn panel_pair<const N: usize, const T: usize, const U: usize, const L: usize>(
    flat: &[f32],
    e: &Splat<N, L>,
    y: &mut [f32; N],
    i0: usize,
) {
    let i1 = i0 + T;
    let Some((ya, below)) = y.get_mut(i0..).and_then(|r| r.split_first_chunk_mut::<T>()) else { return };
    let Some(yb) = below.first_chunk_mut::<U>() else { return };
    let pa = flat.get(i0 * N..i0 * N + i1 * T).unwrap_or(&[]);
    let pb = flat.get(i1 * N..i1 * N + (i1 + U) * U).unwrap_or(&[]);
    let (ca, _) = pa.as_chunks::<T>();
    let (cb, _) = pb.as_chunks::<U>();
    let (ga, ra) = ca.as_chunks::<CHAINS>();
    let (gb, rb) = cb.as_chunks::<CHAINS>();
    let (eg, _) = e.0.as_chunks::<CHAINS>();
    let (mut a0, mut a1, mut a2, mut a3) = ([0.0f32; T], [0.0f32; T], [0.0f32; T], [0.0f32; T]);
    let (mut b0, mut b1, mut b2, mut b3) = ([0.0f32; U], [0.0f32; U], [0.0f32; U], [0.0f32; U]);
    // As in `panel_pass`, the wide tile's diagonal block skips its zeros.
    let mut both = ga.iter().zip(gb.iter().zip(eg));
    for ([c0, c1, c2, c3], ([d0, d1, d2, d3], [e0, e1, e2, e3])) in both.by_ref().take(full_groups::<T>(i0, ga.len())) {
        axpy(&mut a0, c0, e0);
        axpy(&mut b0, d0, e0);
        axpy(&mut a1, c1, e1);
        axpy(&mut b1, d1, e1);
        axpy(&mut a2, c2, e2);
        axpy(&mut b2, d2, e2);
        axpy(&mut a3, c3, e3);
        axpy(&mut b3, d3, e3);
    }
    pair_step::<T, U, L, 1>(&mut both, [&mut a0, &mut a1, &mut a2, &mut a3], [&mut b0, &mut b1, &mut b2, &mut b3]);
    pair_step::<T, U, L, 2>(&mut both, [&mut a0, &mut a1, &mut a2, &mut a3], [&mut b0, &mut b1, &mut b2, &mut b3]);
    pair_step::<T, U, L, 3>(&mut both, [&mut a0, &mut a1, &mut a2, &mut a3], [&mut b0, &mut b1, &mut b2, &mut b3]);
    // The narrow tile's columns past the wide tile's, then each tile's last few.
    let tail = gb.get(ga.len()..).unwrap_or(&[]).iter().zip(eg.get(ga.len()..).unwrap_or(&[]));
    for ([d0, d1, d2, d3], [e0, e1, e2, e3]) in tail {
        axpy(&mut b0, d0, e0);
        axpy(&mut b1, d1, e1);
        axpy(&mut b2, d2, e2);
        axpy(&mut b3, d3, e3);
    }
    finish_tile(ya, [&mut a0, &mut a1, &mut a2, &mut a3], ra, e, ga.len() * CHAINS);
    finish_tile(yb, [&mut b0, &mut b1, &mut b2, &mut b3], rb, e, gb.len() * CHAINS);
}

/// The end of a tile: the up to three columns past its last whole group of four (tiles
/// of fewer than four rows, or a beam count that is not a multiple of four), from column
/// `first` on, go to the first partial sums; then each `y_i` is their fixed combination.
#[inline(always)]
fn finish_tile<const N: usize, const T: usize, const L: usize>(
    y: &mut [f32; T],
    [s0, s1, s2, s3]: [&mut [f32; T]; CHAINS],
    rest: &[[f32; T]],
    e: &Splat<N, L>,
    first: usize,
) {
    let erest = e.0.iter().skip(first);
    for ((acc, col), ej) in [&mut *s0, &mut *s1, &mut *s2].into_iter().zip(rest).zip(erest) {
        axpy(acc, col, ej);
    }
    for ((((yi, a), b), c), d) in y.iter_mut().zip(&*s0).zip(&*s1).zip(&*s2).zip(&*s3) {
        *yi = combine(*a, *b, *c, *d);
    }
}

/// `acc += col * e_j` (`ej` holds `e_j`, repeated `L` times).
#[inline(always)]
fn axpy<const T: usize, const L: usize>(acc: &mut [f32; T], col: &[f32; T], ej: &[f32; L]) {
    axpy_rows(acc, col, ej);
}

/// [`axpy`] on the tile's rows from step `Q` of the diagonal block on only.
#[inline(always)]
fn axpy_from<const T: usize, const L: usize, const Q: usize>(acc: &mut [f32; T], col: &[f32; T], ej: &[f32; L]) {
    if let (Some(acc), Some(col)) = (acc.get_mut(Q * SKIP_STEP..), col.get(Q * SKIP_STEP..)) {
        axpy_rows(acc, col, ej);
    }
}

/// The body of [`axpy`] over any run of rows: whole splats of `L` lanes when the run
/// divides into them, else every row times `e_j` alone.
#[inline(always)]
fn axpy_rows<const L: usize>(acc: &mut [f32], col: &[f32], ej: &[f32; L]) {
    let x = ej.first().copied().unwrap_or(0.0);
    if L == 1 || !acc.len().is_multiple_of(L) {
        for (a, wij) in acc.iter_mut().zip(col) {
            *a += wij * x;
        }
    } else {
        let (acc_v, _) = acc.as_chunks_mut::<L>();
        let (col_v, _) = col.as_chunks::<L>();
        for (a, w) in acc_v.iter_mut().zip(col_v) {
            for ((ai, wi), x) in a.iter_mut().zip(w).zip(ej) {
                *ai += wi * x;
            }
        }
    }
}

/// `y = W e` from the panels: the widest tiles first, then narrower ones.
///
/// Never inlined on vector hosts: the product is vectorised by the compiler from the
/// tiles' fixed-size accumulators, and inside a large caller it can give up on that
/// (scalar multiply-adds instead of vectors); out of line, every caller runs the same
/// code. Inlined on Arm, where it is scalar anyway and the call costs more than it
/// buys.
#[cfg_attr(target_arch = "arm", inline)]
#[cfg_attr(not(target_arch = "arm"), inline(never))]
fn panel_product<const N: usize>(factor: &Factor<N>, ev: &Splat<N, SPLAT>, y: &mut [f32; N]) {
    let flat = factor.0.as_flattened();
    // Rows in whole widest tiles, and the first narrower height that has a tile in the
    // rest (the ladder's order, see `tile_of`).
    let wide_end = N / TILE * TILE;
    let rest = N - wide_end;
    let narrow = [32, 16, 8, 4, 1].into_iter().find(|h| *h < TILE && *h <= rest).unwrap_or(0);
    let mut i0 = if PAIR && wide_end >= TILE && narrow > 0 {
        // The last wide tile and the first narrow one go together (`panel_pair`).
        let last = wide_end - TILE;
        panel_pass::<N, TILE, SPLAT>(flat, ev, y, 0, last);
        match narrow {
            32 => panel_pair::<N, TILE, 32, SPLAT>(flat, ev, y, last),
            16 => panel_pair::<N, TILE, 16, SPLAT>(flat, ev, y, last),
            8 => panel_pair::<N, TILE, 8, SPLAT>(flat, ev, y, last),
            4 => panel_pair::<N, TILE, 4, SPLAT>(flat, ev, y, last),
            _ => panel_pair::<N, TILE, 1, SPLAT>(flat, ev, y, last),
        }
        wide_end + narrow
    } else {
        panel_pass::<N, TILE, SPLAT>(flat, ev, y, 0, N)
    };
    if TILE > 32 {
        i0 = panel_pass::<N, 32, SPLAT>(flat, ev, y, i0, N);
    }
    if TILE > 16 {
        i0 = panel_pass::<N, 16, SPLAT>(flat, ev, y, i0, N);
    }
    if TILE > 8 {
        i0 = panel_pass::<N, 8, SPLAT>(flat, ev, y, i0, N);
    }
    if TILE > 4 {
        i0 = panel_pass::<N, 4, SPLAT>(flat, ev, y, i0, N);
    }
    panel_pass::<N, 1, SPLAT>(flat, ev, y, i0, N);
}

/// `y = W e` for row storage (`factor[i][j] = W[i][j]`): each `y_i` is a dot product over
/// its `i + 1` non-zero entries with the same partial sums as the tiles.
#[cfg_attr(target_arch = "arm", inline)]
#[cfg_attr(not(target_arch = "arm"), inline(never))]
fn row_product<const N: usize>(factor: &Factor<N>, ev: &Splat<N, SPLAT>, y: &mut [f32; N]) {
    for (i, (yi, row)) in y.iter_mut().zip(&factor.0).enumerate() {
        let mut s = [0.0f32; CHAINS];
        for (j, (wij, ej)) in row.iter().zip(&ev.0).take(i + 1).enumerate() {
            if let (Some(sk), Some(x)) = (s.get_mut(j % CHAINS), ej.first()) {
                *sk += wij * x;
            }
        }
        let [a, b, c, d] = s;
        *yi = combine(a, b, c, d);
    }
}

/// The whitening factor's storage, 64-byte aligned so that the panels' vector loads
/// never straddle a cache line.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(C, align(64))]
struct Factor<const N: usize>([[f32; N]; N]);

/// The clean-scan model of an `N`-beam LiDAR: mean, whitening factor and the centre and
/// scale of the Mahalanobis distance.
///
/// The factor is given row by row (row `i` of the lower-triangular `W = L^-1`; entries
/// above the diagonal are ignored). Every `y_i = sum_j W_ij e_j` is summed in the same
/// order on every target, four partial sums over `j mod 4` combined as
/// `(s_0 + s_1) + (s_2 + s_3)`, and `|y|^2` is [`crate::math::dot`], so the host and the
/// MCU agree bit for bit; only the memory layout differs:
/// - normally the factor is stored as packed panels, one per register tile of 64
///   (AVX-512 hosts), 16 (AVX), 8 (SSE2) or 4 (Cortex-M4F) rows, and the product runs
///   tile by tile: the tile's outputs, four partial sums each, stay in registers while
///   the panel's columns stream past, and the zeros above the diagonal are skipped a
///   register of rows at a time where that pays (AVX-512, SSE2);
/// - on soft-float Arm (Cortex-M3) it is stored by rows and each `y_i` is one dot
///   product over its `i + 1` non-zero entries, the fewest library calls.
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OodModel<const N: usize = 72> {
    mean: [f32; N],
    /// `W` in panels (see `panel_slot`) when `panels`, else row by row
    /// (`factor[i][j] = W[i][j]`); zero above the diagonal either way.
    factor: Factor<N>,
    panels: bool,
    mu_m: f32,
    delta_m: f32,
    range_tolerance: f32,
}

impl<const N: usize> OodModel<N> {
    /// A model from calibrated parts.
    ///
    /// Rejects non-finite entries, a non-positive diagonal (a whitening factor
    /// `L^-1` of a positive-definite matrix has a positive diagonal), and a `delta_m`
    /// that is not positive or so small that `1 / delta_m` overflows. Entries above the
    /// diagonal are set to zero.
    ///
    /// This moves a `4 N^2`-byte matrix by value. On a microcontroller prefer building
    /// the controller in place ([`crate::Rail::default_in`]) and [`OodModel::load`] /
    /// [`OodModel::load_with`], which never copy it on the stack.
    #[inline(always)]
    pub fn new(mean: [f32; N], mut whitening: [[f32; N]; N], mu_m: f32, delta_m: f32) -> Result<Self, ConfigError> {
        check_parts(&mean, &whitening, mu_m, delta_m)?;
        zero_upper(&mut whitening);
        let mut m = Self { mean, factor: Factor(whitening), panels: false, mu_m, delta_m, range_tolerance: 1e-3 };
        if DEFAULT_PANELS {
            m.switch_layout();
        }
        Ok(m)
    }

    /// Replace the model in place with calibrated parts, checked as [`OodModel::new`]
    /// checks them; borrowed, so a factor kept in flash is read where it is. On error the
    /// model is unchanged. The range tolerance is kept.
    pub fn load(
        &mut self,
        mean: &[f32; N],
        whitening: &[[f32; N]; N],
        mu_m: f32,
        delta_m: f32,
    ) -> Result<(), ConfigError> {
        check_parts(mean, whitening, mu_m, delta_m)?;
        self.factor.0 = *whitening;
        self.commit(mean, mu_m, delta_m);
        Ok(())
    }

    /// Replace the model in place, the factor written row by row (`w[i][j] = W[i][j]`) by
    /// `fill` straight into the model's storage, so nothing of its size is ever on the
    /// stack. Checked as [`OodModel::new`] checks; on error the model is the isotropic
    /// placeholder of [`OodModel::isotropic`] with mean 0.8 and standard deviation 0.25
    /// (the default configuration's), since the old factor is already overwritten.
    pub fn load_with(
        &mut self,
        mean: &[f32; N],
        fill: impl FnOnce(&mut [[f32; N]; N]),
        mu_m: f32,
        delta_m: f32,
    ) -> Result<(), ConfigError> {
        fill(&mut self.factor.0);
        if let Err(e) = check_parts(mean, &self.factor.0, mu_m, delta_m) {
            self.set_placeholder();
            return Err(e);
        }
        self.commit(mean, mu_m, delta_m);
        Ok(())
    }

    /// The factor in row storage has just been written: finish a checked model.
    fn commit(&mut self, mean: &[f32; N], mu_m: f32, delta_m: f32) {
        zero_upper(&mut self.factor.0);
        self.panels = false;
        self.mean = *mean;
        self.mu_m = mu_m;
        self.delta_m = delta_m;
        if DEFAULT_PANELS {
            self.switch_layout();
        }
    }

    /// Switch between row storage and panels (same values, same results). Tile by tile
    /// in place, with one tile of scratch on the stack. Out of line: construction only,
    /// and inlined at every constructor it would cost flash for nothing.
    #[inline(never)]
    fn switch_layout(&mut self) {
        let to_panels = !self.panels;
        let flat = self.factor.0.as_flattened_mut();
        let mut i0 = 0;
        while i0 < N {
            let (_, t) = tile_of::<N>(i0);
            // A height above `TILE` never occurs; the guards keep the big scratch tiles
            // out of builds whose tiles are small (the microcontrollers').
            match t {
                64 if TILE >= 64 => repack_tile::<N, 64>(flat, i0, to_panels),
                32 if TILE >= 32 => repack_tile::<N, 32>(flat, i0, to_panels),
                16 => repack_tile::<N, 16>(flat, i0, to_panels),
                8 => repack_tile::<N, 8>(flat, i0, to_panels),
                4 => repack_tile::<N, 4>(flat, i0, to_panels),
                _ => repack_tile::<N, 1>(flat, i0, to_panels),
            }
            i0 += t;
        }
        self.panels = to_panels;
    }

    /// The same model with the other memory layout (row storage where panels are the
    /// default and vice versa), to check that both layouts give bit-identical distances.
    #[doc(hidden)]
    pub fn with_other_layout(mut self) -> Self {
        self.switch_layout();
        self
    }

    /// An uncalibrated placeholder: every beam independent with mean `mean` and standard
    /// deviation `std`, centre `sqrt(N)` (the expected distance of an in-distribution
    /// scan) and scale `sqrt(N) / 4`.
    ///
    /// Only for bring-up and tests: calibrate a real model from clean scans with
    /// rail-std before trusting the OOD cue.
    pub fn isotropic(mean: f32, std: f32) -> Result<Self, ConfigError> {
        if !(std > 0.0 && std.is_finite()) {
            return Err(ConfigError::new(ConfigField::OodStd, ConfigErrorKind::NotPositive));
        }
        if !mean.is_finite() {
            return Err(ConfigError::new(ConfigField::OodMean, ConfigErrorKind::NonFinite));
        }
        if N == 0 {
            return Err(ConfigError::new(ConfigField::OodBeams, ConfigErrorKind::Inconsistent));
        }
        let mut m = Self::zeroed();
        m.set_isotropic(mean, std);
        Ok(m)
    }

    /// The default configuration's uncalibrated model: isotropic, mean 0.8 and standard
    /// deviation 0.25, which leaves a typical open-road scan in distribution.
    #[inline(always)]
    pub(crate) fn placeholder() -> Self {
        let mut m = Self::zeroed();
        m.set_placeholder();
        m
    }

    /// Overwrite in place with [`OodModel::placeholder`].
    pub(crate) fn set_placeholder(&mut self) {
        self.set_isotropic(0.8, 0.25);
    }

    /// All zeros, which is not a valid model (its diagonal is zero) until
    /// [`OodModel::set_isotropic`] or a load has run on it. A value the compiler can
    /// write straight into its destination, so [`crate::Rail::default_in`] builds the
    /// model in place.
    #[inline(always)]
    pub(crate) fn zeroed() -> Self {
        Self {
            mean: [0.0; N],
            factor: Factor([[0.0f32; N]; N]),
            panels: false,
            mu_m: 0.0,
            delta_m: 1.0,
            range_tolerance: 1e-3,
        }
    }

    /// Overwrite in place with the isotropic model (valid arguments, as for
    /// [`OodModel::isotropic`]: finite mean, positive finite std, `N > 0`); the range
    /// tolerance is kept.
    #[inline(never)]
    pub(crate) fn set_isotropic(&mut self, mean: f32, std: f32) {
        for (i, row) in self.factor.0.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = if i == j { 1.0 / std } else { 0.0 };
            }
        }
        let s = libm::sqrtf(N as f32);
        self.commit(&[mean; N], s, 0.25 * s);
    }

    /// Accept ranges up to this far outside `[0, 1]` as rounding, not as a fault.
    pub fn with_range_tolerance(mut self, tol: f32) -> Result<Self, ConfigError> {
        self.set_range_tolerance(tol)?;
        Ok(self)
    }

    /// [`OodModel::with_range_tolerance`] in place; on error the tolerance is unchanged.
    pub fn set_range_tolerance(&mut self, tol: f32) -> Result<(), ConfigError> {
        if !(0.0..=0.5).contains(&tol) {
            return Err(ConfigError::new(ConfigField::OodRangeTolerance, ConfigErrorKind::OutOfRange));
        }
        self.range_tolerance = tol;
        Ok(())
    }

    /// Clean-scan mean `mu`.
    pub fn mean(&self) -> &[f32; N] {
        &self.mean
    }

    /// Lower-triangular whitening factor `W = L^-1`, row by row (a copy, for saving and
    /// inspection; the hot loop uses the panel storage).
    pub fn whitening(&self) -> [[f32; N]; N] {
        let mut w = [[0.0f32; N]; N];
        for (i, row) in w.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = self.whitening_at(i, j);
            }
        }
        w
    }

    /// Entry `W[i][j]` of the whitening factor (0 above the diagonal or out of range).
    pub fn whitening_at(&self, i: usize, j: usize) -> f32 {
        if i >= N || j > i {
            return 0.0;
        }
        let slot = if self.panels { panel_slot::<N>(i, j) } else { Some(i * N + j) };
        slot.and_then(|k| self.factor.0.as_flattened().get(k)).copied().unwrap_or(0.0)
    }

    /// Centre `mu_m` of the Mahalanobis distance.
    pub fn mu_m(&self) -> f32 {
        self.mu_m
    }

    /// Scale `delta_m` of the Mahalanobis distance.
    pub fn delta_m(&self) -> f32 {
        self.delta_m
    }

    /// Tolerance around `[0, 1]` for a range reading.
    pub fn range_tolerance(&self) -> f32 {
        self.range_tolerance
    }

    /// Mahalanobis distance `|W (z - mu)|` of a scan, or `None` if any range is
    /// non-finite or outside `[0, 1]` (beyond the tolerance).
    #[inline]
    pub fn distance(&self, ranges: &[f32; N]) -> Option<f32> {
        let lo = -self.range_tolerance;
        let hi = 1.0 + self.range_tolerance;
        // `e = z - mu`, written straight in the form the product multiplies it in.
        let mut e = Splat([[0.0f32; SPLAT]; N]);
        let mut bad = false;
        for ((e, z), m) in e.0.iter_mut().zip(ranges).zip(&self.mean) {
            // `!(..)` so NaN counts as bad; keep scanning instead of branching out early:
            // the loop stays branch-free and vectorises.
            bad |= !((*z >= lo) & (*z <= hi));
            *e = [z - m; SPLAT];
        }
        if bad {
            return None;
        }
        let mut y = [0.0f32; N];
        if self.panels {
            panel_product(&self.factor, &e, &mut y);
        } else {
            row_product(&self.factor, &e, &mut y);
        }
        Some(libm::sqrtf(dot(&y, &y)))
    }

    /// The OOD cue of a scan.
    // Out of line on vector hosts for the product's reason: its code, and so its speed,
    // then does not depend on the caller's (inlined, the compiler's choices for it
    // change with the code around the call).
    #[cfg_attr(target_arch = "arm", inline)]
    #[cfg_attr(not(target_arch = "arm"), inline(never))]
    pub fn evaluate(&self, ranges: &[f32; N]) -> CueReading {
        match self.distance(ranges) {
            // A multiply by `1 / delta_m` (config only, so computed off the path from the scan)
            // instead of a division on it; `new` keeps `1 / delta_m` finite.
            Some(d) => CueReading::ok(logistic((d - self.mu_m) * (1.0 / self.delta_m))),
            None => CueReading::FAULT,
        }
    }
}

/// An OOD model's parameters in row form, as calibration produces them and a C caller
/// fills them in: what [`OodModel::load_params`] reads and [`OodModel::write_params`]
/// writes (the model itself stores the factor in its own layout).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct OodParams<const N: usize = 72> {
    /// Clean-scan mean.
    pub mean: [f32; N],
    /// Lower-triangular whitening factor `W = L^-1`, row by row (`whitening[i][j]` for
    /// `j <= i`; entries above the diagonal are ignored).
    pub whitening: [[f32; N]; N],
    /// Centre of the Mahalanobis distance.
    pub mu_m: f32,
    /// Scale of the Mahalanobis distance (`> 0`).
    pub delta_m: f32,
    /// Tolerance around `[0, 1]` for a range reading, in `[0, 0.5]`.
    pub range_tolerance: f32,
}

impl<const N: usize> OodModel<N> {
    /// [`OodModel::load`] and [`OodModel::set_range_tolerance`] from borrowed parameters
    /// (read where they lie, never copied on the stack). On error the model may hold the
    /// new factor with the old tolerance if only the tolerance was bad.
    pub fn load_params(&mut self, p: &OodParams<N>) -> Result<(), ConfigError> {
        self.load(&p.mean, &p.whitening, p.mu_m, p.delta_m)?;
        self.set_range_tolerance(p.range_tolerance)
    }

    /// Write this model's parameters, row form, into `p` in place.
    pub fn write_params(&self, p: &mut OodParams<N>) {
        p.mean = self.mean;
        for (i, row) in p.whitening.iter_mut().enumerate() {
            for (j, w) in row.iter_mut().enumerate() {
                *w = self.whitening_at(i, j);
            }
        }
        p.mu_m = self.mu_m;
        p.delta_m = self.delta_m;
        p.range_tolerance = self.range_tolerance;
    }
}

/// The checks of [`OodModel::new`] on borrowed parts (entries above the diagonal are
/// not looked at: they are set to zero).
fn check_parts<const N: usize>(
    mean: &[f32; N],
    whitening: &[[f32; N]; N],
    mu_m: f32,
    delta_m: f32,
) -> Result<(), ConfigError> {
    if N == 0 {
        return Err(ConfigError::new(ConfigField::OodBeams, ConfigErrorKind::Inconsistent));
    }
    if !mean.iter().all(|m| m.is_finite()) {
        return Err(ConfigError::new(ConfigField::OodMean, ConfigErrorKind::NonFinite));
    }
    for (i, row) in whitening.iter().enumerate() {
        for (j, w) in row.iter().enumerate().take(i + 1) {
            if !w.is_finite() {
                return Err(ConfigError::at(ConfigField::OodWhitening, i, ConfigErrorKind::NonFinite));
            } else if j == i && *w <= 0.0 {
                return Err(ConfigError::at(ConfigField::OodWhitening, i, ConfigErrorKind::NotPositive));
            }
        }
    }
    if !mu_m.is_finite() {
        return Err(ConfigError::new(ConfigField::OodMuM, ConfigErrorKind::NonFinite));
    }
    if !delta_m.is_finite() {
        return Err(ConfigError::new(ConfigField::OodDeltaM, ConfigErrorKind::NonFinite));
    }
    // `!(1 / delta_m finite)` too: a subnormal delta_m would make the scale infinite
    // and a scan at exactly mu_m NaN.
    if delta_m <= 0.0 || !(1.0 / delta_m).is_finite() {
        return Err(ConfigError::new(ConfigField::OodDeltaM, ConfigErrorKind::NotPositive));
    }
    Ok(())
}

/// Zero every entry above the diagonal.
fn zero_upper<const N: usize>(w: &mut [[f32; N]; N]) {
    for (i, row) in w.iter_mut().enumerate() {
        for x in row.iter_mut().skip(i + 1) {
            *x = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model4() -> OodModel<4> {
        // Sigma = diag(0.04, 0.01, 0.25, 1): W = diag(5, 10, 2, 1); one off-diagonal term.
        let mut w = [[0.0f32; 4]; 4];
        w[0][0] = 5.0;
        w[1][1] = 10.0;
        w[2][2] = 2.0;
        w[3][3] = 1.0;
        w[3][0] = 0.5;
        w[0][3] = 99.0; // above the diagonal: ignored and zeroed
        OodModel::new([0.5; 4], w, 1.0, 0.5).unwrap()
    }

    #[test]
    fn distance_hand_computed() {
        let m = model4();
        assert_eq!(m.whitening()[0][3], 0.0);
        // e = [0.1, -0.1, 0.5, 0.0]; y = [0.5, -1.0, 1.0, 0.05]; |y|^2 = 2.2525
        let d = m.distance(&[0.6, 0.4, 1.0, 0.5]).unwrap();
        assert!((d - libm::sqrtf(2.2525)).abs() < 1e-6, "{d}");
        let r = m.evaluate(&[0.6, 0.4, 1.0, 0.5]);
        let want = 1.0 / (1.0 + libm::expf(-(libm::sqrtf(2.2525) - 1.0) / 0.5));
        assert!((r.risk - want).abs() < 1e-6);
        assert!(!r.fault);
    }

    #[test]
    fn mean_scan_has_zero_distance() {
        let m = model4();
        assert_eq!(m.distance(&[0.5; 4]), Some(0.0));
    }

    #[test]
    fn bad_ranges_are_faults() {
        let m = model4();
        for bad in [f32::NAN, f32::INFINITY, -0.5, 1.5] {
            let mut z = [0.5; 4];
            z[2] = bad;
            assert_eq!(m.evaluate(&z), CueReading::FAULT);
        }
        // inside the tolerance is fine
        assert!(!m.evaluate(&[1.0005, 0.5, 0.5, -0.0005]).fault);
    }

    #[test]
    fn rejects_bad_models() {
        let w = [[0.0f32; 2]; 2];
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1.0).is_err(), "zero diagonal");
        let mut w = [[1.0f32, 0.0], [0.0, 1.0]];
        assert!(OodModel::<2>::new([f32::NAN, 0.0], w, 1.0, 1.0).is_err());
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 0.0).is_err());
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1e-39).is_err(), "1 / delta_m overflows");
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1e-30).is_ok());
        w[1][0] = f32::INFINITY;
        assert!(OodModel::<2>::new([0.0; 2], w, 1.0, 1.0).is_err());
        assert!(OodModel::<2>::isotropic(0.5, 0.0).is_err());
    }
}
