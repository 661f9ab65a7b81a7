//! DDPG (Lillicrap et al. 2016): an actor μ(s) squashed by tanh into the action bounds, a critic
//! Q(s, a), Polyak-averaged targets of both, Ornstein–Uhlenbeck exploration.
//!
//! Decided: the actor's loss uses the critic from before this update's critic step (both step
//! together), where the Keras example steps the critic first; with τ = 0.005 targets the difference is
//! one step of lag in the actor's critic.

use rewardmux_actor::config::{non_negative, positive, unit_rate};
use rewardmux_actor::policy::{ActingSpec, ExplorationSpec};
use serde::{Deserialize, Serialize};
use tch::Tensor;

use super::actor_critic::{ActorCritic, PolicyStep, fill_critic_input};
use super::registry::{Common, LearnerContext, LearnerSpec, hidden_widths};
use crate::mlp::{Backward, Pass};
use crate::params::{NetworkInit, ParamStore};
use crate::replay::StagedBatch;
use crate::td::{TdLoss, td_loss};
use crate::update_terms::{Inputs, TdStep, UpdateMetrics, ValueLearner, ValueNumbers, read};

/// DDPG hyperparameters; defaults are the paper's Pendulum column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Hidden widths of the actor and of the critic (the paper gives none; 256, 256).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the critic (paper: 0.002).
    pub critic_lr: f32,
    /// Adam learning rate of the actor (paper: 0.001).
    pub actor_lr: f32,
    /// Discount factor γ (paper: 0.99; Reacher 0.95).
    pub gamma: f32,
    /// Polyak rate τ of the target networks (paper: 0.005).
    pub tau: f64,
    /// Minibatch size (paper: 64).
    pub batch_size: usize,
    /// Replay capacity in transitions (paper: 50 000).
    pub replay_capacity: usize,
    /// Ornstein–Uhlenbeck σ, the paper's "exploration factor" (Pendulum 0.2, MountainCar 0.9).
    pub ou_sigma: f64,
    /// Ornstein–Uhlenbeck mean reversion θ (0.15).
    pub ou_theta: f64,
    /// Ornstein–Uhlenbeck time step (the paper gives none; 0.01, as the Keras DDPG example it follows).
    pub ou_dt: f64,
    /// Parameter initialisation of every network of the run (the selector's too).
    pub init: NetworkInit,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            critic_lr: 0.002,
            actor_lr: 0.001,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 64,
            replay_capacity: 50_000,
            ou_sigma: 0.2,
            ou_theta: 0.15,
            ou_dt: 0.01,
            init: NetworkInit::Pytorch,
        }
    }
}

impl LearnerSpec for Config {
    fn discrete(&self) -> bool {
        false
    }

    fn acting(&self) -> ActingSpec {
        let (theta, sigma, dt) = (self.ou_theta, self.ou_sigma, self.ou_dt);
        let exploration = ExplorationSpec::OrnsteinUhlenbeck { theta, sigma, dt };
        ActingSpec { hidden: hidden_widths(&self.hidden), exploration, heads: None }
    }

    fn common(&self) -> Common {
        common_of!(self)
    }

    fn check(&self) -> Result<(), String> {
        unit_rate("tau", self.tau)?;
        // σ = 0 is no exploration, a choice; a negative θ makes the noise grow without bound.
        non_negative("ou_sigma", self.ou_sigma)?;
        non_negative("ou_theta", self.ou_theta)?;
        positive("ou_dt", self.ou_dt)
    }

    fn build(&self, context: &mut LearnerContext<'_>) -> Box<dyn ValueLearner> {
        let networks = ActorCritic::build(context, &self.hidden, (self.actor_lr, self.critic_lr));
        Box::new(Ddpg { networks, tau: self.tau, passes: None })
    }
}

/// The DDPG update.
struct Ddpg {
    networks: ActorCritic,
    tau: f64,
    passes: Option<Passes>,
}

/// The buffers of one batch size.
struct Passes {
    batch: usize,
    /// The critic at (s, a), with gradients.
    value: Pass,
    /// The target actor at s′, the target critic at (s′, μ′(s′)) and its input.
    actor_target: Pass,
    next_value: Pass,
    next_input: Tensor,
    policy: PolicyStep,
    td_grad: Vec<f32>,
}

impl Passes {
    /// The buffers in `slot` for `batch` rows, made anew when the batch size changed.
    fn of<'a>(slot: &'a mut Option<Passes>, n: &ActorCritic, obs_dim: usize, batch: usize) -> &'a mut Passes {
        if slot.as_ref().is_some_and(|p| p.batch != batch) {
            *slot = None;
        }
        slot.get_or_insert_with(|| {
            let b = batch as i64;
            Passes {
                batch,
                value: n.critic.pass(b),
                actor_target: n.actor.pass(b),
                next_value: n.critic.pass(b),
                next_input: n.critic_input(obs_dim, b),
                policy: PolicyStep::new(n, obs_dim, b),
                td_grad: Vec::new(),
            }
        })
    }
}

impl ValueLearner for Ddpg {
    fn forward(&mut self, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch, _: u64, out: &mut ValueNumbers) {
        let (n, frozen, target) = (&self.networks, store.frozen_views(), store.target_views());
        let p = Passes::of(&mut self.passes, n, batch.obs_dim, batch.batch);
        let next_action = n.bounded(&n.actor.forward_into(target, &inputs.next_obs, &mut p.actor_target).tanh());
        fill_critic_input(&mut p.next_input, &inputs.next_obs, &next_action);
        read(n.critic.forward_into(target, &p.next_input, &mut p.next_value), &mut out.v_next);
        read(n.critic.forward_into(frozen, &inputs.obs_action, &mut p.value), &mut out.q_sa);
        p.policy.forward(n, frozen, &inputs.obs);
    }

    fn backward(
        &mut self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        step: &TdStep<'_>,
        metrics: &mut UpdateMetrics,
    ) {
        let n = &self.networks;
        let p = Passes::of(&mut self.passes, n, batch.obs_dim, batch.batch);
        metrics.td_loss = td_loss(&step.values.q_sa, step.target, TdLoss::Squared, &mut p.td_grad);
        let (frozen, grads) = (store.frozen_views(), store.grad_views());
        n.critic.backward_from(frozen, &inputs.obs_action, &mut p.value, &p.td_grad, Some(grads), false);
        metrics.actor_loss = p.policy.backward(n, store, &inputs.obs);
    }

    fn has_target(&self) -> bool {
        true
    }

    fn update_targets(&self, store: &mut ParamStore, _updates: u64) {
        store.polyak_update(self.tau);
    }

    fn products(&self, batch: i64, _update: u64) -> Vec<crate::matmul::Product> {
        let n = &self.networks;
        [
            n.actor.products(batch, Backward::None),
            n.critic.products(batch, Backward::None),
            n.critic.products(batch, Backward::Weights),
            n.actor.products(batch, Backward::Weights),
            n.critic.products(batch, Backward::Input),
        ]
        .concat()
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

    fn autograd_reference(
        &self,
        store: &ParamStore,
        inputs: &Inputs,
        _batch: &StagedBatch,
        _: u64,
    ) -> crate::update_terms::Reference {
        let (n, target) = (&self.networks, store.target_views());
        let v_next = tch::no_grad(|| {
            let a = n.act(target, &inputs.next_obs);
            n.critic.forward(target, &Tensor::cat(&[&inputs.next_obs, &a], 1)).squeeze_dim(1)
        });
        let q_sa = vec![self.q_sa_with_graph(store, inputs, &[])];
        let (followed, extra) = (q_sa[0].shallow_clone(), Some(n.actor_loss_reference(store, &inputs.obs, &n.critic)));
        crate::update_terms::Reference { q_sa, followed, v_next, loss: TdLoss::Squared, extra }
    }
}
