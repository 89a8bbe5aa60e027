//! One critic of SAC's twin pair with its target network, optimiser and buffers.

use super::Proxy;
use crate::nn::gemm::Par;
use crate::nn::{Adam, Mlp, Tape};

/// The takeover rows of a critic step's proxy term: input row `rows + k` is
/// `(s_i, a_agent_i)` for batch row `i = human[k]`, whose TD row `i` holds
/// `(s_i, a_human_i)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ProxyRows<'a> {
    pub(crate) kind: Proxy,
    pub(crate) weight: f32,
    pub(crate) bound: f32,
    pub(crate) human: &'a [usize],
}

impl ProxyRows<'_> {
    /// Add `dL/dQ` of the proxy term into `dq` (`q`, `dq`: the TD rows, then the agent
    /// rows) and return its value; `inv_b` is one over the batch size (the term is a
    /// mean over the whole batch, zero on rows the human did not drive).
    pub(crate) fn add(&self, q: &[f32], rows: usize, inv_b: f32, dq: &mut [f32]) -> f32 {
        let (beta, bound) = (self.weight, self.bound);
        let mut loss = 0.0f64;
        for (k, &i) in self.human.iter().enumerate() {
            let (qh, qa) = (q[i], q[rows + k]);
            match self.kind {
                Proxy::None => dq[rows + k] = 0.0,
                Proxy::Haco => {
                    loss -= f64::from(beta * (qh - qa));
                    dq[i] -= beta * inv_b;
                    dq[rows + k] = beta * inv_b;
                }
                Proxy::Pvp => {
                    let (eh, ea) = (qh - bound, qa + bound);
                    loss += f64::from(0.5 * beta * (eh * eh + ea * ea));
                    dq[i] += beta * eh * inv_b;
                    dq[rows + k] = beta * ea * inv_b;
                }
            }
        }
        (loss * f64::from(inv_b)) as f32
    }
}

/// One critic with its target, optimiser and buffers, so the twin critics can run on two
/// threads without sharing anything mutable.
#[derive(Clone, Debug)]
pub(crate) struct CriticSlot {
    pub(crate) net: Mlp,
    pub(crate) target: Mlp,
    pub(crate) opt: Adam,
    pub(crate) tape: Tape,
    pub(crate) target_tape: Tape,
    pub(crate) grads: Mlp,
    pub(crate) q: Vec<f32>,
    pub(crate) qt: Vec<f32>,
    pub(crate) dq: Vec<f32>,
    pub(crate) da: Vec<f32>,
    pub(crate) sel: Vec<usize>,
    pub(crate) sub_in: Vec<f32>,
    pub(crate) sub_tape: Tape,
    pub(crate) sub_da: Vec<f32>,
}

/// How a twin pair of critics runs: side by side on two threads, or one after the other
/// with `par` splitting each product.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Twin {
    pub(crate) two: bool,
    pub(crate) par: Par,
}

impl Twin {
    /// `f` on both critics of a pair.
    pub(crate) fn both<R: Send>(
        self,
        pair: &mut [CriticSlot; 2],
        f: impl Fn(&mut CriticSlot, Par) -> R + Sync,
    ) -> (R, R) {
        let [a, b] = pair;
        if self.two {
            rayon::join(|| f(a, Par::Seq), || f(b, Par::Seq))
        } else {
            (f(a, self.par), f(b, self.par))
        }
    }

    /// The actor's term `dq * min_j Q_j(s, a~)` through the pair: forward on `input`
    /// (`rows` rows of `(s, a~)`), route each row to the smaller critic (the first on
    /// ties), back-propagate `dq` through the selected rows into each critic's `da`.
    /// `each(row, minimum)` sees every row's minimum, in order.
    /// With `max`, the larger of the two instead (the first on ties): a pessimistic
    /// estimate of a cost.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn select_term(
        self,
        pair: &mut [CriticSlot; 2],
        input: &[f32],
        rows: usize,
        dq: f32,
        obs_dim: usize,
        act_dim: usize,
        max: bool,
        mut each: impl FnMut(usize, f32),
    ) {
        self.both(pair, |c, par| c.pi_q(input, rows, par));
        let [c0, c1] = pair;
        c0.sel.clear();
        c1.sel.clear();
        for i in 0..rows {
            let first = if max { c0.q[i] >= c1.q[i] } else { c0.q[i] <= c1.q[i] };
            let m = if first {
                c0.sel.push(i);
                c0.q[i]
            } else {
                c1.sel.push(i);
                c1.q[i]
            };
            each(i, m);
        }
        self.both(pair, |c, par| {
            let sel = core::mem::take(&mut c.sel);
            c.pi_grad(input, rows, &sel, dq, obs_dim, act_dim, par);
            c.sel = sel;
        });
    }
}

impl CriticSlot {
    pub(crate) fn new(net: Mlp, lr: f32) -> Self {
        Self {
            target: net.clone(),
            opt: Adam::new(&net, lr),
            tape: Tape::default(),
            target_tape: Tape::default(),
            grads: net.zeros_like(),
            q: Vec::new(),
            qt: Vec::new(),
            dq: Vec::new(),
            da: Vec::new(),
            sel: Vec::new(),
            sub_in: Vec::new(),
            sub_tape: Tape::default(),
            sub_da: Vec::new(),
            net,
        }
    }

    pub(crate) fn target_q(&mut self, input: &[f32], rows: usize, par: Par) {
        let q = self.target.forward(input, rows, &mut self.target_tape, par);
        self.qt.clear();
        self.qt.extend_from_slice(q);
    }

    /// Forward on `(s, a)`, gradient of the weighted TD loss (plus the proxy term when
    /// `proxy` is given; its rows follow the `rows` TD rows in `input`), one Adam step.
    /// Leaves `Q - y` of the TD rows in `self.q`; returns `(TD loss, proxy loss)`.
    pub(crate) fn td_step(
        &mut self,
        input: &[f32],
        rows: usize,
        y: &[f32],
        w: &[f32],
        proxy: Option<&ProxyRows>,
        par: Par,
    ) -> (f32, f32) {
        let extra = proxy.map_or(0, |p| p.human.len());
        let q = self.net.forward(input, rows + extra, &mut self.tape, par);
        self.dq.resize(rows + extra, 0.0);
        self.q.resize(rows, 0.0);
        let inv_b = 1.0 / rows as f32;
        let mut loss = 0.0f64;
        for ((((&q, &y), &w), dq), td) in q.iter().zip(y).zip(w).zip(self.dq.iter_mut()).zip(self.q.iter_mut()) {
            let d = q - y;
            *td = d;
            *dq = w * d * inv_b;
            loss += (w * d * d) as f64;
        }
        let proxy_loss = match proxy {
            Some(p) => p.add(q, rows, inv_b, &mut self.dq),
            None => 0.0,
        };
        self.net.backward(input, rows + extra, &mut self.tape, &self.dq, Some(&mut self.grads), None, par);
        self.opt.step(&mut self.net, &self.grads);
        ((0.5 * loss / rows as f64) as f32, proxy_loss)
    }

    pub(crate) fn pi_q(&mut self, input: &[f32], rows: usize, par: Par) {
        let q = self.net.forward(input, rows, &mut self.tape, par);
        self.q.clear();
        self.q.extend_from_slice(q);
    }

    /// `dL/da` (action columns only) through this critic for the rows `sel` where it is
    /// the smaller of the two, each with `dL/dQ = dq`; the other rows get 0. Back-
    /// propagating only the selected rows halves the cost of this pass over both critics.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn pi_grad(
        &mut self,
        input: &[f32],
        rows: usize,
        sel: &[usize],
        dq: f32,
        obs_dim: usize,
        act_dim: usize,
        par: Par,
    ) {
        self.da.clear();
        self.da.resize(rows * act_dim, 0.0);
        let n = sel.len();
        if n == 0 {
            return;
        }
        let cd = obs_dim + act_dim;
        self.sub_in.resize(n * cd, 0.0);
        for (k, &i) in sel.iter().enumerate() {
            self.sub_in[k * cd..(k + 1) * cd].copy_from_slice(&input[i * cd..(i + 1) * cd]);
        }
        self.tape.gather_rows(&self.net, sel, &mut self.sub_tape);
        self.dq.clear();
        self.dq.resize(n, dq);
        self.sub_da.resize(n * act_dim, 0.0);
        self.net.backward(
            &self.sub_in,
            n,
            &mut self.sub_tape,
            &self.dq,
            None,
            Some((&mut self.sub_da, obs_dim..cd)),
            par,
        );
        for (k, &i) in sel.iter().enumerate() {
            self.da[i * act_dim..(i + 1) * act_dim].copy_from_slice(&self.sub_da[k * act_dim..(k + 1) * act_dim]);
        }
    }
}
