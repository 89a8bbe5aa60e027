//! Export of a trained actor to rail-core's allocation-free [`Actor`], for the ECU (any
//! [`Policy`] with a deterministic MLP path: [`Policy::export_actor`]).
//!
//! The exported network is the actor's deterministic path: both hidden layers and the
//! mean half of the output layer (the log-std half only matters for exploration). The
//! fused MLP stores weights `[in x out]`; rail-core wants `[out][in]` rows, so export
//! transposes. The float results differ from the trained network only by summation
//! order (GEMM blocking vs. rail-core's left-to-right dot products), well inside 1e-5 on
//! actions (a test checks this on recorded observations).

use crate::checkpoint::TensorFile;
use crate::nn::Mlp;
use crate::policy::Policy;
use rail_core::mlp::{Actor, MlpError};
use std::path::Path;

/// Why an actor could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The trained network's shape is not the target's.
    #[error("actor shape {got:?} does not fit rail-core Actor<{want_in}, {want_h}, {want_out}> (needs [{want_in}, {want_h}, {want_h}, 2*{want_out}])")]
    Shape {
        /// Layer widths of the trained actor.
        got: Vec<usize>,
        /// Target input width.
        want_in: usize,
        /// Target hidden width.
        want_h: usize,
        /// Target action width.
        want_out: usize,
    },
    /// rail-core refused the weights.
    #[error("rail-core refused the actor weights: {0}")]
    Core(MlpError),
    /// The checkpoint could not be read.
    #[error("{0}")]
    File(String),
    /// The policy has no deterministic MLP path to export.
    #[error("this policy is not an MLP actor and cannot be exported to rail-core")]
    NotAnMlp,
    /// The actor normalises a layer, which rail-core's actor does not.
    #[error("the actor has layer normalisation, which rail-core's Actor does not compute")]
    LayerNorm,
    /// The actor's hidden nonlinearity is not rail-core's ReLU.
    #[error("the actor's hidden layers use {0:?}; rail-core's Actor computes ReLU only")]
    Activation(crate::nn::Activation),
}

/// `[in x out]` row-major to `[out][in]` rows, keeping only output columns `cols`.
fn rows_of(w: &[f32], in_dim: usize, out_dim: usize, cols: core::ops::Range<usize>) -> Vec<f32> {
    let mut r = Vec::with_capacity(cols.len() * in_dim);
    for o in cols {
        r.extend((0..in_dim).map(|i| w[i * out_dim + o]));
    }
    r
}

/// Write the deterministic path of a trained actor network (`[IN, H, H, 2*OUT]`, outputs
/// `[mean | log_std]`) into `target`.
pub fn export_mlp<const IN: usize, const H: usize, const OUT: usize>(
    actor: &Mlp,
    target: &mut Actor<IN, H, OUT>,
) -> Result<(), ExportError> {
    if actor.sizes() != [IN, H, H, 2 * OUT] {
        return Err(ExportError::Shape { got: actor.sizes(), want_in: IN, want_h: H, want_out: OUT });
    }
    if actor.has_norm() {
        return Err(ExportError::LayerNorm);
    }
    if actor.activation != crate::nn::Activation::Relu {
        return Err(ExportError::Activation(actor.activation));
    }
    let [l1, l2, l3] = [&actor.layers[0], &actor.layers[1], &actor.layers[2]];
    target
        .load(
            &rows_of(&l1.w, IN, H, 0..H),
            &l1.b,
            &rows_of(&l2.w, H, H, 0..H),
            &l2.b,
            &rows_of(&l3.w, H, 2 * OUT, 0..OUT),
            &l3.b[..OUT],
        )
        .map_err(ExportError::Core)
}

/// The deterministic path of `policy` as a heap-allocated rail-core [`Actor`]
/// ([`Policy::export_actor`]).
pub fn export_actor<const IN: usize, const H: usize, const OUT: usize>(
    policy: &impl Policy,
) -> Result<Box<Actor<IN, H, OUT>>, ExportError> {
    policy.export_actor()
}

/// Load the actor of a SAC checkpoint written by [`crate::algo::Sac::save`] into a rail-core
/// [`Actor`], without building the whole agent.
pub fn load_actor_checkpoint<const IN: usize, const H: usize, const OUT: usize>(
    path: &Path,
) -> Result<Box<Actor<IN, H, OUT>>, ExportError> {
    let f = TensorFile::read(path).map_err(|e| ExportError::File(e.to_string()))?;
    let mut mlp = Mlp {
        layers: [(IN, H), (H, H), (H, 2 * OUT)]
            .iter()
            .map(|&(i, o)| crate::nn::Linear { in_dim: i, out_dim: o, w: vec![], b: vec![], norm: None })
            .collect(),
        activation: crate::nn::Activation::Relu,
    };
    f.get_mlp("actor", &mut mlp).map_err(|e| ExportError::File(format!("{}: {e}", path.display())))?;
    // An agent trained on standardised observations: fold the map in, as
    // `Sac::policy_net` does, so the exported actor takes raw observations.
    let cfg: crate::algo::sac::SacConfig =
        f.meta_json("config").map_err(|e| ExportError::File(format!("{}: {e}", path.display())))?;
    if let Some(n) = &cfg.obs_norm {
        mlp = mlp.fold_input_affine(&n.shift, &n.scale);
    }
    let mut a = Box::new(Actor::<IN, H, OUT>::ZERO);
    export_mlp(&mlp, &mut a)?;
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::sac::{Sac, SacConfig};
    use crate::rng::rng_for;

    #[test]
    fn wrong_shape_is_refused_with_both_shapes() {
        let sac = Sac::new(SacConfig { hidden: vec![8, 8], ..SacConfig::default() }).unwrap();
        let e = export_actor::<3, 16, 1>(&sac).unwrap_err().to_string();
        assert!(e.contains("[3, 8, 8, 2]") && e.contains("Actor<3, 16, 1>"), "{e}");
    }

    #[test]
    fn a_normalised_actor_is_refused_not_exported_without_its_norm() {
        let net = crate::nn::Mlp::with_norm(&[4, 8, 8, 4], true, &mut rng_for(0, 0));
        let mut a = Box::new(Actor::<4, 8, 2>::ZERO);
        let e = export_mlp(&net, &mut a).unwrap_err();
        assert!(matches!(e, ExportError::LayerNorm), "{e}");
        let net = crate::nn::Mlp::orthogonal(&[4, 8, 8, 4], crate::nn::Activation::Tanh, 1.0, 1.0, &mut rng_for(0, 0));
        let e = export_mlp(&net, &mut a).unwrap_err();
        assert!(matches!(e, ExportError::Activation(crate::nn::Activation::Tanh)), "{e}");
    }

    #[test]
    fn small_export_matches_the_fused_network() {
        let sac = Sac::new(SacConfig { obs_dim: 4, act_dim: 2, hidden: vec![8, 8], seed: 2, ..SacConfig::default() })
            .unwrap();
        let a = export_actor::<4, 8, 2>(&sac).unwrap();
        let mut sac = sac;
        let mut rng = rng_for(0, 0);
        let mut out = [0.0f32; 2];
        for k in 0..20 {
            let x = [k as f32 * 0.1 - 1.0, 0.5, -0.25 * k as f32, 1.0];
            sac.act(&x, true, &mut rng, &mut out);
            let e = a.act(&x);
            for (p, q) in out.iter().zip(e) {
                assert!((p - q).abs() < 1e-5, "{p} vs {q}");
            }
        }
    }
}
