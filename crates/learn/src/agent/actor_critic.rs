//! What DDPG and TD3 share: a deterministic actor μ(s) squashed by tanh into the action bounds, a
//! critic Q(s, a), and the actor's written-out step through that critic.

use rand_chacha::ChaCha8Rng;
use rewardmux_envs::Space;
use tch::{Kind, Tensor};

use super::registry::LearnerContext;
use crate::mlp::{Mlp, OutputActivation, Pass};
use crate::params::{ParamLayout, ParamStore};
use crate::td::ddpg_actor_loss;
use crate::update_terms::{read, widths};

/// A deterministic actor and its (first) critic.
pub(crate) struct ActorCritic {
    pub actor: Mlp,
    pub critic: Mlp,
    /// The action bounds' half widths and midpoints: a = tanh(z)·half + mid.
    half_range: Tensor,
    mid: Tensor,
    hidden: Vec<i64>,
    obs_dim: usize,
}

impl ActorCritic {
    /// The actor (named `actor`, first: it is the policy) and a critic named `critic`, with learning
    /// rates `(actor, critic)`.
    pub(crate) fn build(context: &mut LearnerContext<'_>, hidden: &[i64], (actor_lr, critic_lr): (f32, f32)) -> Self {
        let Space::Box { low, high } = context.action_space else {
            unreachable!("LearnerConfig::checked refuses an actor on discrete actions")
        };
        let (obs_dim, a) = (context.obs_dim, low.len());
        let actor_widths = widths(obs_dim, hidden, a);
        let actor = Mlp::build(context.layout, "actor", &actor_widths, OutputActivation::Tanh, actor_lr, context.rng);
        let half: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h - l) / 2.0).collect();
        let mid: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h + l) / 2.0).collect();
        let (half_range, mid) = (Tensor::from_slice(&half), Tensor::from_slice(&mid));
        let critic = critic(context.layout, "critic", (obs_dim + a, hidden), critic_lr, context.rng);
        Self { actor, critic, half_range, mid, hidden: hidden.to_vec(), obs_dim }
    }

    /// A critic of the same widths named `name`, after what `layout` holds (TD3's second).
    pub(crate) fn another_critic(&self, layout: &mut ParamLayout, name: &str, lr: f32, rng: &mut ChaCha8Rng) -> Mlp {
        critic(layout, name, (self.obs_dim + self.action_dim() as usize, &self.hidden), lr, rng)
    }

    /// A tanh-squashed action in the bounds.
    pub(crate) fn bounded(&self, squashed: &Tensor) -> Tensor {
        squashed * &self.half_range + &self.mid
    }

    /// The bounded action of the actor at `obs` with the parameter `views`.
    pub(crate) fn act(&self, views: &[Tensor], obs: &Tensor) -> Tensor {
        self.bounded(&self.actor.forward(views, obs))
    }

    /// Action dimensions.
    pub(crate) fn action_dim(&self) -> i64 {
        self.half_range.size()[0]
    }

    /// The action bounds' half widths.
    pub(crate) fn half_range(&self) -> &Tensor {
        &self.half_range
    }

    /// A buffer for a critic's inputs [s, a] of `rows` transitions.
    pub(crate) fn critic_input(&self, obs_dim: usize, rows: i64) -> Tensor {
        critic_input(rows, obs_dim + self.action_dim() as usize)
    }

    /// −mean `critic`(s, μ(s)) by autograd, the actor's gradient only: the reference of [`PolicyStep`].
    pub(crate) fn actor_loss_reference(&self, store: &ParamStore, obs: &Tensor, critic: &Mlp) -> Tensor {
        let at_policy = Tensor::cat(&[obs, &self.act(store.online_views(), obs)], 1);
        -critic.forward(store.frozen_views(), &at_policy).mean(Kind::Float)
    }
}

/// A buffer for the critic inputs [s, a] of `rows` transitions, `width` = |s| + |a| wide.
pub(crate) fn critic_input(rows: i64, width: usize) -> Tensor {
    Tensor::zeros([rows, width as i64], (Kind::Float, tch::Device::Cpu))
}

/// Writes [`obs`, `action`] (`B × |s|` and `B × |a|`) into the critic input `input`.
pub(crate) fn fill_critic_input(input: &mut Tensor, obs: &Tensor, action: &Tensor) {
    let d = obs.size()[1];
    input.narrow(1, 0, d).copy_(obs);
    input.narrow(1, d, input.size()[1] - d).copy_(action);
}

/// A critic Q(s, a) of `inputs` = |s| + |a| and `hidden` widths named `name`.
fn critic(
    layout: &mut ParamLayout,
    name: &str,
    (inputs, hidden): (usize, &[i64]),
    lr: f32,
    rng: &mut ChaCha8Rng,
) -> Mlp {
    Mlp::build(layout, name, &widths(inputs, hidden, 1), OutputActivation::Linear, lr, rng)
}

/// The actor's step: μ(s), Q(s, μ(s)) of the critic with the frozen parameters, and the gradient of
/// −mean Q(s, μ(s)) into the actor alone (the critic's parameters take none from it).
pub(crate) struct PolicyStep {
    actor: Pass,
    critic_at_policy: Pass,
    /// The critic's input [s, μ(s)].
    policy_input: Tensor,
    q_pi: Vec<f32>,
    actor_grad: Vec<f32>,
}

impl PolicyStep {
    /// The buffers for `rows` transitions.
    pub(crate) fn new(networks: &ActorCritic, obs_dim: usize, rows: i64) -> Self {
        Self {
            actor: networks.actor.pass(rows),
            critic_at_policy: networks.critic.pass(rows),
            policy_input: networks.critic_input(obs_dim, rows),
            q_pi: Vec::new(),
            actor_grad: Vec::new(),
        }
    }

    /// μ(s) and Q(s, μ(s)) at `obs` with the `frozen` parameter views.
    pub(crate) fn forward(&mut self, networks: &ActorCritic, frozen: &[Tensor], obs: &Tensor) {
        let action = networks.bounded(&networks.actor.forward_into(frozen, obs, &mut self.actor).tanh());
        fill_critic_input(&mut self.policy_input, obs, &action);
        read(networks.critic.forward_into(frozen, &self.policy_input, &mut self.critic_at_policy), &mut self.q_pi);
    }

    /// The actor's gradient into the store's gradient views, after [`PolicyStep::forward`]; returns
    /// the actor's loss −mean Q(s, μ(s)).
    pub(crate) fn backward(&mut self, networks: &ActorCritic, store: &ParamStore, obs: &Tensor) -> f64 {
        let (frozen, grads) = (store.frozen_views(), store.grad_views());
        let loss = ddpg_actor_loss(&self.q_pi, &mut self.actor_grad);
        let grad_input = networks
            .critic
            .backward_from(frozen, &self.policy_input, &mut self.critic_at_policy, &self.actor_grad, None, true)
            .expect("the input gradient was asked for");
        let (d, a) = (obs.size()[1], networks.action_dim());
        // a = tanh(z)·half + mid: ∂L/∂z = ∂L/∂a · half · (1 − tanh²z).
        let squashed = self.actor.output().tanh();
        let grad_z = Tensor::tanh_backward(&(grad_input.narrow(1, d, a) * networks.half_range()), &squashed);
        networks.actor.backward(frozen, obs, &mut self.actor, &grad_z, Some(grads), false);
        loss
    }
}
