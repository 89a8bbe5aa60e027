//! A small fused multilayer perceptron for SAC and PPO: Linear+ReLU (or tanh) stacks with
//! hand-written batched forward and backward passes over a GEMM kernel, torch-compatible
//! Adam, and PyTorch's default and orthogonal initialisations.
//!
//! Why not a general autograd crate: SAC's networks are three tiny MLPs whose every
//! product is a dense GEMM, and a general tensor library spends more time allocating
//! graph nodes and intermediate tensors than multiplying at batch 256. Here all buffers
//! live in a reusable [`Tape`], the bias add and ReLU are fused into one pass after each
//! product, and the backward pass computes exactly the products that are needed (no
//! weight gradient where only an input gradient is asked for, only the requested input
//! columns).
//! The tests check outputs and gradients against candle's autograd.
//!
//! Layout: activations are row-major `[rows x features]`; a layer's weight matrix is
//! row-major `[in x out]`, so the forward product is `X W` without a transpose.
//!
//! A hidden layer may carry a [`LayerNorm`] between its product and its ReLU,
//! `relu(g * (h - mean(h)) / sqrt(var(h) + eps) + beta)` over the layer's features
//! (PyTorch's `nn.LayerNorm` with its affine parameters): what lets a critic take many
//! gradient steps per sample without its values running away (RLPD, DroQ).

pub mod gemm;

use gemm::{matmul, MatRef, Par};
use rand::Rng;

/// One fully connected layer, `y = x W + b`.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    /// Input width.
    pub in_dim: usize,
    /// Output width.
    pub out_dim: usize,
    /// Row-major `[in_dim x out_dim]` weights.
    pub w: Vec<f32>,
    /// `[out_dim]` biases.
    pub b: Vec<f32>,
    /// Layer normalisation of the output before the activation (hidden layers only).
    pub norm: Option<LayerNorm>,
}

/// The affine parameters of a layer normalisation over `g.len()` features.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerNorm {
    /// `[features]` gains (initialised to 1).
    pub g: Vec<f32>,
    /// `[features]` offsets (initialised to 0).
    pub b: Vec<f32>,
}

/// PyTorch's `nn.LayerNorm` default.
pub const LAYER_NORM_EPS: f32 = 1e-5;

impl LayerNorm {
    /// Identity gains and zero offsets, as PyTorch initialises them.
    pub fn new(features: usize) -> Self {
        Self { g: vec![1.0; features], b: vec![0.0; features] }
    }
}

/// The nonlinearity after each hidden layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `max(0, x)`: SAC's networks (Stable-Baselines3's SAC default).
    #[default]
    Relu,
    /// `tanh(x)`: Stable-Baselines3's PPO default.
    Tanh,
}

/// A stack of [`Linear`] layers with an [`Activation`] between them and a linear output.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
    /// The hidden layers' nonlinearity.
    pub activation: Activation,
}

impl Mlp {
    /// A network with layer widths `sizes` (`[in, hidden.., out]`, at least two entries),
    /// initialised like PyTorch's `nn.Linear`: weights and biases uniform in
    /// `[-1/sqrt(fan_in), 1/sqrt(fan_in)]`, drawn from `rng`.
    ///
    /// # Panics
    /// If `sizes` has fewer than two entries or a zero width (configs are validated
    /// before networks are built).
    pub fn new<R: Rng + ?Sized>(sizes: &[usize], rng: &mut R) -> Self {
        Self::with_norm(sizes, false, rng)
    }

    /// [`Mlp::new`], with a [`LayerNorm`] on every hidden layer when `layer_norm` (the
    /// same draws from `rng`: the normalisation's parameters start at identity).
    pub fn with_norm<R: Rng + ?Sized>(sizes: &[usize], layer_norm: bool, rng: &mut R) -> Self {
        assert!(sizes.len() >= 2 && sizes.iter().all(|&s| s > 0), "bad MLP sizes {sizes:?}");
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(k, io)| {
                let (i, o) = (io[0], io[1]);
                let bound = 1.0 / (i as f32).sqrt();
                let w = (0..i * o).map(|_| rng.random_range(-bound..bound)).collect();
                let b = (0..o).map(|_| rng.random_range(-bound..bound)).collect();
                let norm = (layer_norm && k != last).then(|| LayerNorm::new(o));
                Linear { in_dim: i, out_dim: o, w, b, norm }
            })
            .collect();
        Self { layers, activation: Activation::Relu }
    }

    /// A network with layer widths `sizes` and hidden nonlinearity `activation`,
    /// initialised as Stable-Baselines3's `ortho_init` does (`torch.nn.init.orthogonal_`):
    /// each weight matrix (semi-)orthogonal scaled by `hidden_gain` (SB3: `sqrt(2)`), the
    /// output layer's by `out_gain` (SB3: 0.01 for a policy, 1 for a value), biases zero.
    ///
    /// # Panics
    /// As [`Mlp::new`].
    pub fn orthogonal<R: Rng + ?Sized>(
        sizes: &[usize],
        activation: Activation,
        hidden_gain: f32,
        out_gain: f32,
        rng: &mut R,
    ) -> Self {
        assert!(sizes.len() >= 2 && sizes.iter().all(|&s| s > 0), "bad MLP sizes {sizes:?}");
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(k, io)| {
                let (i, o) = (io[0], io[1]);
                let gain = if k == last { out_gain } else { hidden_gain };
                let w = orthogonal(i, o, rng).into_iter().map(|v| v * gain).collect();
                Linear { in_dim: i, out_dim: o, w, b: vec![0.0; o], norm: None }
            })
            .collect();
        Self { layers, activation }
    }

    /// Whether any layer is normalised.
    pub fn has_norm(&self) -> bool {
        self.layers.iter().any(|l| l.norm.is_some())
    }

    /// A network of the same shape with every parameter zero (gradients, Adam moments).
    pub fn zeros_like(&self) -> Self {
        let layers = self
            .layers
            .iter()
            .map(|l| Linear {
                in_dim: l.in_dim,
                out_dim: l.out_dim,
                w: vec![0.0; l.w.len()],
                b: vec![0.0; l.b.len()],
                norm: l.norm.as_ref().map(|n| LayerNorm { g: vec![0.0; n.g.len()], b: vec![0.0; n.b.len()] }),
            })
            .collect();
        Self { layers, activation: self.activation }
    }

    /// Layer widths `[in, hidden.., out]`.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![self.in_dim()];
        s.extend(self.layers.iter().map(|l| l.out_dim));
        s
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.params().map(<[f32]>::len).sum()
    }

    /// The parameter tensors in a fixed order: `w0, b0, [g0, beta0,] w1, b1, ...` (a
    /// normalised layer's gains and offsets after its bias).
    pub fn params(&self) -> impl Iterator<Item = &[f32]> {
        self.layers.iter().flat_map(|l| {
            let n = l.norm.as_ref().map(|n| [n.g.as_slice(), n.b.as_slice()]);
            [l.w.as_slice(), l.b.as_slice()].into_iter().chain(n.into_iter().flatten())
        })
    }

    /// Mutable parameter tensors in the order of [`Mlp::params`].
    pub fn params_mut(&mut self) -> impl Iterator<Item = &mut Vec<f32>> {
        self.layers.iter_mut().flat_map(|l| {
            let n = l.norm.as_mut().map(|n| [&mut n.g, &mut n.b]);
            [&mut l.w, &mut l.b].into_iter().chain(n.into_iter().flatten())
        })
    }

    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        self.params().all(|p| p.iter().all(|v| v.is_finite()))
    }

    /// Polyak averaging toward `src`: `self = (1 - tau) self + tau src`, as SB3's
    /// `polyak_update`.
    pub fn polyak_from(&mut self, src: &Mlp, tau: f32) {
        for (t, s) in self.params_mut().zip(src.params()) {
            for (t, &s) in t.iter_mut().zip(s) {
                *t = *t * (1.0 - tau) + tau * s;
            }
        }
    }

    /// The network `x -> self((x - shift) / scale)` (per input column), with the affine
    /// input map folded into the first layer: `W'_jk = W_jk / scale_j`,
    /// `b'_k = b_k - sum_j shift_j W_jk / scale_j`. Lets a net trained on standardised
    /// inputs run on raw ones (evaluation, export) with no extra stage.
    pub fn fold_input_affine(&self, shift: &[f32], scale: &[f32]) -> Mlp {
        let mut net = self.clone();
        let l = &mut net.layers[0];
        assert!(shift.len() == l.in_dim && scale.len() == l.in_dim, "input map width");
        for j in 0..l.in_dim {
            for k in 0..l.out_dim {
                let w = l.w[j * l.out_dim + k] / scale[j];
                l.w[j * l.out_dim + k] = w;
                l.b[k] -= shift[j] * w;
            }
        }
        net
    }

    /// Forward pass of `rows` inputs (`x` row-major `[rows x in]`), keeping every
    /// layer's output in `tape` for a later [`Mlp::backward`]. Returns the output,
    /// row-major `[rows x out]`.
    pub fn forward<'t>(&self, x: &[f32], rows: usize, tape: &'t mut Tape, par: Par) -> &'t [f32] {
        tape.reserve(self, rows);
        tape.rows = rows;
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            let (before, after) = tape.acts.split_at_mut(i);
            let input = if i == 0 { &x[..rows * layer.in_dim] } else { &before[i - 1][..rows * layer.in_dim] };
            let out = &mut after[0][..rows * layer.out_dim];
            matmul(
                out,
                MatRef::row_major(input, rows, layer.in_dim),
                MatRef::row_major(&layer.w, layer.in_dim, layer.out_dim),
                false,
                par,
            );
            let relu = i != last && self.activation == Activation::Relu;
            match &layer.norm {
                None => {
                    for row in out.chunks_exact_mut(layer.out_dim) {
                        for (y, &b) in row.iter_mut().zip(&layer.b) {
                            let v = *y + b;
                            // `v < 0` keeps NaN visible instead of hiding it behind a zero.
                            *y = if relu && v < 0.0 { 0.0 } else { v };
                        }
                    }
                }
                Some(n) => {
                    let normed = &mut tape.normed[i][..rows * layer.out_dim];
                    let rstd = &mut tape.rstd[i][..rows];
                    let inv = 1.0 / layer.out_dim as f32;
                    for ((row, xh), r) in
                        out.chunks_exact_mut(layer.out_dim).zip(normed.chunks_exact_mut(layer.out_dim)).zip(rstd)
                    {
                        let mut mean = 0.0f32;
                        for (y, &b) in row.iter_mut().zip(&layer.b) {
                            *y += b;
                            mean += *y;
                        }
                        mean *= inv;
                        let var = row.iter().map(|&y| (y - mean) * (y - mean)).sum::<f32>() * inv;
                        *r = 1.0 / (var + LAYER_NORM_EPS).sqrt();
                        for (((y, xh), &g), &b) in row.iter_mut().zip(xh.iter_mut()).zip(&n.g).zip(&n.b) {
                            *xh = (*y - mean) * *r;
                            let v = g * *xh + b;
                            *y = if relu && v < 0.0 { 0.0 } else { v };
                        }
                    }
                }
            }
            if i != last && self.activation == Activation::Tanh {
                out.iter_mut().for_each(|y| *y = y.tanh());
            }
        }
        &tape.acts[last][..rows * self.out_dim()]
    }

    /// Backward pass for the first `rows` inputs of the last [`Mlp::forward`] on `tape`
    /// (`x` must be the same input), given `dy = dL/d(output)` row-major `[rows x out]`.
    ///
    /// Writes the parameter gradients into `grads` (overwriting) when given, and
    /// `dL/d(input)[:, cols]` into `dx` (row-major `[rows x cols.len()]`) when given; only
    /// the products needed for what was asked are computed.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        x: &[f32],
        rows: usize,
        tape: &mut Tape,
        dy: &[f32],
        mut grads: Option<&mut Mlp>,
        dx: Option<(&mut [f32], core::ops::Range<usize>)>,
        par: Par,
    ) {
        assert!(rows <= tape.rows, "backward over {rows} rows after a forward of {}", tape.rows);
        let last = self.layers.len() - 1;
        let Tape { acts, scratch, normed, rstd, .. } = tape;
        let [cur, nxt] = scratch;
        cur[..rows * self.out_dim()].copy_from_slice(&dy[..rows * self.out_dim()]);
        let mut dx = dx;
        for i in (0..=last).rev() {
            let layer = &self.layers[i];
            let (din, dout) = (layer.in_dim, layer.out_dim);
            let input = if i == 0 { &x[..rows * din] } else { &acts[i - 1][..rows * din] };
            let d = &cur[..rows * dout];
            if let Some(g) = grads.as_deref_mut() {
                let gl = &mut g.layers[i];
                // dW = X^T dY
                matmul(
                    &mut gl.w,
                    MatRef::row_major(input, rows, din).t(),
                    MatRef::row_major(d, rows, dout),
                    false,
                    par,
                );
                gl.b.fill(0.0);
                for row in d.chunks_exact(dout) {
                    for (gb, &v) in gl.b.iter_mut().zip(row) {
                        *gb += v;
                    }
                }
            }
            if i > 0 {
                // dX = dY W^T, then through the nonlinearity of the layer below.
                let dprev = &mut nxt[..rows * din];
                matmul(dprev, MatRef::row_major(d, rows, dout), MatRef::row_major(&layer.w, din, dout).t(), false, par);
                match self.activation {
                    // An unconditional select (not a conditional store) so it vectorises.
                    Activation::Relu => {
                        for (g, &a) in dprev.iter_mut().zip(input) {
                            *g = if a > 0.0 { *g } else { 0.0 };
                        }
                    }
                    // d tanh(x) / dx = 1 - tanh(x)^2, from the kept output.
                    Activation::Tanh => {
                        for (g, &a) in dprev.iter_mut().zip(input) {
                            *g *= 1.0 - a * a;
                        }
                    }
                }
                if let Some(n) = &self.layers[i - 1].norm {
                    let gn = grads.as_deref_mut().and_then(|g| g.layers[i - 1].norm.as_mut());
                    norm_backward(n, &normed[i - 1][..rows * din], &rstd[i - 1][..rows], dprev, gn);
                }
                core::mem::swap(cur, nxt);
            } else if let Some((dx, cols)) = dx.take() {
                let ncols = cols.len();
                assert!(cols.end <= din, "input columns {cols:?} beyond input width {din}");
                // Rows `cols` of W, transposed: [dout x ncols], column stride dout.
                let w_sub = &layer.w[cols.start * dout..];
                let wt = MatRef::strided(w_sub, dout, ncols, 1, dout);
                matmul(&mut dx[..rows * ncols], MatRef::row_major(d, rows, dout), wt, false, par);
            }
        }
    }
}

impl Mlp {
    /// Forward-mode derivative: the change of the output of the last [`Mlp::forward`] on
    /// `tape` (same input `x`, `rows` rows) along the parameter direction `dir` (a
    /// network of the same shape read as a tangent), `J dir`, into `out` (row-major
    /// `[rows x out]`). With [`Mlp::backward`] it gives Fisher-vector products without
    /// forming a Jacobian (CPO's). Each layer's tangent is `dh W + h dW + db`, through
    /// the activation's derivative at the kept output. Networks with layer normalisation
    /// are refused.
    ///
    /// # Panics
    /// If a layer is normalised, or `dir` differs in shape.
    pub fn jvp(&self, x: &[f32], rows: usize, tape: &Tape, dir: &Mlp, out: &mut Vec<f32>, par: Par) {
        assert!(!self.has_norm(), "jvp through layer normalisation is not implemented");
        assert_eq!(self.sizes(), dir.sizes(), "tangent of another shape");
        assert!(rows <= tape.rows, "jvp over {rows} rows after a forward of {}", tape.rows);
        let last = self.layers.len() - 1;
        let mut dh: Vec<f32> = Vec::new();
        let mut dz: Vec<f32> = Vec::new();
        for (i, (layer, d)) in self.layers.iter().zip(&dir.layers).enumerate() {
            let (din, dout) = (layer.in_dim, layer.out_dim);
            let input = if i == 0 { &x[..rows * din] } else { &tape.acts[i - 1][..rows * din] };
            dz.clear();
            dz.resize(rows * dout, 0.0);
            matmul(&mut dz, MatRef::row_major(input, rows, din), MatRef::row_major(&d.w, din, dout), false, par);
            if i > 0 {
                matmul(&mut dz, MatRef::row_major(&dh, rows, din), MatRef::row_major(&layer.w, din, dout), true, par);
            }
            for row in dz.chunks_exact_mut(dout) {
                row.iter_mut().zip(&d.b).for_each(|(z, &b)| *z += b);
            }
            if i != last {
                let a = &tape.acts[i][..rows * dout];
                match self.activation {
                    Activation::Relu => dz.iter_mut().zip(a).for_each(|(g, &a)| *g = if a > 0.0 { *g } else { 0.0 }),
                    Activation::Tanh => dz.iter_mut().zip(a).for_each(|(g, &a)| *g *= 1.0 - a * a),
                }
            }
            core::mem::swap(&mut dh, &mut dz);
        }
        out.clear();
        out.extend_from_slice(&dh);
    }
}

/// A `[rows x cols]` row-major matrix with orthonormal rows (`rows <= cols`) or columns
/// (`rows >= cols`), as `torch.nn.init.orthogonal_`: the Q of a QR factorisation of a
/// standard normal matrix with R's diagonal made positive (modified Gram-Schmidt gives
/// that R directly).
pub fn orthogonal<R: Rng + ?Sized>(rows: usize, cols: usize, rng: &mut R) -> Vec<f32> {
    use rand_distr::StandardNormal;
    // Orthonormalise the `k = min` vectors of length `n = max` in f64, then lay them out.
    let (n, k) = (rows.max(cols), rows.min(cols));
    let mut q: Vec<Vec<f64>> = (0..k).map(|_| (0..n).map(|_| rng.sample::<f64, _>(StandardNormal)).collect()).collect();
    for j in 0..k {
        let (done, rest) = q.split_at_mut(j);
        let v = &mut rest[0];
        for u in done.iter() {
            let d: f64 = u.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(u).for_each(|(x, &a)| *x -= d * a);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.iter_mut().for_each(|x| *x /= norm);
    }
    let mut w = vec![0.0f32; rows * cols];
    for (j, v) in q.iter().enumerate() {
        for (i, &x) in v.iter().enumerate() {
            // Vectors are columns of a tall matrix, rows of a wide one.
            let at = if rows >= cols { i * cols + j } else { j * cols + i };
            w[at] = x as f32;
        }
    }
    w
}

/// Through a layer normalisation: `d` holds `dL/dz` of `z = g * xh + beta` on entry and
/// `dL/dh` of its input `h` on exit (`dh = rstd (dxh - mean(dxh) - xh mean(dxh xh))`,
/// `dxh = g dz`); the gains' and offsets' gradients are written into `grads` when given.
fn norm_backward(n: &LayerNorm, xh: &[f32], rstd: &[f32], d: &mut [f32], grads: Option<&mut LayerNorm>) {
    let f = n.g.len();
    if let Some(gn) = grads {
        gn.g.fill(0.0);
        gn.b.fill(0.0);
        for (drow, xrow) in d.chunks_exact(f).zip(xh.chunks_exact(f)) {
            for (((gg, gb), &dz), &x) in gn.g.iter_mut().zip(gn.b.iter_mut()).zip(drow).zip(xrow) {
                *gg += dz * x;
                *gb += dz;
            }
        }
    }
    let inv = 1.0 / f as f32;
    for ((drow, xrow), &r) in d.chunks_exact_mut(f).zip(xh.chunks_exact(f)).zip(rstd) {
        let (mut m1, mut m2) = (0.0f32, 0.0f32);
        for ((dz, &x), &g) in drow.iter_mut().zip(xrow).zip(&n.g) {
            *dz *= g;
            m1 += *dz;
            m2 += *dz * x;
        }
        let (m1, m2) = (m1 * inv, m2 * inv);
        for (dz, &x) in drow.iter_mut().zip(xrow) {
            *dz = r * (*dz - m1 - x * m2);
        }
    }
}

/// Reusable buffers for one network's forward/backward passes on up to `capacity` rows.
#[derive(Clone, Debug, Default)]
pub struct Tape {
    rows: usize,
    capacity: usize,
    acts: Vec<Vec<f32>>,
    scratch: [Vec<f32>; 2],
    /// Per layer, the normalised pre-activation `(h - mean) / std` of a normalised
    /// layer (empty for the others).
    normed: Vec<Vec<f32>>,
    /// Per layer, each row's `1 / std` of a normalised layer (empty for the others).
    rstd: Vec<Vec<f32>>,
}

impl Tape {
    /// Buffers for `net` at up to `capacity` rows (they grow on demand later).
    pub fn new(net: &Mlp, capacity: usize) -> Self {
        let mut t = Self::default();
        t.reserve(net, capacity);
        t
    }

    fn reserve(&mut self, net: &Mlp, rows: usize) {
        let normed_ok = self.normed.len() == net.layers.len()
            && net.layers.iter().zip(&self.rstd).all(|(l, r)| l.norm.is_some() != r.is_empty());
        if rows <= self.capacity && self.acts.len() == net.layers.len() && normed_ok {
            return;
        }
        let cap = rows.max(self.capacity);
        self.acts = net.layers.iter().map(|l| vec![0.0; cap * l.out_dim]).collect();
        let sized = |per_row: fn(&Linear) -> usize| {
            net.layers.iter().map(|l| if l.norm.is_some() { vec![0.0; cap * per_row(l)] } else { Vec::new() }).collect()
        };
        self.normed = sized(|l| l.out_dim);
        self.rstd = sized(|_| 1);
        let widest = net.sizes().into_iter().max().unwrap_or(0);
        self.scratch = [vec![0.0; cap * widest], vec![0.0; cap * widest]];
        self.capacity = cap;
    }

    /// Copy rows `idx` of every layer output of the last forward pass into `dst`, so a
    /// backward pass on `dst` covers just those rows (as if the forward had seen only
    /// them: rows are independent).
    pub fn gather_rows(&self, net: &Mlp, idx: &[usize], dst: &mut Tape) {
        dst.reserve(net, idx.len());
        dst.rows = idx.len();
        for (l, layer) in net.layers.iter().enumerate() {
            let w = layer.out_dim;
            let copy = |src: &[f32], out: &mut [f32], w: usize| {
                for (k, &i) in idx.iter().enumerate() {
                    out[k * w..(k + 1) * w].copy_from_slice(&src[i * w..(i + 1) * w]);
                }
            };
            copy(&self.acts[l], &mut dst.acts[l], w);
            if layer.norm.is_some() {
                copy(&self.normed[l], &mut dst.normed[l], w);
                copy(&self.rstd[l], &mut dst.rstd[l], 1);
            }
        }
    }

    /// Output of layer `i` of the last forward pass, row-major `[rows x out_i]`.
    pub fn layer_output(&self, i: usize) -> &[f32] {
        let w = self.acts[i].len() / self.capacity.max(1);
        &self.acts[i][..self.rows * w]
    }
}

/// Adam with PyTorch's defaults and update formula (bias-corrected, `eps` added to the
/// corrected root of the second moment).
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub eps: f32,
    /// Steps taken so far.
    pub t: u64,
    /// First moments, shaped like the parameters.
    pub m: Mlp,
    /// Second moments, shaped like the parameters.
    pub v: Mlp,
}

impl Adam {
    /// A fresh optimiser for `net` with learning rate `lr`.
    pub fn new(net: &Mlp, lr: f32) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: net.zeros_like(), v: net.zeros_like() }
    }

    /// One step of `params` along `grads`.
    pub fn step(&mut self, params: &mut Mlp, grads: &Mlp) {
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let bc1 = 1.0 - b1.powi(self.t.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - b2.powi(self.t.min(i32::MAX as u64) as i32);
        let step_size = self.lr / bc1;
        let bc2_sqrt = bc2.sqrt();
        let eps = self.eps;
        for (((p, g), m), v) in
            params.params_mut().zip(grads.params()).zip(self.m.params_mut()).zip(self.v.params_mut())
        {
            adam_slice(p, g, m, v, (b1, b2, eps), step_size, bc2_sqrt);
        }
    }
}

/// The moment updates and the step of one parameter tensor (PyTorch's formula).
fn adam_slice(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    hyper: (f32, f32, f32),
    step_size: f32,
    bc2_sqrt: f32,
) {
    let (b1, b2, eps) = hyper;
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m += (g - *m) * (1.0 - b1);
        *v = *v * b2 + (1.0 - b2) * g * g;
        let denom = v.sqrt() / bc2_sqrt + eps;
        *p -= step_size * *m / denom;
    }
}

/// [`Adam`] for a plain parameter vector (PPO's state-independent log-std).
#[derive(Clone, Debug, PartialEq)]
pub struct VecAdam {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub eps: f32,
    /// Steps taken so far.
    pub t: u64,
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
}

impl VecAdam {
    /// A fresh optimiser for `len` parameters with learning rate `lr` (PyTorch's
    /// defaults otherwise).
    pub fn new(len: usize, lr: f32) -> Self {
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: vec![0.0; len], v: vec![0.0; len] }
    }

    /// One step of `params` along `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        adam_slice(params, grads, &mut self.m, &mut self.v, (b1, b2, self.eps), self.lr / bc1, bc2.sqrt());
    }
}

/// Adam for one scalar parameter (SAC's log-entropy coefficient), same formula as [`Adam`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScalarAdam {
    /// Learning rate.
    pub lr: f32,
    /// Steps taken so far.
    pub t: u64,
    /// First moment.
    pub m: f32,
    /// Second moment.
    pub v: f32,
}

impl ScalarAdam {
    /// A fresh optimiser with learning rate `lr`.
    pub fn new(lr: f32) -> Self {
        Self { lr, t: 0, m: 0.0, v: 0.0 }
    }

    /// One step of `p` along gradient `g`.
    pub fn step(&mut self, p: &mut f32, g: f32) {
        let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
        self.t += 1;
        let t = self.t.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - b1.powi(t);
        let bc2 = 1.0 - b2.powi(t);
        self.m += (g - self.m) * (1.0 - b1);
        self.v = self.v * b2 + (1.0 - b2) * g * g;
        *p -= (self.lr / bc1) * self.m / (self.v.sqrt() / bc2.sqrt() + eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn tiny() -> Mlp {
        // 2 -> 2 -> 1 with hand-chosen weights.
        Mlp {
            layers: vec![
                Linear { in_dim: 2, out_dim: 2, w: vec![1.0, -1.0, 2.0, 0.5], b: vec![0.0, 0.5], norm: None },
                Linear { in_dim: 2, out_dim: 1, w: vec![1.0, -2.0], b: vec![0.25], norm: None },
            ],
            activation: Activation::Relu,
        }
    }

    #[test]
    fn folded_input_map_matches_hand_computation() {
        // tiny() on x' = (x - [1, -1]) / [2, 0.5]: x = [3, -0.5] -> x' = [1, 1] -> 3.25.
        let net = tiny().fold_input_affine(&[1.0, -1.0], &[2.0, 0.5]);
        let mut tape = Tape::new(&net, 2);
        // x = [-1, -1] -> x' = [-1, 0] -> -2.75.
        let y = net.forward(&[3.0, -0.5, -1.0, -1.0], 2, &mut tape, Par::Seq).to_vec();
        assert!((y[0] - 3.25).abs() < 1e-6 && (y[1] + 2.75).abs() < 1e-6, "{y:?}");
        assert_eq!(net.layers[1], tiny().layers[1], "only the first layer changes");
    }

    #[test]
    fn forward_matches_hand_computation() {
        let net = tiny();
        let mut tape = Tape::new(&net, 2);
        // x = [1, 1]: h = relu([1+2, -1+0.5+0.5]) = [3, 0]; y = 3 - 0 + 0.25
        // x = [-1, 0]: h = relu([-1, 1+0.5]) = [0, 1.5]; y = -3 + 0.25
        let y = net.forward(&[1.0, 1.0, -1.0, 0.0], 2, &mut tape, Par::Seq).to_vec();
        assert_eq!(y, vec![3.25, -2.75]);
    }

    #[test]
    fn backward_matches_hand_computation() {
        let net = tiny();
        let mut tape = Tape::new(&net, 1);
        let x = [1.0, 1.0];
        net.forward(&x, 1, &mut tape, Par::Seq);
        let mut g = net.zeros_like();
        let mut dx = [0.0f32; 2];
        net.backward(&x, 1, &mut tape, &[1.0], Some(&mut g), Some((&mut dx, 0..2)), Par::Seq);
        // dy/dh = [1, -2], masked by h > 0 -> [1, 0]; dW1 = x^T [1, 0]; dx = [1,0] W1^T = [1, 2]
        assert_eq!(g.layers[1].w, vec![3.0, 0.0]);
        assert_eq!(g.layers[1].b, vec![1.0]);
        assert_eq!(g.layers[0].w, vec![1.0, 0.0, 1.0, 0.0]);
        assert_eq!(g.layers[0].b, vec![1.0, 0.0]);
        assert_eq!(dx, [1.0, 2.0]);
        let mut dx1 = [0.0f32; 1];
        net.forward(&x, 1, &mut tape, Par::Seq);
        net.backward(&x, 1, &mut tape, &[1.0], None, Some((&mut dx1, 1..2)), Par::Seq);
        assert_eq!(dx1, [2.0]);
    }

    #[test]
    fn gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let net = Mlp::new(&[4, 16, 8, 3], &mut rng);
        let rows = 5;
        let x: Vec<f32> = (0..rows * 4).map(|_| rng.random_range(-1.0..1.0)).collect();
        let w: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        // loss = sum(w * y)
        let loss = |n: &Mlp| -> f64 {
            let mut t = Tape::new(n, rows);
            n.forward(&x, rows, &mut t, Par::Seq).iter().zip(&w).map(|(&a, &b)| (a * b) as f64).sum()
        };
        let mut tape = Tape::new(&net, rows);
        net.forward(&x, rows, &mut tape, Par::Seq);
        let mut g = net.zeros_like();
        net.backward(&x, rows, &mut tape, &w, Some(&mut g), None, Par::Seq);
        let h = 1e-2f32;
        for (li, idx) in [(0usize, 3usize), (1, 17), (2, 5)] {
            let mut p = net.clone();
            p.layers[li].w[idx] += h;
            let mut m = net.clone();
            m.layers[li].w[idx] -= h;
            let fd = (loss(&p) - loss(&m)) / (2.0 * h as f64);
            let an = g.layers[li].w[idx] as f64;
            assert!((fd - an).abs() < 2e-3 * (1.0 + an.abs()), "layer {li} idx {idx}: fd {fd} vs {an}");
        }
    }

    #[test]
    fn adam_first_step_moves_each_parameter_by_lr() {
        // With bias correction the first Adam step is lr * g / (|g| + eps') = lr * sign(g).
        let net = tiny();
        let mut p = net.clone();
        let mut g = net.zeros_like();
        g.layers[0].w = vec![0.5, -2.0, 0.0, 1e3];
        let mut adam = Adam::new(&p, 0.1);
        adam.step(&mut p, &g);
        let d: Vec<f32> = p.layers[0].w.iter().zip(&net.layers[0].w).map(|(a, b)| a - b).collect();
        for (dv, want) in d.iter().zip([-0.1, 0.1, 0.0, -0.1]) {
            assert!((dv - want).abs() < 1e-6, "{d:?}");
        }
        let mut s = 1.0f32;
        let mut sa = ScalarAdam::new(0.1);
        sa.step(&mut s, -3.0);
        assert!((s - 1.1).abs() < 1e-6);
    }

    #[test]
    fn polyak_blends_parameters() {
        let src = tiny();
        let mut t = src.zeros_like();
        t.polyak_from(&src, 0.25);
        assert_eq!(t.layers[0].w, vec![0.25, -0.25, 0.5, 0.125]);
    }

    #[test]
    fn same_seed_same_network() {
        let a = Mlp::new(&[3, 8, 2], &mut ChaCha8Rng::seed_from_u64(9));
        let b = Mlp::new(&[3, 8, 2], &mut ChaCha8Rng::seed_from_u64(9));
        let c = Mlp::new(&[3, 8, 2], &mut ChaCha8Rng::seed_from_u64(10));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.layers[0].w.iter().all(|w| w.abs() <= 1.0 / 3f32.sqrt()));
    }

    #[test]
    fn orthogonal_init_is_orthonormal_scaled_and_seeded() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for (rows, cols) in [(5, 3), (3, 5), (4, 4), (1, 6)] {
            let w = orthogonal(rows, cols, &mut rng);
            // Gram matrix of the shorter side: the identity.
            let (k, n, at): (usize, usize, &dyn Fn(usize, usize) -> f32) = if rows >= cols {
                (cols, rows, &|v, i| w[i * cols + v])
            } else {
                (rows, cols, &|v, i| w[v * cols + i])
            };
            for a in 0..k {
                for b in 0..k {
                    let d: f32 = (0..n).map(|i| at(a, i) * at(b, i)).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-5, "{rows}x{cols}: <{a},{b}> = {d}");
                }
            }
        }
        let net = Mlp::orthogonal(&[3, 8, 2], Activation::Tanh, 2f32.sqrt(), 0.01, &mut ChaCha8Rng::seed_from_u64(9));
        assert_eq!(
            net,
            Mlp::orthogonal(&[3, 8, 2], Activation::Tanh, 2f32.sqrt(), 0.01, &mut ChaCha8Rng::seed_from_u64(9))
        );
        assert!(net.layers.iter().all(|l| l.b.iter().all(|&b| b == 0.0)));
        // Columns of the 3x8 first layer... rows (it is wide): each of norm sqrt(2).
        let l0 = &net.layers[0];
        let n0: f32 = l0.w[..8].iter().map(|w| w * w).sum();
        assert!((n0 - 2.0).abs() < 1e-5, "{n0}");
        // The 8x2 output layer's columns have norm 0.01.
        let l1 = &net.layers[1];
        let c0: f32 = (0..8).map(|i| l1.w[i * 2] * l1.w[i * 2]).sum();
        assert!((c0.sqrt() - 0.01).abs() < 1e-6, "{c0}");
    }

    #[test]
    fn tanh_hidden_layers_by_hand() {
        // tiny() with tanh: x = [1, 1]: h = tanh([3, 0]) -> y = tanh(3) + 0.25.
        let mut net = tiny();
        net.activation = Activation::Tanh;
        let mut tape = Tape::new(&net, 1);
        let y = net.forward(&[1.0, 1.0], 1, &mut tape, Par::Seq)[0];
        assert!((y - (3f32.tanh() + 0.25)).abs() < 1e-6, "{y}");
        // dy/dx0 = (1 - tanh(3)^2) * 1 * 1 + (1 - 0) * (-1) * (-2) = sech^2(3) + 2.
        let mut dx = [0.0f32; 2];
        net.backward(&[1.0, 1.0], 1, &mut tape, &[1.0], None, Some((&mut dx, 0..2)), Par::Seq);
        let s = 1.0 - 3f32.tanh().powi(2);
        assert!((dx[0] - (s + 2.0)).abs() < 1e-5, "{dx:?}");
    }
}
