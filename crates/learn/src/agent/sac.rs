//! SAC (Haarnoja et al. 2018): a tanh-squashed Gaussian policy that samples its own actions, twin
//! critics whose smaller target bootstraps with the entropy bonus −α·log π(a′|s′), and the temperature
//! α tuned toward a target entropy. Networks, the log σ squashing and the defaults are CleanRL's
//! `sac_continuous_action.py`; every part steps at every update, as Stable-Baselines3's SAC.
//!
//! Decided:
//! - The selector's TD difference δ (and ASR's Q) is min(Q₁, Q₂)(s, a): the value SAC's actor climbs.
//! - One update takes one sample per state for the actor's loss and α's (Stable-Baselines3), where
//!   CleanRL draws again for α; α's loss is CleanRL's −α·(log π + H̄), whose gradient in log α is
//!   −α·mean(log π + H̄).
//! - The losses are taken at this update's parameters and stepped together (as DDPG's here): the actor
//!   sees the critics before their step, SB3's the critics after.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_actor::config::{positive, unit_rate};
use rewardmux_actor::policy::{ActingSpec, ExplorationSpec};
use rewardmux_envs::Space;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use super::actor_critic::{critic_input, fill_critic_input};
use super::registry::{Common, LearnerContext, LearnerSpec, hidden_widths};
use crate::LearnError;
use crate::mlp::{Backward, Mlp, OutputActivation, Pass};
use crate::params::{NetworkInit, ParamStore};
use crate::replay::StagedBatch;
use crate::td::{TdLoss, td_loss};
use crate::update_terms::{Inputs, TdStep, UpdateMetrics, ValueLearner, ValueNumbers, read, widths};

mod sampling;

use sampling::{Samples, Squash};

/// CleanRL's range of log σ.
const LOG_STD: (f64, f64) = (-5.0, 2.0);

/// SAC hyperparameters; defaults are CleanRL's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Hidden widths of the policy and of each critic (256, 256).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the critics (1e-3).
    pub critic_lr: f32,
    /// Adam learning rate of the policy (3e-4).
    pub actor_lr: f32,
    /// Adam learning rate of log α (1e-3, CleanRL's critic rate).
    pub alpha_lr: f32,
    /// A fixed temperature α; unset: α is tuned from 1 toward `target_entropy`.
    pub alpha: Option<f64>,
    /// The entropy α is tuned toward; unset: −(action dimensions).
    pub target_entropy: Option<f64>,
    /// Discount factor γ (0.99).
    pub gamma: f32,
    /// Polyak rate τ of the target critics (0.005).
    pub tau: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Replay capacity in transitions (1 000 000).
    pub replay_capacity: usize,
    /// Parameter initialisation of every network of the run (the selector's too).
    pub init: NetworkInit,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            critic_lr: 1e-3,
            actor_lr: 3e-4,
            alpha_lr: 1e-3,
            alpha: None,
            target_entropy: None,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            replay_capacity: 1_000_000,
            init: NetworkInit::Pytorch,
        }
    }
}

impl LearnerSpec for Config {
    fn discrete(&self) -> bool {
        false
    }

    fn acting(&self) -> ActingSpec {
        let exploration = ExplorationSpec::TanhGaussian { log_std_min: LOG_STD.0, log_std_max: LOG_STD.1 };
        ActingSpec { hidden: hidden_widths(&self.hidden), exploration, heads: None }
    }

    fn common(&self) -> Common {
        common_of!(self)
    }

    fn check(&self) -> Result<(), String> {
        self.alpha.map_or(Ok(()), |alpha| positive("alpha", alpha))?;
        if let Some(entropy) = self.target_entropy.filter(|e| !e.is_finite()) {
            return Err(format!("target_entropy {entropy} must be finite"));
        }
        unit_rate("tau", self.tau)
    }

    fn unset_settings(&self) -> &'static [(&'static str, &'static str)] {
        &[
            ("alpha = 0.2", "α is tuned from 1 toward target_entropy"),
            ("target_entropy = -1.0", "−(action dimensions)"),
        ]
    }

    fn build(&self, context: &mut LearnerContext<'_>) -> Box<dyn ValueLearner> {
        let Space::Box { low, high } = context.action_space else { unreachable!("checked: continuous actions") };
        let (obs_dim, a, hidden) = (context.obs_dim, low.len(), &self.hidden);
        let actor_widths = widths(obs_dim, hidden, 2 * a);
        let actor = Mlp::build(context.layout, "actor", &actor_widths, OutputActivation::Linear, self.actor_lr, context.rng);
        let critic_widths = widths(obs_dim + a, hidden, 1);
        let critic = |layout: &mut _, name, rng: &mut _| {
            Mlp::build(layout, name, &critic_widths, OutputActivation::Linear, self.critic_lr, rng)
        };
        let critics = [critic(context.layout, "critic", context.rng), critic(context.layout, "critic2", context.rng)];
        let log_alpha = self.alpha.is_none().then(|| context.layout.add_constant("log_alpha", vec![1], self.alpha_lr, 0.0));
        let bounds: Vec<(f32, f32)> = low.iter().copied().zip(high.iter().copied()).collect();
        Box::new(Sac {
            actor,
            critics,
            log_alpha,
            fixed_alpha: self.alpha.unwrap_or(1.0),
            target_entropy: self.target_entropy.unwrap_or(-(a as f64)),
            tau: self.tau,
            squash: Squash::of(&bounds),
            // Seeded from the initialisation's generator, so from the run's seed.
            noise: ChaCha8Rng::from_rng(context.rng),
            passes: None,
        })
    }
}

const NOISE_POSITION: &str = "sac/noise_word_pos";

/// The SAC update.
struct Sac {
    actor: Mlp,
    critics: [Mlp; 2],
    /// The segment of log α when α is tuned.
    log_alpha: Option<usize>,
    fixed_alpha: f64,
    target_entropy: f64,
    tau: f64,
    squash: Squash,
    /// The generator of the update's policy samples (at s′ for the target, at s for the losses).
    noise: ChaCha8Rng,
    passes: Option<Passes>,
}

/// The buffers of one batch size.
struct Passes {
    batch: usize,
    actor_next: Pass,
    actor: Pass,
    /// Each critic at (s, a), each target critic at (s′, a′), each critic at (s, a_π).
    value: [Pass; 2],
    next_value: [Pass; 2],
    at_policy: [Pass; 2],
    next_input: Tensor,
    policy_input: Tensor,
    next: Samples,
    now: Samples,
    /// Per critic: Q(s, a), Q′(s′, a′), Q(s, a_π) and the TD gradient.
    q: [Vec<f32>; 2],
    q_next: [Vec<f32>; 2],
    q_pi: [Vec<f32>; 2],
    td_grad: [Vec<f32>; 2],
    /// α at this update.
    alpha: f64,
}

impl Passes {
    fn of<'a>(slot: &'a mut Option<Passes>, s: &Sac, obs_dim: usize, batch: usize) -> &'a mut Passes {
        if slot.as_ref().is_some_and(|p| p.batch != batch) {
            *slot = None;
        }
        slot.get_or_insert_with(|| {
            let b = batch as i64;
            let input = || critic_input(b, obs_dim + s.squash.dims());
            let passes = || [s.critics[0].pass(b), s.critics[1].pass(b)];
            Passes {
                batch,
                actor_next: s.actor.pass(b),
                actor: s.actor.pass(b),
                value: passes(),
                next_value: passes(),
                at_policy: passes(),
                next_input: input(),
                policy_input: input(),
                next: Samples::default(),
                now: Samples::default(),
                q: Default::default(),
                q_next: Default::default(),
                q_pi: Default::default(),
                td_grad: Default::default(),
                alpha: 1.0,
            }
        })
    }
}

impl Sac {
    /// α = exp(log α) with the `views` (or the fixed α).
    fn alpha(&self, views: &[Tensor]) -> f64 {
        self.log_alpha.map_or(self.fixed_alpha, |segment| views[segment].double_value(&[0]).exp())
    }

    /// The policy's samples at `obs` with the `views` into `samples` (its draws already in place).
    fn sample(&self, views: &[Tensor], obs: &Tensor, pass: &mut Pass, samples: &mut Samples) {
        read(self.actor.forward_into(views, obs, pass), &mut samples.outputs);
        samples.sample(&self.squash);
    }

    /// ∂L/∂(actor outputs) (`B × 2A`) of L = mean(α·log π − min Q(s, a_π)) from ∂L/∂a (`grad_action`,
    /// `B × A`, through the critics). With u = μ + σε: ∂log π/∂uⱼ = 2·halfⱼ·tⱼ(1 − tⱼ²)/(halfⱼ(1 − tⱼ²) + 10⁻⁶)
    /// (the density's own term has no gradient in μ or σ at a fixed ε), ∂a/∂u = half·(1 − t²),
    /// ∂log π/∂log σ = −1 directly, and log σ = min + (max − min)(tanh z + 1)/2.
    fn actor_output_grad(&self, p: &Passes, grad_action: &[f32], out: &mut Vec<f32>) {
        let (a, rows, alpha) = (self.squash.dims(), p.batch, p.alpha as f32);
        let (log_min, log_max) = (LOG_STD.0 as f32, LOG_STD.1 as f32);
        let scale = 1.0 / rows as f32;
        out.clear();
        out.resize(rows * 2 * a, 0.0);
        for r in 0..rows {
            for j in 0..a {
                let i = r * a + j;
                let (t, half) = (p.now.tanh[i], self.squash.half[j]);
                let jacobian = half * (1.0 - t * t);
                let grad_u = alpha * scale * 2.0 * t * jacobian / (jacobian + 1e-6) + grad_action[i] * jacobian;
                let grad_log_std = -alpha * scale + grad_u * p.now.std[i] * p.now.eps[i];
                let z = p.now.outputs[r * 2 * a + a + j].tanh();
                out[r * 2 * a + j] = grad_u;
                out[r * 2 * a + a + j] = grad_log_std * 0.5 * (log_max - log_min) * (1.0 - z * z);
            }
        }
    }
}

impl ValueLearner for Sac {
    fn forward(&mut self, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch, _: u64, out: &mut ValueNumbers) {
        let (frozen, target) = (store.frozen_views(), store.target_views());
        let mut passes = self.passes.take();
        let p = Passes::of(&mut passes, self, batch.obs_dim, batch.batch);
        p.alpha = self.alpha(frozen);
        let (rows, a) = (batch.batch, self.squash.dims());
        p.next.draw(rows, a, &mut self.noise);
        p.now.draw(rows, a, &mut self.noise);
        // The target: min Q′(s′, a′) − α·log π(a′|s′), a′ from the current policy.
        self.sample(frozen, &inputs.next_obs, &mut p.actor_next, &mut p.next);
        let action = |host: &[f32]| Tensor::from_slice(host).view([rows as i64, a as i64]);
        fill_critic_input(&mut p.next_input, &inputs.next_obs, &action(&p.next.action));
        for k in 0..2 {
            read(self.critics[k].forward_into(target, &p.next_input, &mut p.next_value[k]), &mut p.q_next[k]);
            read(self.critics[k].forward_into(frozen, &inputs.obs_action, &mut p.value[k]), &mut p.q[k]);
        }
        let (alpha, next_log_pi) = (p.alpha as f32, &p.next.log_pi);
        out.v_next.clear();
        out.v_next.extend((0..rows).map(|r| p.q_next[0][r].min(p.q_next[1][r]) - alpha * next_log_pi[r]));
        out.q_sa.clear();
        out.q_sa.extend(p.q[0].iter().zip(&p.q[1]).map(|(&q1, &q2)| q1.min(q2)));
        // The policy's loss at s.
        self.sample(frozen, &inputs.obs, &mut p.actor, &mut p.now);
        fill_critic_input(&mut p.policy_input, &inputs.obs, &action(&p.now.action));
        for k in 0..2 {
            read(self.critics[k].forward_into(frozen, &p.policy_input, &mut p.at_policy[k]), &mut p.q_pi[k]);
        }
        self.passes = passes;
    }

    fn backward(
        &mut self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        step: &TdStep<'_>,
        metrics: &mut UpdateMetrics,
    ) {
        let mut passes = self.passes.take();
        let p = Passes::of(&mut passes, self, batch.obs_dim, batch.batch);
        let (frozen, grads, rows) = (store.frozen_views(), store.grad_views(), batch.batch);
        let mut td = 0.0;
        for k in 0..2 {
            td += td_loss(&p.q[k], step.target, TdLoss::Squared, &mut p.td_grad[k]) / 2.0;
            self.critics[k].backward_from(frozen, &inputs.obs_action, &mut p.value[k], &p.td_grad[k], Some(grads), false);
        }
        metrics.td_loss = td;
        // L = mean(α·log π − min(Q₁, Q₂)(s, a_π)): the smaller critic of each row takes −1/B.
        let alpha = p.alpha as f32;
        let smaller: Vec<bool> = (0..rows).map(|r| p.q_pi[0][r] <= p.q_pi[1][r]).collect();
        let loss: f64 = (0..rows).map(|r| f64::from(alpha * p.now.log_pi[r] - p.q_pi[0][r].min(p.q_pi[1][r]))).sum();
        metrics.actor_loss = loss / rows as f64;
        let (d, a) = (batch.obs_dim as i64, self.squash.dims() as i64);
        let mut grad_action = vec![0.0f32; rows * a as usize];
        for k in 0..2 {
            let chosen: Vec<f32> = smaller.iter().map(|&s| if s == (k == 0) { -1.0 / rows as f32 } else { 0.0 }).collect();
            let critic = &self.critics[k];
            let input = critic.backward_from(frozen, &p.policy_input, &mut p.at_policy[k], &chosen, None, true);
            let mut host = Vec::new();
            read(&input.expect("the input gradient was asked for").narrow(1, d, a).contiguous(), &mut host);
            grad_action.iter_mut().zip(&host).for_each(|(g, h)| *g += h);
        }
        let mut grad_out = Vec::new();
        self.actor_output_grad(p, &grad_action, &mut grad_out);
        self.actor.backward_from(frozen, &inputs.obs, &mut p.actor, &grad_out, Some(grads), false);
        if let Some(segment) = self.log_alpha {
            // ∂/∂log α of −α·mean(log π + H̄), log π taken as a constant.
            let mean = p.now.log_pi.iter().map(|&l| f64::from(l) + self.target_entropy).sum::<f64>() / rows as f64;
            let _ = grads[segment].shallow_clone().fill_(-p.alpha * mean);
        }
        self.passes = passes;
    }

    fn has_target(&self) -> bool {
        true
    }

    fn update_targets(&self, store: &mut ParamStore, _updates: u64) {
        store.polyak_update(self.tau);
    }

    fn products(&self, batch: i64, _update: u64) -> Vec<crate::matmul::Product> {
        let (actor, critic) = (&self.actor, &self.critics[0]);
        let forward = critic.products(batch, Backward::None);
        [
            actor.products(batch, Backward::None),
            [forward.clone(), forward.clone(), critic.products(batch, Backward::Weights)].concat(),
            [forward.clone(), forward.clone(), critic.products(batch, Backward::Weights)].concat(),
            actor.products(batch, Backward::None),
            [forward.clone(), critic.products(batch, Backward::Input)].concat(),
            [forward, critic.products(batch, Backward::Input)].concat(),
            actor.products(batch, Backward::Weights),
        ]
        .concat()
    }

    fn policy_outputs(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        let raw = self.actor.forward(store.online_views(), obs);
        let a = self.squash.dims() as i64;
        let (log_min, log_max) = LOG_STD;
        let log_std = (raw.narrow(1, a, a).tanh() + 1.0) * (0.5 * (log_max - log_min)) + log_min;
        Tensor::cat(&[raw.narrow(1, 0, a), log_std], 1)
    }

    fn greedy_action_input(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        let a = self.squash.dims() as i64;
        self.actor.forward(store.online_views(), obs).narrow(1, 0, a).tanh() * &self.squash.half_t + &self.squash.mid_t
    }

    fn q_sa_with_graph(&self, store: &ParamStore, inputs: &Inputs, _action_index: &[i64]) -> Tensor {
        let q = |k: usize| self.critics[k].forward(store.online_views(), &inputs.obs_action);
        q(0).minimum(&q(1)).squeeze_dim(1)
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        vec![crate::rng_position::save(NOISE_POSITION, &self.noise)]
    }

    fn load_state(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        crate::rng_position::restore(tensors, NOISE_POSITION, &mut self.noise)
    }

    fn autograd_reference(
        &self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        _: u64,
    ) -> crate::update_terms::Reference {
        reference::of(self, store, inputs, batch)
    }
}

mod reference;
