//! One update, written out: forward passes into preallocated buffers, the losses and their gradients
//! on the CPU (B·n numbers: each libtorch operation would cost more than the whole loop), backward
//! passes straight into the gradient's views, one Adam step, the Polyak update.
//!
//! The order is CleanRL's: targets → predictions → losses → gradients → optimiser → targets. The losses
//! share no gradient: the TD target and δ take none, F carries none into the selector, and the actor's
//! loss reaches the actor through the critic's parameters without giving them any.

use tch::{Kind, Tensor};

use super::{Agent, Shaping, Values};
use crate::UpdateMetrics;
use crate::mlp::{Backward, Pass};
use crate::replay::{StagedBatch, field};
use rewardmux_actor::config::{DqnTarget, SelectorInput, TdLoss};

use crate::strategy::{
    asr_weights, bootstrap, ddpg_actor_loss, gradient_alignments, selected_shaping, selector_loss, selector_targets,
    td_difference, td_loss, td_target,
};

/// The buffers of every pass of one update, for one batch size.
pub(super) struct Workspace {
    batch: usize,
    /// Q(s) or the critic's Q(s, a), with gradients.
    value: Pass,
    /// Q(s′) or the target critic's Q′(s′, μ′(s′)).
    next_value: Pass,
    /// DDPG: the target actor's μ′(s′), the actor's μ(s), and the critic at (s, μ(s)).
    actor_target: Option<Pass>,
    actor: Option<Pass>,
    critic_at_policy: Option<Pass>,
    /// DDPG: the critic's inputs [s′, μ′(s′)] and [s, μ(s)].
    next_input: Option<Tensor>,
    policy_input: Option<Tensor>,
    selector: Option<Pass>,
    cpu: CpuBuffers,
}

/// The update's per-transition numbers on the CPU.
#[derive(Default)]
struct CpuBuffers {
    values: Vec<f32>,
    next_values: Vec<f32>,
    q_sa: Vec<f32>,
    v_next: Vec<f32>,
    bootstrap: Vec<f32>,
    target: Vec<f32>,
    /// F per transition.
    shaping: Vec<f32>,
    grad: Vec<f32>,
    /// DQN: ∂L/∂Q(s, ·), the TD gradient at the action taken.
    q_grad: Vec<f32>,
    q_pi: Vec<f32>,
    actor_grad: Vec<f32>,
    selector_grad: Vec<f32>,
}

/// Copies a float tensor's values into `out`.
fn read(t: &Tensor, out: &mut Vec<f32>) {
    let n = t.numel();
    out.resize(n, 0.0);
    t.copy_data(out, n);
}

impl Workspace {
    fn new(agent: &Agent, batch: usize, obs_dim: usize, action_width: usize) -> Self {
        let b = batch as i64;
        let input = |width: usize| Some(Tensor::zeros([b, width as i64], (Kind::Float, tch::Device::Cpu)));
        let (value, next_value, actor_target, actor, critic_at_policy, next_input, policy_input) = match &agent.values {
            Values::Dqn { q, .. } => (q.pass(b), q.pass(b), None, None, None, None, None),
            Values::Ddpg { actor, critic, .. } => (
                critic.pass(b),
                critic.pass(b),
                Some(actor.pass(b)),
                Some(actor.pass(b)),
                Some(critic.pass(b)),
                input(obs_dim + action_width),
                input(obs_dim + action_width),
            ),
        };
        let selector = match &agent.shaping {
            Shaping::Select { selector, .. } => Some(selector.pass(b)),
            Shaping::Fixed { .. } => None,
        };
        Self {
            batch,
            value,
            next_value,
            actor_target,
            actor,
            critic_at_policy,
            next_input,
            policy_input,
            selector,
            cpu: CpuBuffers::default(),
        }
    }
}

/// The staged batch as tensors: s, s′ and [s, a].
struct Inputs {
    obs: Tensor,
    next_obs: Tensor,
    obs_action: Tensor,
}

impl Agent {
    /// The matrix products (m, k, n) one update of a `batch`-row minibatch computes, in the order of
    /// [`Agent::update`]: what the bench divides by the machine's measured product rate.
    pub fn matmul_products(&self, batch: i64) -> Vec<[i64; 3]> {
        let mut out = match &self.values {
            Values::Dqn { q, .. } => [q.products(batch, Backward::None), q.products(batch, Backward::Weights)].concat(),
            Values::Ddpg { actor, critic, .. } => [
                actor.products(batch, Backward::None),
                critic.products(batch, Backward::None),
                critic.products(batch, Backward::Weights),
                actor.products(batch, Backward::Weights),
                critic.products(batch, Backward::Input),
            ]
            .concat(),
        };
        if let Shaping::Select { selector, .. } = &self.shaping {
            out.extend(selector.products(batch, Backward::Weights));
        }
        out
    }

    /// One gradient update on a batch staged with [`Agent::stage_spec`]; returns metrics when
    /// `want_metrics`, and the sum of the shaping rewards F applied to the batch.
    pub fn update(&mut self, batch: &StagedBatch, want_metrics: bool) -> (Option<UpdateMetrics>, f64) {
        let (b, d, w) = (batch.batch as i64, batch.obs_dim as i64, batch.action_width as i64);
        let mut work = match self.work.take() {
            Some(work) if work.batch == batch.batch => work,
            _ => Workspace::new(self, batch.batch, batch.obs_dim, batch.action_width),
        };
        let (metrics, shaping_sum, stepped) = tch::no_grad(|| {
            let sizes = [b * d, b * d, b * (d + w)];
            let upload = Tensor::from_slice(&batch.floats[..(sizes.iter().sum::<i64>() as usize)]);
            let parts = upload.split_with_sizes(sizes, 0);
            let inputs = Inputs {
                obs: parts[0].view([b, d]),
                next_obs: parts[1].view([b, d]),
                obs_action: parts[2].view([b, d + w]),
            };
            let mut metrics = UpdateMetrics::default();
            self.forward_values(&inputs, batch, &mut work);
            let offsets = batch.offsets();
            let (reward, discount) = (
                &batch.floats[offsets[field::REWARD]..][..batch.batch],
                &batch.floats[offsets[field::DISCOUNT]..][..batch.batch],
            );
            let cpu = &mut work.cpu;
            bootstrap(reward, discount, &cpu.v_next, &mut cpu.bootstrap);
            let sum = self.shaping_rewards(&inputs, batch, &mut work, &mut metrics);
            let cpu = &mut work.cpu;
            td_target(&cpu.bootstrap, &cpu.shaping, &mut cpu.target);
            let loss = match self.values {
                Values::Dqn { loss, .. } => loss,
                Values::Ddpg { .. } => TdLoss::Squared,
            };
            metrics.td_loss = td_loss(&cpu.q_sa, &cpu.target, loss, &mut cpu.grad);
            self.backward_values(&inputs, batch, &mut work, &mut metrics);
            let stepped = metrics.td_loss.is_finite() && self.store.adam_step();
            (metrics, sum, stepped)
        });
        self.updates += 1;
        if !stepped {
            self.skipped_updates += 1;
        }
        match self.values {
            Values::Dqn { target: DqnTarget::Soft(tau), .. } | Values::Ddpg { tau, .. } => {
                self.store.polyak_update(tau)
            }
            Values::Dqn { target: DqnTarget::Hard(period), .. } if self.updates.is_multiple_of(period) => {
                self.store.copy_to_target()
            }
            Values::Dqn { .. } => {}
        }
        self.work = Some(work);
        (want_metrics.then_some(metrics), shaping_sum)
    }

    /// Q(s, a) and V(s′) into the CPU buffers (and, for DDPG, the actor's pass and Q(s, μ(s))).
    fn forward_values(&self, inputs: &Inputs, batch: &StagedBatch, work: &mut Workspace) {
        let frozen = self.store.frozen_views();
        let cpu = &mut work.cpu;
        match &self.values {
            Values::Dqn { q, target, .. } => {
                let next_params = if *target == DqnTarget::None { frozen } else { self.store.target_views() };
                read(q.forward_into(next_params, &inputs.next_obs, &mut work.next_value), &mut cpu.next_values);
                read(q.forward_into(frozen, &inputs.obs, &mut work.value), &mut cpu.values);
                let n = cpu.values.len() / batch.batch;
                cpu.v_next.clear();
                cpu.v_next
                    .extend(cpu.next_values.chunks_exact(n).map(|row| row.iter().copied().fold(f32::MIN, f32::max)));
                cpu.q_sa.clear();
                cpu.q_sa.extend(cpu.values.chunks_exact(n).zip(&batch.action_index).map(|(row, &a)| row[a as usize]));
            }
            Values::Ddpg { actor, critic, half_range, mid, .. } => {
                let target = self.store.target_views();
                let d = batch.obs_dim as i64;
                let next_input = work.next_input.as_ref().expect("DDPG buffers");
                let raw =
                    actor.forward_into(target, &inputs.next_obs, work.actor_target.as_mut().expect("DDPG buffers"));
                next_input.narrow(1, 0, d).copy_(&inputs.next_obs);
                next_input.narrow(1, d, raw.size()[1]).copy_(&(raw.tanh() * half_range + mid));
                read(critic.forward_into(target, next_input, &mut work.next_value), &mut cpu.v_next);
                read(critic.forward_into(frozen, &inputs.obs_action, &mut work.value), &mut cpu.q_sa);
                let policy_input = work.policy_input.as_ref().expect("DDPG buffers");
                let raw = actor.forward_into(frozen, &inputs.obs, work.actor.as_mut().expect("DDPG buffers"));
                policy_input.narrow(1, 0, d).copy_(&inputs.obs);
                policy_input.narrow(1, d, raw.size()[1]).copy_(&(raw.tanh() * half_range + mid));
                let at_policy = work.critic_at_policy.as_mut().expect("DDPG buffers");
                read(critic.forward_into(frozen, policy_input, at_policy), &mut cpu.q_pi);
            }
        }
    }

    /// The TD gradient into the Q network or critic, and the actor's loss through the critic into the
    /// actor.
    fn backward_values(&self, inputs: &Inputs, batch: &StagedBatch, work: &mut Workspace, metrics: &mut UpdateMetrics) {
        let (frozen, grads) = (self.store.frozen_views(), self.store.grad_views());
        let rows = batch.batch as i64;
        let cpu = &mut work.cpu;
        match &self.values {
            Values::Dqn { q, .. } => {
                // ∂L/∂Q(s, ·) is the TD gradient at the action taken and zero elsewhere.
                let n = cpu.values.len() / batch.batch;
                cpu.q_grad.clear();
                cpu.q_grad.resize(cpu.values.len(), 0.0);
                for ((row, &a), &g) in cpu.q_grad.chunks_exact_mut(n).zip(&batch.action_index).zip(&cpu.grad) {
                    row[a as usize] = g;
                }
                let grad_out = Tensor::from_slice(&cpu.q_grad).view([rows, n as i64]);
                q.backward(frozen, &inputs.obs, &mut work.value, &grad_out, Some(grads), false);
            }
            Values::Ddpg { actor, critic, half_range, .. } => {
                let grad_q = Tensor::from_slice(&cpu.grad).view([rows, 1]);
                critic.backward(frozen, &inputs.obs_action, &mut work.value, &grad_q, Some(grads), false);
                metrics.actor_loss = ddpg_actor_loss(&cpu.q_pi, &mut cpu.actor_grad);
                let grad_q_pi = Tensor::from_slice(&cpu.actor_grad).view([rows, 1]);
                let policy_input = work.policy_input.as_ref().expect("DDPG buffers");
                let at_policy = work.critic_at_policy.as_mut().expect("DDPG buffers");
                let grad_input =
                    critic.backward(frozen, policy_input, at_policy, &grad_q_pi, None, true).expect("asked");
                let (d, a) = (batch.obs_dim as i64, half_range.size()[0]);
                // a = tanh(z)·half + mid: ∂L/∂z = ∂L/∂a · half · (1 − tanh²z).
                let actor_pass = work.actor.as_mut().expect("DDPG buffers");
                let squashed = actor_pass.output().tanh();
                let grad_z = Tensor::tanh_backward(&(grad_input.narrow(1, d, a) * half_range), &squashed);
                actor.backward(frozen, &inputs.obs, actor_pass, &grad_z, Some(grads), false);
            }
        }
    }

    /// F for every transition (into the CPU buffers) and ΣF; for `select`, also the selector's Eq. 6 targets, its loss and
    /// gradient (into the gradient's views) and its accuracy.
    fn shaping_rewards(
        &mut self,
        inputs: &Inputs,
        batch: &StagedBatch,
        work: &mut Workspace,
        metrics: &mut UpdateMetrics,
    ) -> f64 {
        let (rows, n, offsets) = (batch.batch, batch.num_signals, batch.offsets());
        let dphi = &batch.floats[offsets[field::DPHI]..][..rows * n];
        let updates = self.updates;
        match &mut self.shaping {
            Shaping::Fixed { weights, asr, .. } => {
                if let Some(asr) = asr
                    && updates.is_multiple_of(asr.interval)
                {
                    *weights = asr_alignment_weights(&self.values, &self.store, inputs, batch, &work.cpu, asr.mode);
                }
                let fixed = &batch.floats[offsets[field::FIXED_SHAPING]..][..rows];
                work.cpu.shaping.clear();
                work.cpu.shaping.extend_from_slice(fixed);
                fixed.iter().map(|&f| f64::from(f)).sum()
            }
            Shaping::Select { selector, config, counts, scratch } => {
                let pass = work.selector.as_mut().expect("select buffers");
                let input = match config.input {
                    SelectorInput::StateAction => &inputs.obs_action,
                    SelectorInput::State => &inputs.obs,
                };
                read(selector.forward_into(self.store.frozen_views(), input, pass), &mut scratch.logits);
                selected_shaping(&scratch.logits, dphi, n, config.shaping, &mut scratch.shaping, &mut scratch.choice);
                td_difference(&work.cpu.bootstrap, &work.cpu.q_sa, &mut scratch.delta);
                let denominator = &batch.floats[offsets[field::DENOMINATOR]..][..rows * n];
                selector_targets(&scratch.delta, dphi, denominator, config.c_eps, &mut scratch.target);
                for &k in &scratch.choice {
                    counts[k as usize] += 1;
                }
                let agree = scratch.choice.iter().zip(&scratch.target).filter(|(c, t)| c == t).count();
                metrics.selector_accuracy = agree as f64 / rows as f64;
                let cpu = &mut work.cpu;
                metrics.selector_loss = selector_loss(&scratch.logits, &scratch.target, n, &mut cpu.selector_grad);
                let grad = Tensor::from_slice(&cpu.selector_grad).view([rows as i64, n as i64]);
                let grads = self.store.grad_views();
                selector.backward(self.store.frozen_views(), input, pass, &grad, Some(grads), false);
                cpu.shaping.clone_from(&scratch.shaping);
                scratch.shaping.iter().map(|&f| f64::from(f)).sum()
            }
        }
    }
}

/// Fu et al.'s weights from the gradient alignments, with an autograd pass of Q(s, a) (only every
/// `interval` updates).
fn asr_alignment_weights(
    values: &Values,
    store: &crate::params::ParamStore,
    inputs: &Inputs,
    batch: &StagedBatch,
    cpu: &CpuBuffers,
    mode: rewardmux_actor::config::AsrMode,
) -> Vec<f32> {
    let offsets = batch.offsets();
    let (rows, n) = (batch.batch, batch.num_signals);
    let column = |f: usize, len: usize| Tensor::from_slice(&batch.floats[offsets[f]..][..len]);
    let (reward, discount) = (column(field::REWARD, rows), column(field::DISCOUNT, rows));
    let dphi = column(field::DPHI, rows * n).view([rows as i64, n as i64]);
    let next_value = Tensor::from_slice(&cpu.v_next);
    let alignments = tch::with_grad(|| {
        let q_sa = match values {
            Values::Dqn { q, .. } => {
                let actions = Tensor::from_slice(&batch.action_index).unsqueeze(1);
                q.forward(store.online_views(), &inputs.obs).gather(1, &actions, false).squeeze_dim(1)
            }
            Values::Ddpg { critic, .. } => critic.forward(store.online_views(), &inputs.obs_action).squeeze_dim(1),
        };
        gradient_alignments(store.flat(), &q_sa, &reward, &discount, &next_value, &dphi)
    });
    asr_weights(&alignments, mode)
}

#[cfg(test)]
mod tests;
