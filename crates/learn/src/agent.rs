//! The learner's agent: DQN or DDPG networks, the strategy's selector, and one update.
//!
//! One update, in CleanRL's order: targets under no-grad → predictions → losses → one backward and one
//! Adam step over every network ([`ParamStore::minimize`]) → Polyak update of the targets. The losses do
//! not share gradients: the TD target and δ are detached, F carries no selector gradient, and the
//! actor's loss goes through a detached copy of the critic. Hence one backward of their sum gives each
//! network the gradient of its own loss.
//!
//! DDPG choice: the actor loss uses the critic from before this update's critic step (both step
//! together), where the Keras example steps the critic first; with τ = 0.005 targets the difference is
//! one step of lag in the actor's critic.

use std::collections::BTreeMap;

mod update;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::Space;
use tch::{Kind, Tensor};

use crate::LearnError;
use crate::mlp::{Mlp, OutputActivation};
use crate::params::{AdamConfig, ParamLayout, ParamStore};
use crate::replay::{ActionEncoding, StageSpec};
use rewardmux_actor::RunConfig;
use rewardmux_actor::config::{
    AgentConfig, AsrConfig, Denominator, DqnTarget, SelectConfig, SelectorInput, StrategyConfig, TdLoss,
    TerminalPotential,
};
use rewardmux_actor::policy::PolicyShape;

/// Losses and selector quality of one update (read only when asked: each costs a libtorch sync).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct UpdateMetrics {
    /// Mean squared TD error of the Q network or critic.
    pub td_loss: f64,
    /// −Q(s, μ(s)) of the DDPG actor (0 for DQN).
    pub actor_loss: f64,
    /// Cross-entropy of the selector (0 without one).
    pub selector_loss: f64,
    /// Fraction of the batch where the selector's most probable signal is its target (0 without one).
    pub selector_accuracy: f64,
}

enum Values {
    Dqn { q: Mlp, target: DqnTarget, loss: TdLoss },
    Ddpg { actor: Mlp, critic: Mlp, half_range: Tensor, mid: Tensor, tau: f64 },
}

enum Shaping {
    /// Computed on the CPU while staging: `None` (zero weights), `Sum`, `Asr` (weights recomputed).
    Fixed {
        weights: Vec<f32>,
        scale: f32,
        asr: Option<AsrConfig>,
    },
    Select {
        selector: Mlp,
        config: SelectConfig,
        counts: Vec<u64>,
        scratch: SelectScratch,
    },
}

/// CPU buffers of the selector's per-transition arithmetic, reused across updates.
#[derive(Default)]
struct SelectScratch {
    logits: Vec<f32>,
    delta: Vec<f32>,
    shaping: Vec<f32>,
    choice: Vec<i64>,
    target: Vec<i64>,
}

/// Per-transition results of the last `select` update (see [`Agent::last_selection`]).
#[derive(Debug, Clone, Copy)]
pub struct SelectionExtras<'a> {
    /// The selector's most probable signal per transition.
    pub choice: &'a [i64],
    /// The Eq. 6 target per transition.
    pub target: &'a [i64],
    /// The shaping reward F applied per transition.
    pub shaping: &'a [f32],
    /// The TD difference δ per transition.
    pub delta: &'a [f32],
}

/// The networks and optimiser state of one run, and its update rule.
pub struct Agent {
    store: ParamStore,
    values: Values,
    shaping: Shaping,
    gamma: f32,
    terminal_potential: TerminalPotential,
    encoding: ActionEncoding,
    policy: PolicyShape,
    updates: u64,
    /// Updates whose Adam step was refused because a new value would not have been finite.
    skipped_updates: u64,
    /// The update's buffers, made at the first update (for its batch size).
    work: Option<update::Workspace>,
}

impl std::fmt::Debug for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent").field("policy", &self.policy).field("updates", &self.updates).finish()
    }
}

impl Agent {
    /// Builds the networks for `obs_dim` observations, `action_space` and `num_signals` signals, with
    /// parameters initialised from `seed`.
    pub fn new(config: &RunConfig, obs_dim: usize, action_space: &Space, num_signals: usize, seed: u64) -> Self {
        let (agent, strategy) = (&config.agent, &config.strategy);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut layout = ParamLayout::new(agent.init());
        let d = obs_dim as i64;
        // The policy network is built first so that its parameters are the flat tensor's prefix.
        let policy = PolicyShape::of(agent, obs_dim, action_space);
        let (values, encoding, with_target) = match (agent, action_space) {
            (AgentConfig::Dqn(c), Space::Discrete { n }) => {
                let n = i64::from(*n);
                let q =
                    Mlp::build(&mut layout, "q", &widths(d, &c.hidden, n), OutputActivation::Linear, c.lr, &mut rng);
                let target = c.target();
                let values = Values::Dqn { q, target, loss: c.loss };
                (values, ActionEncoding::OneHot(n as usize), target != DqnTarget::None)
            }
            (AgentConfig::Ddpg(c), Space::Box { low, high }) => {
                let a = low.len() as i64;
                let actor = Mlp::build(
                    &mut layout,
                    "actor",
                    &widths(d, &c.hidden, a),
                    OutputActivation::Tanh,
                    c.actor_lr,
                    &mut rng,
                );
                let critic_widths = widths(d + a, &c.hidden, 1);
                let critic =
                    Mlp::build(&mut layout, "critic", &critic_widths, OutputActivation::Linear, c.critic_lr, &mut rng);
                let half: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h - l) / 2.0).collect();
                let mid: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h + l) / 2.0).collect();
                let values = Values::Ddpg {
                    actor,
                    critic,
                    half_range: Tensor::from_slice(&half),
                    mid: Tensor::from_slice(&mid),
                    tau: c.tau,
                };
                (values, ActionEncoding::Raw, true)
            }
            _ => panic!("agent and action space disagree (RunConfig::validate rejects this)"),
        };
        let selector_inputs = match strategy {
            StrategyConfig::Select(c) if c.input == SelectorInput::State => d,
            _ => d + encoding.width(action_space.flat_dim()) as i64,
        };
        let shaping = build_shaping(strategy, num_signals, selector_inputs, &mut layout, &mut rng);
        Self {
            store: ParamStore::new(layout, AdamConfig::default(), with_target),
            values,
            shaping,
            gamma: agent.gamma(),
            terminal_potential: config.potential.terminal,
            encoding,
            policy,
            updates: 0,
            skipped_updates: 0,
            work: None,
        }
    }

    /// The policy network's shape (Q network or actor).
    pub fn policy_shape(&self) -> &PolicyShape {
        &self.policy
    }

    /// Copies the policy network's parameters (PyTorch layout) into `out`.
    pub fn policy_weights(&self, out: &mut Vec<f32>) {
        let n = self.policy.num_params();
        out.resize(n, 0.0);
        self.store.flat().detach().narrow(0, 0, n as i64).copy_data(out, n);
    }

    /// Updates done (skipped ones included: they consumed their batch).
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Updates that changed nothing because their loss, gradient or step was not finite.
    pub fn skipped_updates(&self) -> u64 {
        self.skipped_updates
    }

    /// Whether every parameter is finite: nothing else is published or checkpointed.
    pub fn all_finite(&self) -> bool {
        self.store.all_finite()
    }

    /// How often each signal was the selector's choice in the updates since the last call (`select`
    /// only; empty otherwise). Resets the counts.
    pub fn take_selection_counts(&mut self) -> Vec<u64> {
        match &mut self.shaping {
            Shaping::Select { counts, .. } => {
                let values = counts.clone();
                counts.fill(0);
                values
            }
            Shaping::Fixed { .. } => Vec::new(),
        }
    }

    /// What staging must compute on the CPU for this agent (see [`StageSpec`]).
    pub fn stage_spec(&self) -> StageSpec<'_> {
        let (scale, weights, denominator_gamma) = match &self.shaping {
            Shaping::Fixed { weights, scale, .. } => (*scale, Some(weights.as_slice()), self.gamma),
            Shaping::Select { config, .. } => match config.denominator {
                Denominator::Discounted => (config.scale, None, self.gamma),
                Denominator::Printed => (config.scale, None, 1.0),
            },
        };
        StageSpec {
            gamma: self.gamma,
            encoding: self.encoding,
            scale,
            weights,
            zero_terminal_potential: self.terminal_potential == TerminalPotential::Zero,
            denominator_gamma,
        }
    }

    /// For `select`, what the last update computed per transition: the selector's most probable signal,
    /// its Eq. 6 target, the shaping reward F and the TD difference δ (for inspection and tests).
    pub fn last_selection(&self) -> Option<SelectionExtras<'_>> {
        let Shaping::Select { scratch, .. } = &self.shaping else { return None };
        Some(SelectionExtras {
            choice: &scratch.choice,
            target: &scratch.target,
            shaping: &scratch.shaping,
            delta: &scratch.delta,
        })
    }

    /// The policy network's outputs through libtorch at each of the `obs.len() / obs_dim` observations:
    /// Q values (DQN) or the action within its bounds (DDPG), row after row. What a worker computes in
    /// plain Rust from [`Agent::policy_weights`]; here for evaluation and to check that the two agree.
    pub fn policy_outputs(&self, obs: &[f32]) -> Vec<f32> {
        let obs_dim = self.policy.widths[0];
        let rows = (obs.len() / obs_dim) as i64;
        let obs = Tensor::from_slice(obs).view([rows, obs_dim as i64]);
        let views = self.store.online_views();
        let out = tch::no_grad(|| match &self.values {
            Values::Dqn { q, .. } => q.forward(views, &obs),
            Values::Ddpg { actor, half_range, mid, .. } => actor.forward(views, &obs) * half_range + mid,
        });
        Vec::<f32>::try_from(out.flatten(0, -1)).expect("the outputs are a float tensor")
    }

    /// For `select`: the signal the selector picks, Σ(s, π(s)), at each of the `obs.len() / obs_dim`
    /// observations, with π the greedy policy (argmax Q for DQN, the actor for DDPG). `None` for the
    /// other strategies. Used to draw what a trained selector learned.
    pub fn selector_choices(&self, obs: &[f32], obs_dim: usize) -> Option<Vec<usize>> {
        let Shaping::Select { selector, config, .. } = &self.shaping else { return None };
        let views = self.store.online_views();
        let rows = (obs.len() / obs_dim) as i64;
        let obs = Tensor::from_slice(obs).view([rows, obs_dim as i64]);
        let choices = tch::no_grad(|| {
            let action = match &self.values {
                Values::Dqn { q, .. } => {
                    let greedy = q.forward(views, &obs).argmax(1, false);
                    let ActionEncoding::OneHot(n) = self.encoding else { unreachable!("DQN actions are one-hot") };
                    greedy.one_hot(n as i64).to_kind(Kind::Float)
                }
                Values::Ddpg { actor, half_range, mid, .. } => actor.forward(views, &obs) * half_range + mid,
            };
            let input = match config.input {
                SelectorInput::StateAction => Tensor::cat(&[&obs, &action], 1),
                SelectorInput::State => obs.shallow_clone(),
            };
            selector.forward(views, &input).argmax(1, false)
        });
        let choices = Vec::<i64>::try_from(&choices).expect("argmax gives an int64 vector");
        Some(choices.into_iter().map(|k| k as usize).collect())
    }

    /// Writes the online networks (no targets, no optimiser state) to a safetensors file that PyTorch's
    /// `safetensors.torch.load_file` reads: a trained run's result, a few hundred kB where a checkpoint
    /// with its replay is megabytes.
    pub fn save_networks(&self, path: &std::path::Path) -> Result<(), tch::TchError> {
        Tensor::write_safetensors(&self.store.online_tensors(), path)
    }

    /// Loads what [`Agent::save_networks`] wrote.
    pub fn load_networks(&mut self, path: &std::path::Path) -> Result<(), LearnError> {
        let tensors = Tensor::read_safetensors(path)?;
        self.store.load_online(&tensors.into_iter().collect())
    }

    /// Every tensor of the agent (networks, targets, Adam state, ASR weights) by name.
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = self.store.named_tensors();
        if let Shaping::Fixed { weights, asr: Some(_), .. } = &self.shaping {
            out.push(("asr/weights".into(), Tensor::from_slice(weights)));
        }
        out.push(("agent/updates".into(), Tensor::from_slice(&[self.updates as i64])));
        out.push(("agent/skipped_updates".into(), Tensor::from_slice(&[self.skipped_updates as i64])));
        out
    }

    /// Restores what [`Agent::named_tensors`] wrote.
    pub fn load_named(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        self.store.load_named(tensors)?;
        if let Shaping::Fixed { weights, asr: Some(_), .. } = &mut self.shaping {
            let lacks = || LearnError::Checkpoint("checkpoint lacks asr/weights".into());
            *weights = Vec::<f32>::try_from(tensors.get("asr/weights").ok_or_else(lacks)?)?;
        }
        let lacks = || LearnError::Checkpoint("checkpoint lacks agent/updates".into());
        let updates = tensors.get("agent/updates").ok_or_else(lacks)?;
        self.updates = updates.int64_value(&[0]) as u64;
        // Checkpoints from before the update guard have no count: none was skipped then.
        self.skipped_updates = tensors.get("agent/skipped_updates").map_or(0, |t| t.int64_value(&[0]) as u64);
        Ok(())
    }
}

/// The strategy's shaping: fixed weights (`none`, `sum`, `asr`) or the selector network, built into
/// `layout` after the value networks.
fn build_shaping(
    strategy: &StrategyConfig,
    num_signals: usize,
    selector_inputs: i64,
    layout: &mut ParamLayout,
    rng: &mut ChaCha8Rng,
) -> Shaping {
    match strategy {
        StrategyConfig::None => Shaping::Fixed { weights: vec![0.0; num_signals], scale: 0.0, asr: None },
        StrategyConfig::Sum { weights, scale } => Shaping::Fixed {
            weights: weights.clone().unwrap_or_else(|| vec![1.0; num_signals]),
            scale: *scale,
            asr: None,
        },
        StrategyConfig::Asr(c) => Shaping::Fixed {
            // Until the first recomputation: equal weights, L2-normalised.
            weights: vec![1.0 / (num_signals as f32).sqrt(); num_signals],
            scale: c.scale,
            asr: Some(c.clone()),
        },
        StrategyConfig::Select(c) => {
            let selector_widths = widths(selector_inputs, &c.hidden, num_signals as i64);
            let selector = Mlp::build(layout, "selector", &selector_widths, OutputActivation::Linear, c.lr, rng);
            Shaping::Select {
                selector,
                config: c.clone(),
                counts: vec![0; num_signals],
                scratch: SelectScratch::default(),
            }
        }
    }
}

fn widths(inputs: i64, hidden: &[i64], outputs: i64) -> Vec<i64> {
    std::iter::once(inputs).chain(hidden.iter().copied()).chain(std::iter::once(outputs)).collect()
}
