//! SAC's losses by autograd, as CleanRL writes them.

use super::*;
use crate::update_terms::Reference;
use tch::Kind;

/// The squashed sample and log π(a|s) of the policy's outputs `raw` at draws `eps`.
fn sample(sac: &Sac, raw: &Tensor, eps: &Tensor) -> (Tensor, Tensor) {
    let a = sac.squash.dims() as i64;
    let (log_min, log_max) = LOG_STD;
    let mean = raw.narrow(1, 0, a);
    let log_std = (raw.narrow(1, a, a).tanh() + 1.0) * (0.5 * (log_max - log_min)) + log_min;
    let std = log_std.exp();
    let u = &mean + &std * eps;
    let normal = -(&u - &mean).square() / (std.square() * 2.0) - &log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
    let t = u.tanh();
    let jacobian = (-t.square() + 1.0) * &sac.squash.half_t + 1e-6;
    let log_pi = normal.sum_dim_intlist(1, false, Kind::Float) - jacobian.log().sum_dim_intlist(1, false, Kind::Float);
    (t * &sac.squash.half_t + &sac.squash.mid_t, log_pi)
}

pub(super) fn of(sac: &Sac, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch) -> Reference {
    let (online, frozen, target) = (store.online_views(), store.frozen_views(), store.target_views());
    let (rows, a) = (batch.batch, sac.squash.dims());
    let (mut next, mut now, mut rng) = (Samples::default(), Samples::default(), sac.noise.clone());
    next.draw(rows, a, &mut rng);
    now.draw(rows, a, &mut rng);
    let eps = |s: &Samples| Tensor::from_slice(&s.eps).view([rows as i64, a as i64]);
    let alpha = sac.alpha(frozen);
    let v_next = tch::no_grad(|| {
        let (action, log_pi) = sample(sac, &sac.actor.forward(frozen, &inputs.next_obs), &eps(&next));
        let input = Tensor::cat(&[&inputs.next_obs, &action], 1);
        let q = |k: usize| sac.critics[k].forward(target, &input).squeeze_dim(1);
        q(0).minimum(&q(1)) - log_pi * alpha
    });
    let q_sa: Vec<Tensor> = (0..2).map(|k| sac.critics[k].forward(online, &inputs.obs_action).squeeze_dim(1)).collect();
    let followed = q_sa[0].minimum(&q_sa[1]);
    let (action, log_pi) = sample(sac, &sac.actor.forward(online, &inputs.obs), &eps(&now));
    let input = Tensor::cat(&[&inputs.obs, &action], 1);
    let q_pi = sac.critics[0].forward(frozen, &input).minimum(&sac.critics[1].forward(frozen, &input)).squeeze_dim(1);
    let mut extra = (&log_pi * alpha - q_pi).mean(Kind::Float);
    if let Some(segment) = sac.log_alpha {
        extra -= (online[segment].exp() * (log_pi.detach() + sac.target_entropy)).mean(Kind::Float);
    }
    Reference { q_sa, followed, v_next, loss: TdLoss::Squared, extra: Some(extra) }
}
