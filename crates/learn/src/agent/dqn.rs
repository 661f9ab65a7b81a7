//! DQN (Mnih et al. 2015): one Q network, optionally a soft or hard-copied target network, ε-greedy.

use rewardmux_actor::config::{positive, probability, unit_rate};
use rewardmux_actor::policy::{ActingSpec, ExplorationSpec};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use super::registry::{Common, LearnerContext, LearnerSpec, hidden_widths};
use crate::mlp::{Backward, Mlp, OutputActivation, Pass};
use crate::params::{NetworkInit, ParamStore};
use crate::replay::StagedBatch;
use crate::td::{TdLoss, td_loss};
use crate::update_terms::{Inputs, TdStep, UpdateMetrics, ValueLearner, ValueNumbers, read, widths};

/// DQN hyperparameters; defaults are the paper's CartPole column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Hidden layer widths of the Q network (the paper gives none; 64, 64).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the Q network (paper: 0.001).
    pub lr: f32,
    /// Discount factor γ (paper: 0.95).
    pub gamma: f32,
    /// Minibatch size (paper: 64).
    pub batch_size: usize,
    /// Replay capacity in transitions (paper: 50 000).
    pub replay_capacity: usize,
    /// Initial ε of ε-greedy (paper: 0.9).
    pub epsilon_start: f64,
    /// ε multiplier applied after every episode (paper: 0.95); unused with `epsilon_decay_steps`.
    pub epsilon_decay: f64,
    /// Floor of ε (the paper gives none; 0.01).
    pub epsilon_min: f64,
    /// When set, ε falls linearly from `epsilon_start` to `epsilon_min` over this many actions of each
    /// actor (every copy's action counts, as Stable-Baselines3 counts `num_timesteps`; its
    /// `exploration_fraction` × `total_timesteps`) instead of the paper's per-episode decay.
    pub epsilon_decay_steps: Option<u64>,
    /// Polyak rate of a target network; absent (with `target_period`) = no target network, as in the
    /// paper's CartPole.
    pub target_tau: Option<f64>,
    /// Updates between two hard copies of the Q network into a target network (Mnih et al. 2015);
    /// exclusive with `target_tau`.
    pub target_period: Option<u64>,
    /// Parameter initialisation of every network of the run (the selector's too).
    pub init: NetworkInit,
    /// TD loss.
    pub loss: TdLoss,
    /// The Q network's gradient is scaled down to this L2 norm when longer (PyTorch's
    /// `clip_grad_norm_`, Stable-Baselines3's DQN: 10); absent = no clipping, as in the paper. The
    /// selector's gradient is not part of the norm: each network's loss is its own.
    pub max_grad_norm: Option<f64>,
}

/// How a DQN's target network follows the Q network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DqnTarget {
    /// No target network: V(s′) from the Q network itself.
    None,
    /// Polyak averaging with this rate after every update.
    Soft(f64),
    /// A hard copy every this many updates.
    Hard(u64),
}

impl Config {
    /// The target network `target_tau`/`target_period` ask for.
    pub fn target(&self) -> DqnTarget {
        match (self.target_tau, self.target_period) {
            (Some(tau), _) => DqnTarget::Soft(tau),
            (None, Some(period)) => DqnTarget::Hard(period),
            (None, None) => DqnTarget::None,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            lr: 0.001,
            gamma: 0.95,
            batch_size: 64,
            replay_capacity: 50_000,
            epsilon_start: 0.9,
            epsilon_decay: 0.95,
            epsilon_min: 0.01,
            epsilon_decay_steps: None,
            target_tau: None,
            target_period: None,
            init: NetworkInit::Pytorch,
            loss: TdLoss::Squared,
            max_grad_norm: None,
        }
    }
}

impl LearnerSpec for Config {
    fn discrete(&self) -> bool {
        true
    }

    fn acting(&self) -> ActingSpec {
        let (start, decay, min, linear_steps) =
            (self.epsilon_start, self.epsilon_decay, self.epsilon_min, self.epsilon_decay_steps);
        ActingSpec {
            hidden: hidden_widths(&self.hidden),
            exploration: ExplorationSpec::EpsilonGreedy { start, decay, min, linear_steps },
            heads: None,
        }
    }

    fn common(&self) -> Common {
        common_of!(self)
    }

    fn check(&self) -> Result<(), String> {
        match (self.target_tau, self.target_period) {
            (Some(_), Some(_)) => return Err("target_tau and target_period exclude each other".into()),
            (_, Some(0)) => return Err("target_period must be at least 1".into()),
            (Some(tau), None) => unit_rate("target_tau", tau)?,
            _ => {}
        }
        if self.epsilon_decay_steps == Some(0) {
            return Err("epsilon_decay_steps must be at least 1 (leave it out for the per-episode decay)".into());
        }
        // ε is a probability; a decay above 1 made it grow each episode (4,433 by episode 20), silently.
        probability("epsilon_start", self.epsilon_start)?;
        probability("epsilon_min", self.epsilon_min)?;
        unit_rate("epsilon_decay", self.epsilon_decay)?;
        if self.epsilon_min > self.epsilon_start {
            let (min, start) = (self.epsilon_min, self.epsilon_start);
            return Err(format!("epsilon_min {min} is above epsilon_start {start}: ε would rise, not decay"));
        }
        self.max_grad_norm.map_or(Ok(()), |norm| positive("max_grad_norm", norm))
    }

    fn unset_settings(&self) -> &'static [(&'static str, &'static str)] {
        &[
            ("epsilon_decay_steps = 8000", "ε decays per episode, as above"),
            ("target_tau = 0.005", "no target network (with target_period unset too)"),
            ("target_period = 500", "no target network (with target_tau unset too)"),
            ("max_grad_norm = 10.0", "no gradient clipping"),
        ]
    }

    fn build(&self, context: &mut LearnerContext<'_>) -> Box<dyn ValueLearner> {
        let rewardmux_envs::Space::Discrete { n } = context.action_space else {
            unreachable!("LearnerConfig::checked refuses dqn on continuous actions")
        };
        let (actions, heads) = (*n as usize, context.heads);
        let widths = widths(context.obs_dim, &self.hidden, actions * heads);
        let q = Mlp::build(context.layout, "q", &widths, OutputActivation::Linear, self.lr, context.rng);
        let (target, loss, max_grad_norm) = (self.target(), self.loss, self.max_grad_norm);
        Box::new(Dqn { q, target, loss, max_grad_norm, actions, heads, passes: None })
    }
}

/// The DQN update. With several value heads (a strategy's `confidence` or `vote`) the Q network's
/// outputs are one row of action values per head, each head regressed toward its own target with its
/// own max over s′ (off-policy, as Horde's learners are), and Q(s, a) and V(s′) are `B × heads`.
struct Dqn {
    q: Mlp,
    target: DqnTarget,
    loss: TdLoss,
    max_grad_norm: Option<f64>,
    actions: usize,
    heads: usize,
    passes: Option<Passes>,
}

/// The buffers of one batch size: Q(s) with gradients, Q(s′), and their values on the CPU.
struct Passes {
    batch: usize,
    value: Pass,
    next_value: Pass,
    values: Vec<f32>,
    next_values: Vec<f32>,
    /// ∂L/∂Q(s, a), and ∂L/∂Q(s, ·): that at the action taken, zero elsewhere.
    td_grad: Vec<f32>,
    q_grad: Vec<f32>,
}

impl Dqn {
    fn has_target(&self) -> bool {
        self.target != DqnTarget::None
    }
}

impl Passes {
    /// The buffers in `slot` for `batch` rows, made anew when the batch size changed.
    fn of<'a>(slot: &'a mut Option<Passes>, q: &Mlp, batch: usize) -> &'a mut Passes {
        if slot.as_ref().is_some_and(|p| p.batch != batch) {
            *slot = None;
        }
        slot.get_or_insert_with(|| {
            let (value, next_value) = (q.pass(batch as i64), q.pass(batch as i64));
            Passes {
                batch,
                value,
                next_value,
                values: Vec::new(),
                next_values: Vec::new(),
                td_grad: Vec::new(),
                q_grad: Vec::new(),
            }
        })
    }
}

impl ValueLearner for Dqn {
    fn forward(&mut self, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch, _: u64, out: &mut ValueNumbers) {
        let frozen = store.frozen_views();
        // Without a target network the bootstrap is the online network's own max.
        let next_params = if self.has_target() { store.target_views() } else { frozen };
        let (q, p) = (&self.q, Passes::of(&mut self.passes, &self.q, batch.batch));
        read(q.forward_into(next_params, &inputs.next_obs, &mut p.next_value), &mut p.next_values);
        read(q.forward_into(frozen, &inputs.obs, &mut p.value), &mut p.values);
        let (actions, outputs) = (self.actions, self.actions * self.heads);
        out.v_next.clear();
        out.v_next.extend(p.next_values.chunks_exact(actions).map(|row| row.iter().copied().fold(f32::MIN, f32::max)));
        out.q_sa.clear();
        for (row, &a) in p.values.chunks_exact(outputs).zip(&batch.action_index) {
            out.q_sa.extend(row.chunks_exact(actions).map(|head| head[a as usize]));
        }
    }

    fn backward(
        &mut self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        step: &TdStep<'_>,
        metrics: &mut UpdateMetrics,
    ) {
        let (q, p) = (&self.q, Passes::of(&mut self.passes, &self.q, batch.batch));
        metrics.td_loss = td_loss(&step.values.q_sa, step.target, self.loss, &mut p.td_grad);
        if self.heads > 1 {
            // Each head's loss is its own mean over the batch: their sum, not their mean, so that each
            // head learns at the rate one DQN would.
            p.td_grad.iter_mut().for_each(|g| *g *= self.heads as f32);
        }
        let (actions, outputs) = (self.actions, self.actions * self.heads);
        p.q_grad.clear();
        p.q_grad.resize(p.values.len(), 0.0);
        let grads = p.td_grad.chunks_exact(self.heads);
        for ((row, &a), head_grads) in p.q_grad.chunks_exact_mut(outputs).zip(&batch.action_index).zip(grads) {
            for (head, &g) in row.chunks_exact_mut(actions).zip(head_grads) {
                head[a as usize] = g;
            }
        }
        q.backward_from(store.frozen_views(), &inputs.obs, &mut p.value, &p.q_grad, Some(store.grad_views()), false);
        if let Some(max_norm) = self.max_grad_norm {
            q.clip_grad_norm(store.grad_views(), max_norm);
        }
    }

    fn has_target(&self) -> bool {
        Dqn::has_target(self)
    }

    fn update_targets(&self, store: &mut ParamStore, updates: u64) {
        match self.target {
            DqnTarget::Soft(tau) => store.polyak_update(tau),
            DqnTarget::Hard(period) if updates.is_multiple_of(period) => store.copy_to_target(),
            DqnTarget::Hard(_) | DqnTarget::None => {}
        }
    }

    fn products(&self, batch: i64, _update: u64) -> Vec<crate::matmul::Product> {
        [self.q.products(batch, Backward::None), self.q.products(batch, Backward::Weights)].concat()
    }

    fn policy_outputs(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        self.q.forward(store.online_views(), obs)
    }

    fn greedy_action_input(&self, store: &ParamStore, obs: &Tensor) -> Tensor {
        // With several heads, the unshaped head's greedy action (no selector reads it then).
        let q = self.q.forward(store.online_views(), obs).narrow(1, 0, self.actions as i64);
        let greedy = q.argmax(1, false);
        greedy.one_hot(self.actions as i64).to_kind(Kind::Float)
    }

    fn q_sa_with_graph(&self, store: &ParamStore, inputs: &Inputs, action_index: &[i64]) -> Tensor {
        let actions = Tensor::from_slice(action_index).unsqueeze(1);
        self.q.forward(store.online_views(), &inputs.obs).gather(1, &actions, false).squeeze_dim(1)
    }

    fn autograd_reference(
        &self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        _: u64,
    ) -> crate::update_terms::Reference {
        let next = if Dqn::has_target(self) { store.target_views() } else { store.frozen_views() };
        let (rows, heads, actions) = (batch.batch as i64, self.heads as i64, self.actions as i64);
        let per_head = |q: Tensor| q.view([rows, heads, actions]);
        let v_next = tch::no_grad(|| per_head(self.q.forward(next, &inputs.next_obs)).max_dim(2, false).0);
        let index = Tensor::from_slice(&batch.action_index).view([rows, 1, 1]).expand([rows, heads, 1], false);
        let q_sa = per_head(self.q.forward(store.online_views(), &inputs.obs)).gather(2, &index, false).squeeze_dim(2);
        // One head: `[B]`, as every other learner's; several: `[B, heads]`, whose sum of per-head losses
        // the reference takes.
        let (v_next, q_sa) = if heads == 1 { (v_next.squeeze_dim(1), q_sa.squeeze_dim(1)) } else { (v_next, q_sa) };
        let followed = q_sa.shallow_clone();
        let q_sa = vec![q_sa];
        crate::update_terms::Reference { q_sa, followed, v_next, loss: self.loss, extra: None }
    }
}
