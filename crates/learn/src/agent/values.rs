//! The value learners behind one trait: DQN's Q network and DDPG's actor and critic. Each owns its
//! networks' layout in the store and its passes' buffers; the agent calls nothing else of them.

use rand_chacha::ChaCha8Rng;
use rewardmux_actor::config::{AgentConfig, TdLoss};
use rewardmux_envs::Space;
use tch::Tensor;

use super::{ddpg::Ddpg, dqn::Dqn};
use crate::UpdateMetrics;
use crate::params::{ParamLayout, ParamStore};
use crate::replay::{ActionEncoding, StagedBatch};

/// The staged batch as tensors: s, s′ and [s, a].
pub(crate) struct Inputs {
    pub obs: Tensor,
    pub next_obs: Tensor,
    pub obs_action: Tensor,
}

/// What the value learner's forward pass computed per transition, on the CPU.
#[derive(Default)]
pub(crate) struct ValueNumbers {
    /// Q(s, a) of the online network (the critic for DDPG).
    pub q_sa: Vec<f32>,
    /// V(s′): the max over Q(s′, ·) (DQN) or Q′(s′, μ′(s′)) (DDPG).
    pub v_next: Vec<f32>,
    /// r + γ(1 − terminated)·V(s′).
    pub bootstrap: Vec<f32>,
}

/// One value learner: its part of an update and of the agent's queries.
pub(crate) trait ValueLearner: Send {
    /// Q(s, a) and V(s′) into `out` (its own intermediate results into its buffers).
    fn forward(&mut self, store: &ParamStore, inputs: &Inputs, batch: &StagedBatch, out: &mut ValueNumbers);

    /// Back-propagates `td_grad` (∂L/∂Q(s, a)) into the store's gradient views, with whatever loss of
    /// its own it has (the DDPG actor's, into `metrics`).
    fn backward(
        &mut self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
        td_grad: &[f32],
        metrics: &mut UpdateMetrics,
    );

    /// The TD loss it regresses with.
    fn td_loss(&self) -> TdLoss;

    /// Its target networks after the Adam step of update number `updates` (counted from 1).
    fn update_targets(&self, store: &mut ParamStore, updates: u64);

    /// The matrix products (m, k, n) of its part of one update of `batch` rows.
    fn products(&self, batch: i64) -> Vec<[i64; 3]>;

    /// The policy network's outputs at `obs`: Q values or the bounded action.
    fn policy_outputs(&self, store: &ParamStore, obs: &Tensor) -> Tensor;

    /// The greedy action at `obs`, encoded as the selector sees it (one-hot or as is).
    fn greedy_action_input(&self, store: &ParamStore, obs: &Tensor) -> Tensor;

    /// Q(s, a) of the online network with its autograd graph to the parameters (ASR's alignments).
    fn q_sa_with_graph(&self, store: &ParamStore, inputs: &Inputs, action_index: &[i64]) -> Tensor;

    /// Q(s, a) with its graph, V(s′) and the extra loss (the actor's), all by autograd: the reference
    /// the written-out update is checked against.
    #[cfg(test)]
    fn autograd_reference(
        &self,
        store: &ParamStore,
        inputs: &Inputs,
        batch: &StagedBatch,
    ) -> (Tensor, Tensor, Option<Tensor>);
}

/// The value learner of `agent` on `action_space`, built into `layout` first (so that the policy
/// network's parameters are the flat tensor's prefix); with how actions are encoded and whether the
/// store keeps target networks.
pub(crate) fn build(
    agent: &AgentConfig,
    obs_dim: usize,
    action_space: &Space,
    layout: &mut ParamLayout,
    rng: &mut ChaCha8Rng,
) -> (Box<dyn ValueLearner>, ActionEncoding, bool) {
    match (agent, action_space) {
        (AgentConfig::Dqn(c), Space::Discrete { n }) => {
            let dqn = Dqn::build(c, obs_dim, *n as usize, layout, rng);
            let with_target = dqn.has_target();
            (Box::new(dqn), ActionEncoding::OneHot(*n as usize), with_target)
        }
        (AgentConfig::Ddpg(c), Space::Box { low, high }) => {
            (Box::new(Ddpg::build(c, obs_dim, low, high, layout, rng)), ActionEncoding::Raw, true)
        }
        _ => panic!("agent and action space disagree (RunConfig::validate rejects this)"),
    }
}

/// Widths of an MLP: `inputs`, the hidden layers, `outputs`.
pub(crate) fn widths(inputs: usize, hidden: &[i64], outputs: usize) -> Vec<i64> {
    std::iter::once(inputs as i64).chain(hidden.iter().copied()).chain(std::iter::once(outputs as i64)).collect()
}

/// Copies a float tensor's values into `out`.
pub(crate) fn read(t: &Tensor, out: &mut Vec<f32>) {
    let n = t.numel();
    out.resize(n, 0.0);
    t.copy_data(out, n);
}
