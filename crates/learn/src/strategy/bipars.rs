//! `bipars`: a learned weight zₖ(s, a) ∈ [0, 1] on each signal, F = λ·Σₖ zₖ(s, a)·ΔΦₖ, after Hu et al.
//! (2020), "Learning to Utilize Shaping Rewards: A New Approach of Reward Shaping" (BiPaRS, NeurIPS).
//! The weights are trained to raise the true return, so that a harmful signal can be weighed down to
//! zero; a true-reward value V₀(s) beside the shaped learner says what the true return is.
//!
//! The upper level of BiPaRS climbs J(θ(z)), the true return of the policy the shaped update leads to.
//! Its first-order gradient is ∇_z J = ∇_θ J · ∂θ′/∂z, with θ′ one shaped update from θ. For a TD
//! update ∂θ′/∂Fᵢ = α∇_θQ(sᵢ, aᵢ), and with ∇_θ J read as the policy-improvement direction
//! Σⱼ A₀(sⱼ, aⱼ)∇_θQ(sⱼ, aⱼ) the product is Σⱼ A₀ⱼ·⟨∇_θQⱼ, ∇_θQᵢ⟩. Departures, declared
//! (docs/decisions.md):
//! - the kernel ⟨∇_θQⱼ, ∇_θQᵢ⟩ is taken as diagonal and constant, so that ∂J/∂Fᵢ ∝ A₀(sᵢ, aᵢ) and
//!   ∂J/∂zₖ(sᵢ, aᵢ) ∝ A₀(sᵢ, aᵢ)·λΔΦᵢₖ: a weight grows where its signal agrees in sign with the true
//!   advantage of the action taken (Hu et al. keep the cross terms through a policy-gradient learner);
//! - A₀ is the one-step true-reward TD error δ₀ = r + γ(1 − terminated)·V₀(s′) − V₀(s), V₀ trained by
//!   TD(0) on the environment reward from the same replay (semi-gradient, V₀(s′) held fixed), so that
//!   it serves DQN and the continuous learners alike; Hu et al.'s PPO uses a true-reward critic the same
//!   way;
//! - K signals get K weights from one network (the paper has one shaping function).
//!
//! F with a weight that depends on the action is not potential-based, so the policy invariance of Ng et
//! al. (1999) does not hold for it (Devlin & Kudenko 2012 keep it for potentials that change with time,
//! not with the action); BiPaRS relies on its upper level instead, and so does this strategy.

use rewardmux_actor::config::{check_hidden_widths, finite, positive};
use serde::{Deserialize, Serialize};
use tch::Tensor;

use super::{BuildContext, ShapingBatch, Strategy, StrategySpec};
use crate::mlp::{Backward, Mlp, OutputActivation, Pass};
use crate::replay::field;
use crate::update_terms::{UpdateMetrics, read, widths};

/// The weight network z(s, a) and the true-reward value V₀(s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Adam learning rate of the weight network (Hu et al. give none for DQN; the selector's 0.002).
    pub lr: f32,
    /// Adam learning rate of the true-reward value V₀.
    pub value_lr: f32,
    /// Hidden widths of both networks.
    pub hidden: Vec<i64>,
    /// Shaping scale factor λ.
    pub scale: f32,
}

impl Default for Config {
    fn default() -> Self {
        Self { lr: 0.002, value_lr: 0.001, hidden: vec![64], scale: 1.0 }
    }
}

impl StrategySpec for Config {
    fn check(&self, _num_signals: usize) -> Result<(), String> {
        positive("lr", self.lr)?;
        positive("value_lr", self.value_lr)?;
        finite("scale", self.scale)?;
        check_hidden_widths(&self.hidden).map_err(|e| format!("weight network {e}"))
    }

    fn build(&self, context: &mut BuildContext<'_>) -> Box<dyn Strategy> {
        let n = context.num_signals;
        let weight_widths = widths(context.obs_dim + context.action_width, &self.hidden, n);
        let value_widths = widths(context.obs_dim, &self.hidden, 1);
        let (layout, rng) = (&mut *context.layout, &mut *context.rng);
        let weights = Mlp::build(layout, "bipars_weight", &weight_widths, OutputActivation::Linear, self.lr, rng);
        let value = Mlp::build(layout, "bipars_value", &value_widths, OutputActivation::Linear, self.value_lr, rng);
        Box::new(LearnedWeights { weights, value, config: self.clone(), passes: None, scratch: Scratch::default() })
    }
}

struct LearnedWeights {
    weights: Mlp,
    value: Mlp,
    config: Config,
    /// The passes of z(s, a), V₀(s) and V₀(s′) for the batch size they were made for.
    passes: Option<(usize, [Pass; 3])>,
    scratch: Scratch,
}

/// CPU buffers of the per-transition arithmetic, reused across updates.
#[derive(Default)]
struct Scratch {
    dphi: Vec<f32>,
    z: Vec<f32>,
    value: Vec<f32>,
    next_value: Vec<f32>,
    delta: Vec<f32>,
    weight_grad: Vec<f32>,
    value_grad: Vec<f32>,
}

impl Strategy for LearnedWeights {
    fn shape(&mut self, batch: &ShapingBatch<'_>, shaping: &mut Vec<f32>, _metrics: &mut UpdateMetrics) {
        let (rows, n) = (batch.rows(), batch.num_signals());
        if self.passes.as_ref().is_some_and(|(size, _)| *size != rows) {
            self.passes = None;
        }
        let (weights, value) = (&self.weights, &self.value);
        let batch_rows = rows as i64;
        let make = || (rows, [weights.pass(batch_rows), value.pass(batch_rows), value.pass(batch_rows)]);
        let passes = &mut self.passes.get_or_insert_with(make).1;
        let [weight_pass, value_pass, next_pass] = passes;
        let (frozen, inputs, s) = (batch.store.frozen_views(), batch.inputs, &mut self.scratch);
        batch.scaled_differences(self.config.scale, &mut s.dphi);
        read(weights.forward_into(frozen, &inputs.obs_action, weight_pass), &mut s.z);
        s.z.iter_mut().for_each(|z| *z = sigmoid(*z));
        read(value.forward_into(frozen, &inputs.obs, value_pass), &mut s.value);
        read(value.forward_into(frozen, &inputs.next_obs, next_pass), &mut s.next_value);
        let (reward, discount) = (batch.staged.field(field::REWARD), batch.staged.field(field::DISCOUNT));
        true_td_differences(reward, discount, &s.value, &s.next_value, &mut s.delta);
        weighted_shaping(&s.z, &s.dphi, n, shaping);
        weight_gradient(&s.z, &s.dphi, &s.delta, n, &mut s.weight_grad);
        // V₀'s squared TD error toward r + γ(1 − terminated)·V₀(s′): gradient 2(V₀ − y)/B = −2δ₀/B.
        s.value_grad.clear();
        s.value_grad.extend(s.delta.iter().map(|&d| -2.0 * d / rows as f32));
        let grads = Some(batch.store.grad_views());
        weights.backward_from(frozen, &inputs.obs_action, weight_pass, &s.weight_grad, grads, false);
        value.backward_from(frozen, &inputs.obs, value_pass, &s.value_grad, grads, false);
    }

    fn products(&self, batch: i64) -> Vec<crate::matmul::Product> {
        let mut products = self.weights.products(batch, Backward::Weights);
        products.extend(self.value.products(batch, Backward::Weights));
        products.extend(self.value.products(batch, Backward::None));
        products
    }

    fn autograd_reference(&self, batch: &ShapingBatch<'_>) -> Option<(Vec<f32>, Option<Tensor>)> {
        let (views, inputs, rows) = (batch.store.online_views(), batch.inputs, batch.rows() as i64);
        let field = |f: usize| Tensor::from_slice(batch.staged.field(f));
        let mut dphi = Vec::new();
        batch.scaled_differences(self.config.scale, &mut dphi);
        let dphi = Tensor::from_slice(&dphi).view([rows, -1]);
        let z = self.weights.forward(views, &inputs.obs_action).sigmoid();
        let value = self.value.forward(views, &inputs.obs).squeeze_dim(1);
        let next_value = self.value.forward(views, &inputs.next_obs).squeeze_dim(1).detach();
        let target = field(field::REWARD) + field(field::DISCOUNT) * next_value;
        let delta = (&target - &value).detach();
        let shaping = (z.detach() * &dphi).sum_dim_intlist(1, false, tch::Kind::Float);
        // The upper level's first-order objective, climbed: −(1/B)·Σᵢ δ₀ᵢ·Σₖ zᵢₖλΔΦᵢₖ.
        let objective = -(delta.unsqueeze(1) * &dphi * &z).sum(tch::Kind::Float) / rows as f64;
        let loss = value.mse_loss(&target, tch::Reduction::Mean) + objective;
        Some((Vec::<f32>::try_from(shaping).unwrap(), Some(loss)))
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// δ₀ = r + γ(1 − terminated)·V₀(s′) − V₀(s) per transition, `discount` = γ(1 − terminated).
pub fn true_td_differences(reward: &[f32], discount: &[f32], value: &[f32], next_value: &[f32], out: &mut Vec<f32>) {
    out.clear();
    let rows = reward.iter().zip(discount).zip(value.iter().zip(next_value));
    out.extend(rows.map(|((&r, &g), (&v, &next))| r + g * next - v));
}

/// Fᵢ = Σₖ zᵢₖ·λΔΦᵢₖ per transition (`z` and `dphi` are `B × n`, row-major).
pub fn weighted_shaping(z: &[f32], dphi: &[f32], n: usize, out: &mut Vec<f32>) {
    out.clear();
    out.extend(z.chunks_exact(n).zip(dphi.chunks_exact(n)).map(|(z, d)| z.iter().zip(d).map(|(z, d)| z * d).sum::<f32>()));
}

/// The gradient of −(1/B)·Σᵢ δ₀ᵢ·Σₖ zᵢₖλΔΦᵢₖ with respect to the weight network's logits, z = σ(logit):
/// −δ₀ᵢ·λΔΦᵢₖ·zᵢₖ(1 − zᵢₖ)/B.
pub fn weight_gradient(z: &[f32], dphi: &[f32], delta: &[f32], n: usize, out: &mut Vec<f32>) {
    let rows = delta.len() as f32;
    out.clear();
    for ((z, d), &delta) in z.chunks_exact(n).zip(dphi.chunks_exact(n)).zip(delta) {
        out.extend(z.iter().zip(d).map(|(&z, &d)| -delta * d * z * (1.0 - z) / rows));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_weight_grows_where_its_signal_agrees_with_the_true_advantage() {
        // Two transitions, two signals at z = 0.5: δ₀ = +1 then −1; signal 0 agrees in sign with δ₀ in
        // both, signal 1 disagrees in both. Descending the gradient raises z₀ and lowers z₁.
        let (z, dphi, delta) = ([0.5, 0.5, 0.5, 0.5], [2.0, -1.0, -2.0, 1.0], [1.0, -1.0]);
        let mut grad = Vec::new();
        weight_gradient(&z, &dphi, &delta, 2, &mut grad);
        assert_eq!(grad, vec![-0.25, 0.125, -0.25, 0.125]);
        let mut shaping = Vec::new();
        weighted_shaping(&z, &dphi, 2, &mut shaping);
        assert_eq!(shaping, vec![0.5, -0.5]);
        let mut td = Vec::new();
        true_td_differences(&[1.0, 0.0], &[0.5, 0.0], &[2.0, 1.0], &[4.0, 9.0], &mut td);
        assert_eq!(td, vec![1.0, -1.0], "a terminal transition (discount 0) does not bootstrap");
    }
}
