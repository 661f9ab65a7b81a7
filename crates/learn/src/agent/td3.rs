//! TD3 (Fujimoto et al. 2018): DDPG's actor with twin critics whose smaller target bootstraps,
//! target-policy smoothing (clipped noise on the target actor's action), and the actor and the targets
//! updated every `policy_delay` updates; Gaussian exploration noise. Defaults are CleanRL's
//! `td3_continuous_action.py`.
//!
//! Decided:
//! - The selector's TD difference δ (and ASR's Q) is the first critic's: TD3's actor climbs Q₁, so the
//!   selector explains the TD error of the value the policy follows.
//! - Between its delayed steps the actor's Adam state waits (parameters, moments and step count), as a
//!   separate PyTorch optimiser stepped only then would; `actor_loss` reports its last step's loss.
//! - `td_loss` is the mean of the two critics' losses; each critic's gradient is that of its own.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rewardmux_actor::config::{non_negative, unit_rate};
use rewardmux_actor::policy::{ActingSpec, ExplorationSpec};
use rewardmux_envs::Space;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use super::actor_critic::{ActorCritic, PolicyStep, fill_critic_input};
use super::registry::{Common, LearnerContext, LearnerSpec, hidden_widths};
use crate::LearnError;
use crate::mlp::{Backward, Mlp, Pass};
use crate::params::{NetworkInit, ParamStore};
use crate::replay::StagedBatch;
use crate::td::{TdLoss, td_loss};
use crate::update_terms::{Inputs, TdStep, UpdateMetrics, ValueLearner, ValueNumbers, read};

/// TD3 hyperparameters; defaults are CleanRL's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Hidden widths of the actor and of each critic (256, 256).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the critics (3e-4).
    pub critic_lr: f32,
    /// Adam learning rate of the actor (3e-4).
    pub actor_lr: f32,
    /// Discount factor γ (0.99).
    pub gamma: f32,
    /// Polyak rate τ of the target networks (0.005).
    pub tau: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Replay capacity in transitions (1 000 000).
    pub replay_capacity: usize,
    /// σ of the Gaussian exploration noise, relative to the action's half range (0.1).
    pub exploration_noise: f64,
    /// σ of the target-policy smoothing noise, relative to the half range (0.2).
    pub policy_noise: f64,
    /// The smoothing noise is clipped to ± this before scaling by the half range (0.5).
    pub noise_clip: f64,
    /// Updates per actor and target update (2).
    pub policy_delay: u64,
    /// Parameter initialisation of every network of the run (the selector's too).
    pub init: NetworkInit,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            critic_lr: 3e-4,
            actor_lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            replay_capacity: 1_000_000,
            exploration_noise: 0.1,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            init: NetworkInit::Pytorch,
        }
    }
}

impl LearnerSpec for Config {
    fn discrete(&self) -> bool {
        false
    }

    fn acting(&self) -> ActingSpec {
        let exploration = ExplorationSpec::Gaussian { sigma: self.exploration_noise };
        ActingSpec { hidden: hidden_widths(&self.hidden), exploration, heads: None }
    }

    fn common(&self) -> Common {
        common_of!(self)
    }

    fn check(&self) -> Result<(), String> {
        non_negative("exploration_noise", self.exploration_noise)?;
        non_negative("policy_noise", self.policy_noise)?;
        non_negative("noise_clip", self.noise_clip)?;
        if self.policy_delay == 0 {
            return Err("policy_delay must be at least 1".into());
        }
        unit_rate("tau", self.tau)
    }

    fn build(&self, context: &mut LearnerContext<'_>) -> Box<dyn ValueLearner> {
        let networks = ActorCritic::build(context, &self.hidden, (self.actor_lr, self.critic_lr));
        let critic2 = networks.another_critic(context.layout, "critic2", self.critic_lr, context.rng);
        let Space::Box { low, high } = context.action_space else { unreachable!("checked: continuous actions") };
        Box::new(Td3 {
            networks,
            critic2,
            smoothing: Smoothing {
                sigma: self.policy_noise,
                clip: self.noise_clip,
                bounds: low.iter().copied().zip(high.iter().copied()).collect(),
                // Seeded from the initialisation's generator, so from the run's seed.
                rng: ChaCha8Rng::from_rng(context.rng),
            },
            settings: self.clone(),
            last_actor_loss: 0.0,
            passes: None,
        })
    }
}

const SMOOTHING_POSITION: &str = "td3/smoothing_word_pos";

/// The TD3 update.
struct Td3 {
    networks: ActorCritic,
    critic2: Mlp,
    settings: Config,
    smoothing: Smoothing,
    last_actor_loss: f64,
    passes: Option<Passes>,
}

/// The buffers of one batch size.
struct Passes {
    batch: usize,
    /// Each critic at (s, a), with gradients.
    value: Pass,
    value2: Pass,
    /// The target actor at s′, each target critic at (s′, ã′) and their input.
    actor_target: Pass,
    next_value: Pass,
    next_value2: Pass,
    next_input: Tensor,
    policy: PolicyStep,
    /// ã′ = clip(μ′(s′) + clipped noise) on the CPU, Q₂(s, a), Q₂′(s′, ã′), each critic's TD gradient.
    next_action: Vec<f32>,
    q2_sa: Vec<f32>,
    v2_next: Vec<f32>,
    td_grad: Vec<f32>,
    td_grad2: Vec<f32>,
}

impl Passes {
    fn of<'a>(slot: &'a mut Option<Passes>, t: &Td3, obs_dim: usize, batch: usize) -> &'a mut Passes {
        if slot.as_ref().is_some_and(|p| p.batch != batch) {
            *slot = None;
        }
        slot.get_or_insert_with(|| {
            let (b, n) = (batch as i64, &t.networks);
            Passes {
                batch,
                value: n.critic.pass(b),
                value2: t.critic2.pass(b),
                actor_target: n.actor.pass(b),
                next_value: n.critic.pass(b),
                next_value2: t.critic2.pass(b),
                next_input: n.critic_input(obs_dim, b),
                policy: PolicyStep::new(n, obs_dim, b),
                next_action: Vec::new(),
                q2_sa: Vec::new(),
                v2_next: Vec::new(),
                td_grad: Vec::new(),
                td_grad2: Vec::new(),
            }
        })
    }
}

impl Td3 {
    /// Whether update number `update` steps the actor and the targets.
    fn delayed_step(&self, update: u64) -> bool {
        update.is_multiple_of(self.settings.policy_delay)
    }
}

/// Target-policy smoothing: its noise, the bounds it clips to, and its generator.
#[derive(Clone)]
struct Smoothing {
    sigma: f64,
    clip: f64,
    bounds: Vec<(f32, f32)>,
    rng: ChaCha8Rng,
}

impl Smoothing {
    /// ã′ = clip(`action` + clip(σ·ε, −c, c)·half range, low, high), ε ~ N(0, 1), through `host`
    /// (CleanRL's target-policy smoothing).
    fn apply(&mut self, action: &Tensor, host: &mut Vec<f32>) -> Tensor {
        read(action, host);
        for (a, &(low, high)) in host.iter_mut().zip(self.bounds.iter().cycle()) {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            let noise = (self.sigma * n).clamp(-self.clip, self.clip) as f32 * (high - low) / 2.0;
            *a = (*a + noise).clamp(low, high);
        }
        Tensor::from_slice(host).view([-1, self.bounds.len() as i64])
    }
}

impl ValueLearner for Td3 {
    fn forward(&mut self, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch, update: u64, out: &mut ValueNumbers) {
        let (frozen, target) = (store.frozen_views(), store.target_views());
        let mut passes = self.passes.take();
        let p = Passes::of(&mut passes, self, batch.obs_dim, batch.batch);
        let n = &self.networks;
        let raw = n.actor.forward_into(target, &inputs.next_obs, &mut p.actor_target);
        let next_action = self.smoothing.apply(&n.bounded(&raw.tanh()), &mut p.next_action);
        fill_critic_input(&mut p.next_input, &inputs.next_obs, &next_action);
        read(n.critic.forward_into(target, &p.next_input, &mut p.next_value), &mut out.v_next);
        read(self.critic2.forward_into(target, &p.next_input, &mut p.next_value2), &mut p.v2_next);
        // Clipped double Q: the smaller target bootstraps.
        for (v, &v2) in out.v_next.iter_mut().zip(&p.v2_next) {
            *v = v.min(v2);
        }
        read(n.critic.forward_into(frozen, &inputs.obs_action, &mut p.value), &mut out.q_sa);
        read(self.critic2.forward_into(frozen, &inputs.obs_action, &mut p.value2), &mut p.q2_sa);
        if self.delayed_step(update) {
            p.policy.forward(n, frozen, &inputs.obs);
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
        let delayed = self.delayed_step(step.update);
        let mut passes = self.passes.take();
        let p = Passes::of(&mut passes, self, batch.obs_dim, batch.batch);
        let (n, frozen, grads) = (&self.networks, store.frozen_views(), store.grad_views());
        let loss1 = td_loss(&step.values.q_sa, step.target, TdLoss::Squared, &mut p.td_grad);
        let loss2 = td_loss(&p.q2_sa, step.target, TdLoss::Squared, &mut p.td_grad2);
        metrics.td_loss = (loss1 + loss2) / 2.0;
        for (critic, pass, grad) in [(&n.critic, &mut p.value, &p.td_grad), (&self.critic2, &mut p.value2, &p.td_grad2)] {
            critic.backward_from(frozen, &inputs.obs_action, pass, grad, Some(grads), false);
        }
        if delayed {
            self.last_actor_loss = p.policy.backward(n, store, &inputs.obs);
        } else {
            // Held this update: its gradient is none, not the last step's.
            for segment in n.actor.segments() {
                let _ = grads[segment].shallow_clone().zero_();
            }
        }
        metrics.actor_loss = self.last_actor_loss;
        self.passes = passes;
    }

    fn has_target(&self) -> bool {
        true
    }

    fn held(&self, update: u64) -> std::ops::Range<usize> {
        if self.delayed_step(update) { 0..0 } else { self.networks.actor.segments() }
    }

    fn update_targets(&self, store: &mut ParamStore, updates: u64) {
        if self.delayed_step(updates) {
            store.polyak_update(self.settings.tau);
        }
    }

    /// The critics' products every update; the actor's step's only on its delayed updates.
    fn products(&self, batch: i64, update: u64) -> Vec<crate::matmul::Product> {
        let (actor, critic) = (&self.networks.actor, &self.networks.critic);
        let critics = [critic.products(batch, Backward::None), critic.products(batch, Backward::Weights)].concat();
        let mut products = [actor.products(batch, Backward::None), critics.clone(), critics].concat();
        if self.delayed_step(update) {
            products.extend(
                [
                    actor.products(batch, Backward::None),
                    critic.products(batch, Backward::None),
                    critic.products(batch, Backward::Input),
                    actor.products(batch, Backward::Weights),
                ]
                .concat(),
            );
        }
        products
    }

    fn policy_outputs(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        self.networks.act(store.online_views(), obs)
    }

    fn greedy_action_input(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        self.networks.act(store.online_views(), obs)
    }

    fn q_sa_with_graph(&self, store: &ParamStore, inputs: &Inputs, _action_index: &[i64]) -> Tensor {
        self.networks.critic.forward(store.online_views(), &inputs.obs_action).squeeze_dim(1)
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        vec![
            crate::rng_position::save(SMOOTHING_POSITION, &self.smoothing.rng),
            ("td3/last_actor_loss".into(), Tensor::from_slice(&[self.last_actor_loss])),
        ]
    }

    fn load_state(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        crate::rng_position::restore(tensors, SMOOTHING_POSITION, &mut self.smoothing.rng)?;
        let lacks = || LearnError::Checkpoint("checkpoint lacks td3/last_actor_loss".into());
        self.last_actor_loss = tensors.get("td3/last_actor_loss").ok_or_else(lacks)?.double_value(&[0]);
        Ok(())
    }

    fn autograd_reference(
        &self,
        store: &ParamStore,
        inputs: &Inputs,
        _batch: &StagedBatch,
        update: u64,
    ) -> crate::update_terms::Reference {
        let (n, target, online) = (&self.networks, store.target_views(), store.online_views());
        let v_next = tch::no_grad(|| {
            let mut host = Vec::new();
            let action = self.smoothing.clone().apply(&n.act(target, &inputs.next_obs), &mut host);
            let next = Tensor::cat(&[&inputs.next_obs, &action], 1);
            n.critic.forward(target, &next).minimum(&self.critic2.forward(target, &next)).squeeze_dim(1)
        });
        let q_sa: Vec<Tensor> = [&n.critic, &self.critic2].iter().map(|c| c.forward(online, &inputs.obs_action).squeeze_dim(1)).collect();
        let extra = self.delayed_step(update).then(|| n.actor_loss_reference(store, &inputs.obs, &n.critic));
        let followed = q_sa[0].shallow_clone();
        crate::update_terms::Reference { q_sa, followed, v_next, loss: TdLoss::Squared, extra }
    }
}
