//! The fused MLP and the SAC update checked against candle's autograd: the same networks
//! with the same weights, inputs and noise must give the same outputs and gradients to
//! ~1e-4 relative.

use candle_core::{Device, Tensor, Var};
use rail_train::algo::BehaviourCloning;
use rail_train::nn::gemm::Par;
use rail_train::nn::{Activation, Mlp, Tape};
use rail_train::rng::rng_for;
use rail_train::ObsNorm;
use rail_train::{Batch, Sac, SacConfig};
use rand::Rng;

type R<T> = candle_core::Result<T>;

struct CNet {
    vars: Vec<(Var, Var)>,
    /// Per layer, the layer normalisation's gains and offsets.
    norms: Vec<Option<(Var, Var)>>,
    /// Hidden layers use tanh instead of ReLU.
    tanh: bool,
}

/// Layer norm in candle ops, as PyTorch's `nn.LayerNorm` over the last dimension.
fn layer_norm(h: &Tensor, g: &Tensor, b: &Tensor) -> R<Tensor> {
    let c = h.broadcast_sub(&h.mean_keepdim(1)?)?;
    let var = c.sqr()?.mean_keepdim(1)?;
    c.broadcast_div(&(var + f64::from(rail_train::nn::LAYER_NORM_EPS))?.sqrt()?)?.broadcast_mul(g)?.broadcast_add(b)
}

/// Gains and offsets away from their identity start, so a test sees them act.
fn jitter_norms(net: &mut Mlp, rng: &mut impl Rng) {
    for l in &mut net.layers {
        if let Some(n) = &mut l.norm {
            n.g.iter_mut().for_each(|g| *g = rng.random_range(0.5..1.5));
            n.b.iter_mut().for_each(|b| *b = rng.random_range(-0.3..0.3));
        }
    }
}

impl CNet {
    fn from(net: &Mlp, dev: &Device) -> R<Self> {
        let vars = net
            .layers
            .iter()
            .map(|l| {
                Ok((
                    Var::from_tensor(&Tensor::from_slice(&l.w, (l.in_dim, l.out_dim), dev)?)?,
                    Var::from_tensor(&Tensor::from_slice(&l.b, l.out_dim, dev)?)?,
                ))
            })
            .collect::<R<_>>()?;
        let norms = net
            .layers
            .iter()
            .map(|l| {
                l.norm
                    .as_ref()
                    .map(|n| {
                        Ok((
                            Var::from_tensor(&Tensor::from_slice(&n.g, l.out_dim, dev)?)?,
                            Var::from_tensor(&Tensor::from_slice(&n.b, l.out_dim, dev)?)?,
                        ))
                    })
                    .transpose()
            })
            .collect::<R<_>>()?;
        Ok(Self { vars, norms, tanh: net.activation == Activation::Tanh })
    }

    fn forward(&self, x: &Tensor) -> R<Tensor> {
        let mut h = x.clone();
        let last = self.vars.len() - 1;
        for (i, (w, b)) in self.vars.iter().enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if let Some((g, nb)) = &self.norms[i] {
                h = layer_norm(&h, g.as_tensor(), nb.as_tensor())?;
            }
            if i != last {
                h = if self.tanh { h.tanh()? } else { h.relu()? };
            }
        }
        Ok(h)
    }

    /// Gradients in the order of `Mlp::params` (w0, b0, [g0, beta0,] w1, b1, ...).
    fn grads(&self, g: &candle_core::backprop::GradStore) -> R<Vec<Vec<f32>>> {
        let mut out = Vec::new();
        for ((w, b), n) in self.vars.iter().zip(&self.norms) {
            let mut vs = vec![w, b];
            if let Some((ng, nb)) = n {
                vs.extend([ng, nb]);
            }
            for v in vs {
                out.push(g.get(v.as_tensor()).expect("parameter has a gradient").flatten_all()?.to_vec1::<f32>()?);
            }
        }
        Ok(out)
    }
}

fn assert_close(ours: &[f32], reference: &[f32], what: &str) {
    assert_eq!(ours.len(), reference.len(), "{what}: length");
    let scale = reference.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    let err = ours.iter().zip(reference).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(err <= 1e-4 * scale, "{what}: max abs error {err} vs scale {scale}");
}

fn assert_grads(ours: &Mlp, reference: &[Vec<f32>], what: &str) {
    assert_eq!(ours.params().count(), reference.len(), "{what}: tensor count");
    for (i, (g, r)) in ours.params().zip(reference).enumerate() {
        assert_close(g, r, &format!("{what} tensor {i}"));
    }
}

#[test]
fn mlp_forward_and_backward_match_candle() -> R<()> {
    mlp_case(false, Activation::Relu)
}

/// Tanh hidden layers (PPO's networks), plain and normalised.
#[test]
fn tanh_mlp_forward_and_backward_match_candle() -> R<()> {
    mlp_case(false, Activation::Tanh)?;
    mlp_case(true, Activation::Tanh)
}

/// Layer-normalised hidden layers: outputs, parameter and input gradients, and a
/// backward pass over a gathered subset of rows (as the actor's pass through the
/// smaller critic takes it).
#[test]
fn layer_norm_mlp_forward_and_backward_match_candle() -> R<()> {
    mlp_case(true, Activation::Relu)
}

fn mlp_case(ln: bool, activation: Activation) -> R<()> {
    let dev = Device::Cpu;
    let mut rng = rng_for(1, 0);
    let mut net = Mlp::with_norm(&[7, 64, 48, 5], ln, &mut rng);
    net.activation = activation;
    jitter_norms(&mut net, &mut rng);
    assert_eq!(net.has_norm(), ln);
    let rows = 33;
    let x: Vec<f32> = (0..rows * 7).map(|_| rng.random_range(-2.0..2.0)).collect();
    let dy: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-1.0..1.0)).collect();

    let mut tape = Tape::new(&net, rows);
    let y = net.forward(&x, rows, &mut tape, Par::Seq).to_vec();
    let mut g = net.zeros_like();
    let mut dx = vec![0.0f32; rows * 3];
    net.backward(&x, rows, &mut tape, &dy, Some(&mut g), Some((&mut dx, 4..7)), Par::Seq);

    let c = CNet::from(&net, &dev)?;
    let xv = Var::from_tensor(&Tensor::from_slice(&x, (rows, 7), &dev)?)?;
    let yc = c.forward(xv.as_tensor())?;
    assert_close(&y, &yc.flatten_all()?.to_vec1::<f32>()?, "output");
    let loss = (yc * Tensor::from_slice(&dy, (rows, 5), &dev)?)?.sum_all()?;
    let grads = loss.backward()?;
    assert_grads(&g, &c.grads(&grads)?, "mlp");
    let dxc = grads.get(xv.as_tensor()).unwrap().narrow(1, 4, 3)?.flatten_all()?.to_vec1::<f32>()?;
    assert_close(&dx, &dxc, "input gradient columns 4..7");

    // Rows 2, 5 and 30 alone, from the gathered tape: the same input gradients.
    let idx = [2usize, 5, 30];
    let mut sub = Tape::default();
    net.forward(&x, rows, &mut tape, Par::Seq);
    tape.gather_rows(&net, &idx, &mut sub);
    let sub_x: Vec<f32> = idx.iter().flat_map(|&i| x[i * 7..(i + 1) * 7].to_vec()).collect();
    let sub_dy: Vec<f32> = idx.iter().flat_map(|&i| dy[i * 5..(i + 1) * 5].to_vec()).collect();
    let mut sub_dx = vec![0.0f32; idx.len() * 3];
    net.backward(&sub_x, idx.len(), &mut sub, &sub_dy, None, Some((&mut sub_dx, 4..7)), Par::Seq);
    let want: Vec<f32> = idx.iter().flat_map(|&i| dx[i * 3..(i + 1) * 3].to_vec()).collect();
    assert_close(&sub_dx, &want, "input gradient of gathered rows");
    Ok(())
}

/// The actor's tanh-Gaussian sample and log-density in candle ops.
fn policy(actor: &CNet, obs: &Tensor, eps: &Tensor, ad: usize) -> R<(Tensor, Tensor)> {
    let out = actor.forward(obs)?;
    let mean = out.narrow(1, 0, ad)?;
    let log_std = out.narrow(1, ad, ad)?.clamp(-20f32, 2f32)?;
    let u = (mean + (log_std.exp()? * eps)?)?;
    let a = u.tanh()?;
    let normal = ((eps.sqr()? * -0.5)? - log_std)?.affine(1.0, -0.918_938_5)?;
    // log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
    let sp = (u.affine(-2.0, 0.0)?.exp()? + 1.0)?.log()?;
    let corr = ((u.neg()? - sp)? + std::f64::consts::LN_2)?.affine(2.0, 0.0)?;
    let logp = (normal - corr)?.sum_keepdim(1)?;
    Ok((a, logp))
}

fn critic_in(obs: &Tensor, act: &Tensor) -> R<Tensor> {
    Tensor::cat(&[obs, act], 1)
}

#[test]
fn sac_update_gradients_match_candle() -> R<()> {
    sac_update_case(0.0, None, false)
}

/// Layer-normalised critics (`critic_layer_norm`): the same update through the norm.
#[test]
fn sac_update_with_critic_layer_norm_gradients_match_candle() -> R<()> {
    sac_update_case(0.0, None, true)
}

/// Standardised observations: the reference sees `(s - shift) / scale` directly.
#[test]
fn sac_update_with_obs_norm_gradients_match_candle() -> R<()> {
    sac_update_case(0.7, Some(ObsNorm { shift: vec![0.1, -0.3, 0.5], scale: vec![0.5, 2.0, 0.25] }), false)
}

/// The behaviour-cloning term on human rows, `w_bc * sum_demo ||tanh(mu) - a||^2 / n_demo`,
/// added to the actor loss.
#[test]
fn sac_update_with_bc_term_gradients_match_candle() -> R<()> {
    sac_update_case(0.7, None, false)
}

fn sac_update_case(bc_weight: f32, obs_norm: Option<ObsNorm>, ln: bool) -> R<()> {
    let dev = Device::Cpu;
    let (od, ad, b) = (3usize, 2usize, 24usize);
    let cfg = SacConfig {
        obs_dim: od,
        act_dim: ad,
        hidden: vec![32, 32],
        seed: 4,
        init_alpha: 0.3,
        obs_norm: obs_norm.clone(),
        critic_layer_norm: ln,
        ..SacConfig::default()
    };
    let mut sac = Sac::new(cfg.clone()).expect("valid config");
    if bc_weight > 0.0 {
        sac.add_actor_loss(Box::new(BehaviourCloning::new(bc_weight).expect("valid weight")));
    }
    // Targets differ from the critics, as they do after some training.
    let mut r = rng_for(8, 0);
    let mut t0 = Mlp::with_norm(&[od + ad, 32, 32, 1], ln, &mut r);
    let mut t1 = Mlp::with_norm(&[od + ad, 32, 32, 1], ln, &mut r);
    let (a0, mut c0, mut c1) = (sac.actor().clone(), sac.critic(0).clone(), sac.critic(1).clone());
    assert_eq!(c0.has_norm(), ln);
    for n in [&mut t0, &mut t1, &mut c0, &mut c1] {
        jitter_norms(n, &mut r);
    }
    sac.set_params(a0.clone(), [c0.clone(), c1.clone()], [t0.clone(), t1.clone()], 0.3f32.ln());

    let mut batch = Batch::with_capacity(b, od, ad);
    for v in batch.obs.iter_mut().chain(batch.next_obs.iter_mut()).chain(batch.actions.iter_mut()) {
        *v = r.random_range(-1.0..1.0);
    }
    for (i, v) in batch.rewards.iter_mut().enumerate() {
        *v = r.random_range(-3.0..1.0);
        batch.terminated[i] = (i % 5 == 0) as u8 as f32;
        batch.weights[i] = r.random_range(0.2..1.0);
        batch.takeover[i] = (i % 3 != 1) as u8 as f32;
    }
    let noise: Vec<f32> = (0..2 * b * ad).map(|_| r.random_range(-2.0..2.0)).collect();
    let stats = sac.update_with_noise(&batch, &noise);
    let (actor_g, g0, g1) = sac.last_grads();

    let t = |v: &[f32], c: usize| Tensor::from_slice(v, (v.len() / c, c), &dev);
    let seen = |v: &[f32]| -> Vec<f32> {
        match &obs_norm {
            Some(n) => v.iter().enumerate().map(|(k, &x)| (x - n.shift[k % od]) / n.scale[k % od]).collect(),
            None => v.to_vec(),
        }
    };
    let (obs, next_obs, acts) = (t(&seen(&batch.obs), od)?, t(&seen(&batch.next_obs), od)?, t(&batch.actions, ad)?);
    let (rew, term, w) = (t(&batch.rewards, 1)?, t(&batch.terminated, 1)?, t(&batch.weights, 1)?);
    let eps_s = t(&noise[..b * ad], ad)?;
    let eps_n = t(&noise[b * ad..], ad)?;
    let alpha = 0.3f64;

    // Critic loss with the pre-update networks.
    let actor = CNet::from(&a0, &dev)?;
    let (na, nlogp) = policy(&actor, &next_obs, &eps_n, ad)?;
    let (tc0, tc1) = (CNet::from(&t0, &dev)?, CNet::from(&t1, &dev)?);
    let nin = critic_in(&next_obs, &na)?;
    let next_q = (tc0.forward(&nin)?.minimum(&tc1.forward(&nin)?)? - (nlogp * alpha)?)?;
    let y = (rew + ((term.affine(-1.0, 1.0)? * next_q)? * 0.99)?)?.detach();
    let (cc0, cc1) = (CNet::from(&c0, &dev)?, CNet::from(&c1, &dev)?);
    let cin = critic_in(&obs, &acts)?;
    let mut critic_loss = Tensor::zeros((), candle_core::DType::F32, &dev)?;
    for c in [&cc0, &cc1] {
        let d = (c.forward(&cin)? - &y)?;
        critic_loss = (critic_loss + ((d.sqr()? * &w)?.mean_all()? * 0.5)?)?;
    }
    assert!((critic_loss.to_scalar::<f32>()? - stats.critic_loss).abs() < 1e-4 * stats.critic_loss.abs().max(1.0));
    let grads = critic_loss.backward()?;
    assert_grads(g0, &cc0.grads(&grads)?, "critic 0");
    assert_grads(g1, &cc1.grads(&grads)?, "critic 1");

    // Actor loss against the critics after their step (as SB3 does).
    let (uc0, uc1) = (CNet::from(sac.critic(0), &dev)?, CNet::from(sac.critic(1), &dev)?);
    let (pa, logp) = policy(&actor, &obs, &eps_s, ad)?;
    let pin = critic_in(&obs, &pa)?;
    let qmin = uc0.forward(&pin)?.minimum(&uc1.forward(&pin)?)?;
    let mut actor_loss = ((logp.clone() * alpha)? - qmin)?.mean_all()?;
    if bc_weight > 0.0 {
        let n_demo = batch.takeover.iter().sum::<f32>() as f64;
        let demo = t(&batch.takeover, 1)?;
        let mean_a = actor.forward(&obs)?.narrow(1, 0, ad)?.tanh()?;
        let sq = (mean_a - &acts)?.sqr()?.broadcast_mul(&demo)?.sum_all()?;
        actor_loss = (actor_loss + (sq * (bc_weight as f64 / n_demo))?)?;
        assert_eq!(batch.human_rows(), 16);
        assert_eq!(stats.aux.len(), 1);
        assert!(stats.aux[0].0 == "bc_loss" && stats.aux[0].1 > 0.0, "{:?}", stats.aux);
    }
    assert!((actor_loss.to_scalar::<f32>()? - stats.actor_loss).abs() < 1e-4 * stats.actor_loss.abs().max(1.0));
    let grads = actor_loss.backward()?;
    assert_grads(actor_g.expect("actor gradients after an update"), &actor.grads(&grads)?, "actor");

    // Entropy coefficient: the first Adam step moves log(alpha) by lr against the sign of
    // its gradient -(mean log pi + target_entropy).
    let mean_logp = logp.mean_all()?.to_scalar::<f32>()?;
    let g_alpha = -(mean_logp - ad as f32);
    let want = 0.3f32.ln() - 1e-3 * g_alpha.signum();
    assert!((sac.alpha().ln() - want).abs() < 1e-5, "log alpha {} vs {want}", sac.alpha().ln());
    Ok(())
}

/// `J v` of the forward-mode pass against candle's reverse mode: for a random output
/// weighting `u`, `u . (J v)` must equal `(J^T u) . v`, candle's gradient of `u . f`
/// dotted with the direction.
#[test]
fn the_jacobian_vector_product_matches_candle() -> R<()> {
    for act in [Activation::Tanh, Activation::Relu] {
        let dev = Device::Cpu;
        let mut rng = rng_for(17, 0);
        let net = Mlp { activation: act, ..Mlp::new(&[5, 7, 6, 3], &mut rng) };
        let mut dir = net.zeros_like();
        for p in dir.params_mut() {
            p.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        }
        let rows = 9;
        let x: Vec<f32> = (0..rows * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let u: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = Tape::default();
        net.forward(&x, rows, &mut tape, Par::Seq);
        let mut jv = Vec::new();
        net.jvp(&x, rows, &tape, &dir, &mut jv, Par::Seq);
        let ours: f64 = jv.iter().zip(&u).map(|(&a, &b)| a as f64 * b as f64).sum();
        let c = CNet::from(&net, &dev)?;
        let y = c.forward(&Tensor::from_slice(&x, (rows, 5), &dev)?)?;
        let loss = (y * Tensor::from_slice(&u, (rows, 3), &dev)?)?.sum_all()?;
        let g = c.grads(&loss.backward()?)?;
        let theirs: f64 = g
            .iter()
            .zip(dir.params())
            .map(|(gt, dt)| gt.iter().zip(dt).map(|(&a, &b)| a as f64 * b as f64).sum::<f64>())
            .sum();
        assert!((ours - theirs).abs() <= 1e-4 * theirs.abs().max(1.0), "{act:?}: u.Jv {ours} vs candle {theirs}");
    }
    Ok(())
}
