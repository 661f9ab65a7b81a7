//! Acting: the policy network evaluated in plain Rust, and exploration.
//!
//! Acting evaluates one observation at a time; through libtorch that is ~20 operations (~150 µs here),
//! while the same MLP in Rust takes a few microseconds for 64-wide layers. The learner hands the
//! policy's parameters over as one `f32` vector (`rewardmux_learn::Agent::policy_weights`), which is also
//! what a remote worker receives.

use rand::Rng;
use rewardmux_envs::Space;
use serde::{Deserialize, Serialize};

mod heads;
mod layers;
mod noise;
pub use heads::{HeadRule, ValueHeads};
use noise::sample_tanh_gaussian;
pub use noise::{GaussianNoise, OrnsteinUhlenbeck};

/// What a worker needs to act, whatever learner trains the policy: the policy network's hidden widths
/// (its input and output widths follow from the spaces and the exploration) and its exploration. Each
/// learner's config gives one (`rewardmux_learn::agent`'s registry) and the learner sends it to its
/// workers; acting reads nothing else, so a new learner that acts as an existing one does needs no
/// acting code of its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActingSpec {
    /// Hidden layer widths of the policy network.
    pub hidden: Vec<usize>,
    /// How actions depart from the policy's.
    pub exploration: ExplorationSpec,
    /// Several value heads and their acting rule (a strategy's: `confidence`, `vote`); absent, one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heads: Option<ValueHeads>,
}

/// An exploration schedule, before it has state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ExplorationSpec {
    /// ε-greedy over a Q network's outputs (discrete actions).
    EpsilonGreedy {
        /// ε of the first action.
        start: f64,
        /// Multiplier per finished episode (unused with `linear_steps`).
        decay: f64,
        /// Floor.
        min: f64,
        /// When set, ε falls linearly from `start` to `min` over this many actions instead.
        linear_steps: Option<u64>,
    },
    /// Ornstein–Uhlenbeck noise added to a deterministic actor's action (continuous actions).
    OrnsteinUhlenbeck {
        /// Mean reversion θ.
        theta: f64,
        /// Volatility σ.
        sigma: f64,
        /// Time step.
        dt: f64,
    },
    /// Gaussian noise N(0, (σ·half range)²) added to a deterministic actor's action and clipped to the
    /// bounds (TD3): σ is relative to the half range, as CleanRL's and Stable-Baselines3's
    /// `exploration_noise` in actions scaled to [−1, 1].
    Gaussian {
        /// Standard deviation relative to the half range.
        sigma: f64,
    },
    /// The policy is a Gaussian squashed by tanh into the bounds (SAC), and samples its own actions:
    /// the network gives each action dimension's mean and log σ, the latter squashed into
    /// [`log_std_min`, `log_std_max`] (CleanRL's `LOG_STD_MIN`/`MAX` and its tanh rescaling).
    TanhGaussian {
        /// Smallest log σ.
        log_std_min: f64,
        /// Largest log σ.
        log_std_max: f64,
    },
}

/// The shape of the policy network: Q network (DQN: outputs are action values), deterministic actor
/// (DDPG, TD3: `tanh` outputs scaled to the action bounds) or tanh-Gaussian policy (SAC: a mean and a
/// log σ per action dimension).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyShape {
    /// Layer widths, input first.
    pub widths: Vec<usize>,
    /// `Some((low, high))` per action dimension for an actor; `None` for a Q network.
    pub action_bounds: Option<Vec<(f32, f32)>>,
    /// For a tanh-Gaussian policy, the range log σ is squashed into; its outputs are the means (before
    /// tanh) and then the log σ of the action dimensions.
    pub log_std_range: Option<(f32, f32)>,
    /// For a Q network of several heads, their count and rule: its outputs are `count` rows of action
    /// values, and the parameters end with the rule's extra numbers ([`ValueHeads::extra_params`]).
    pub heads: Option<ValueHeads>,
}

/// a = low + (tanh(z) + 1)/2 · (high − low): a pre-activation squashed into `[low, high]`.
fn squash(z: f32, (low, high): (f32, f32)) -> f32 {
    low + (z.tanh() + 1.0) * 0.5 * (high - low)
}

impl PolicyShape {
    /// The policy network of `acting` for `obs_dim` observations and `action_space`: a Q network over
    /// discrete actions, a `tanh` actor within continuous ones. The learner and remote workers derive it
    /// the same way.
    pub fn of(acting: &ActingSpec, obs_dim: usize, action_space: &Space) -> Self {
        let widths = |outputs: usize| {
            std::iter::once(obs_dim).chain(acting.hidden.iter().copied()).chain(std::iter::once(outputs)).collect()
        };
        let log_std_range = match acting.exploration {
            ExplorationSpec::TanhGaussian { log_std_min, log_std_max } => {
                Some((log_std_min as f32, log_std_max as f32))
            }
            _ => None,
        };
        match action_space {
            Space::Discrete { n } => {
                let heads = acting.heads;
                let outputs = *n as usize * heads.map_or(1, |h| h.count);
                PolicyShape { widths: widths(outputs), action_bounds: None, log_std_range, heads }
            }
            // Heads are refused with continuous actions (`rewardmux_learn::strategy`'s check).
            Space::Box { low, high } => PolicyShape {
                widths: widths(low.len() * if log_std_range.is_some() { 2 } else { 1 }),
                action_bounds: Some(low.iter().copied().zip(high.iter().copied()).collect()),
                log_std_range,
                heads: None,
            },
        }
    }

    /// Number of numbers the policy is published as: the network's parameters
    /// ([`PolicyShape::network_params`]) then its heads' extra numbers.
    pub fn num_params(&self) -> usize {
        self.network_params() + self.heads.map_or(0, |h| h.extra_params())
    }

    /// Number of the network's parameters (weights and biases, PyTorch layout: weight `out × in` then
    /// bias).
    pub fn network_params(&self) -> usize {
        self.widths.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// The action values ε-greedy and the greedy action read from `outputs`: the network's own, or
    /// its heads' combination into `combined`.
    fn action_values<'a>(&self, params: &[f32], outputs: &'a [f32], combined: &'a mut Vec<f32>) -> &'a [f32] {
        match &self.heads {
            None => outputs,
            Some(heads) => {
                heads.combine(outputs, &params[self.network_params()..], combined);
                combined
            }
        }
    }

    /// Evaluates the network on `obs` with `params`, writing the outputs: Q values, the action, or a
    /// tanh-Gaussian's means (before tanh) then log σ. `hidden` is scratch space, resized as needed and
    /// reused.
    pub fn forward(&self, params: &[f32], obs: &[f32], hidden: &mut [Vec<f32>; 2], out: &mut [f32]) {
        debug_assert_eq!(params.len(), self.num_params());
        let layers = self.widths.len() - 1;
        let mut offset = 0;
        hidden[0].clear();
        hidden[0].extend_from_slice(obs);
        for l in 0..layers {
            let (n_in, n_out) = (self.widths[l], self.widths[l + 1]);
            let weight = &params[offset..offset + n_in * n_out];
            let bias = &params[offset + n_in * n_out..offset + n_in * n_out + n_out];
            offset += n_in * n_out + n_out;
            let [input, output] = hidden;
            let (src, dst) = if l % 2 == 0 { (&*input, output) } else { (&*output, input) };
            layers::affine(weight, bias, src, l + 1 < layers, dst);
        }
        let result = &hidden[layers % 2];
        match (&self.action_bounds, self.log_std_range) {
            (None, _) => out.copy_from_slice(result),
            (Some(bounds), None) => {
                for ((o, &z), &bound) in out.iter_mut().zip(result).zip(bounds) {
                    *o = squash(z, bound);
                }
            }
            (Some(bounds), Some(range)) => {
                let (mean, log_std) = out.split_at_mut(bounds.len());
                mean.copy_from_slice(&result[..bounds.len()]);
                for (o, &z) in log_std.iter_mut().zip(&result[bounds.len()..]) {
                    *o = squash(z, range);
                }
            }
        }
    }

    /// The greedy action from [`PolicyShape::forward`]'s `outputs` into `action`: the argmax of Q (of
    /// the heads' combination), the actor's action, or a tanh-Gaussian's squashed mean.
    fn greedy(&self, outputs: &[f32], action: &mut [f32]) {
        match (&self.action_bounds, self.log_std_range) {
            (None, _) => action[0] = greedy_action(outputs) as f32,
            (Some(_), None) => action.copy_from_slice(outputs),
            (Some(bounds), Some(_)) => {
                for ((a, &mean), &bound) in action.iter_mut().zip(outputs).zip(bounds) {
                    *a = squash(mean, bound);
                }
            }
        }
    }
}

/// The argmax of `q` (the first maximum on ties).
pub fn greedy_action(q: &[f32]) -> usize {
    q.iter().enumerate().fold(0, |best, (i, v)| if *v > q[best] { i } else { best })
}

/// ε-greedy with ε multiplied by `decay` after every episode, down to `min` (the paper's DQN schedule),
/// or falling linearly with the actions taken.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpsilonGreedy {
    /// Probability of a uniformly random action now.
    pub epsilon: f64,
    /// Multiplier per finished episode (unused with `linear`).
    pub decay: f64,
    /// Floor.
    pub min: f64,
    /// The linear schedule, when the config asks for one (absent in checkpoints from before it).
    #[serde(default)]
    pub linear: Option<LinearEpsilon>,
}

/// ε = start − (start − min)·t / steps for the action numbered t (from 0, every copy's action counted),
/// and `min` from t = steps on: Stable-Baselines3's `LinearSchedule` over the same count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinearEpsilon {
    /// ε of the first action.
    pub start: f64,
    /// Actions over which ε reaches its floor.
    pub steps: u64,
    /// Actions taken so far.
    pub taken: u64,
}

impl EpsilonGreedy {
    /// The paper's schedule: ε from `start`, times `decay` per episode, down to `min`.
    pub fn per_episode(start: f64, decay: f64, min: f64) -> Self {
        Self { epsilon: start, decay, min, linear: None }
    }

    /// ε from `start` down to `min` linearly over `steps` actions.
    pub fn linear(start: f64, min: f64, steps: u64) -> Self {
        Self { epsilon: start, decay: 1.0, min, linear: Some(LinearEpsilon { start, steps, taken: 0 }) }
    }

    /// The action: random with probability ε, else the argmax of `q` (first maximum on ties); a linear
    /// schedule then moves ε on by one action.
    pub fn act(&mut self, q: &[f32], rng: &mut impl Rng) -> usize {
        let action = if rng.random::<f64>() < self.epsilon { rng.random_range(0..q.len()) } else { greedy_action(q) };
        if let Some(l) = &mut self.linear {
            l.taken += 1;
            self.epsilon = if l.taken >= l.steps {
                self.min
            } else {
                l.start + (self.min - l.start) * (l.taken as f64 / l.steps as f64)
            };
        }
        action
    }

    /// Applies the per-episode decay (none under a linear schedule).
    pub fn end_episode(&mut self) {
        if self.linear.is_none() {
            self.epsilon = (self.epsilon * self.decay).max(self.min);
        }
    }
}

/// Exploration state of an actor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Exploration {
    /// DQN: ε-greedy, decayed per episode.
    Epsilon(EpsilonGreedy),
    /// DDPG: one Ornstein–Uhlenbeck process per environment copy.
    Ou(Vec<OrnsteinUhlenbeck>),
    /// TD3: Gaussian noise on the actor's action.
    Gaussian(GaussianNoise),
    /// SAC: the policy samples its own actions; the mean σ of the last action drawn, for metrics.
    Sampled {
        /// The mean σ over the dimensions of the last action.
        last_std: f64,
    },
    /// None: the greedy action (DQN), the actor's own output (DDPG, TD3) or the squashed mean (SAC),
    /// for evaluation.
    Greedy,
}

impl Exploration {
    /// The schedule `acting` asks for, for `copies` environment copies with `action_dim` actions.
    pub fn of(acting: &ActingSpec, copies: usize, action_dim: usize) -> Self {
        match acting.exploration {
            ExplorationSpec::EpsilonGreedy { start, decay, min, linear_steps } => {
                Exploration::Epsilon(match linear_steps {
                    Some(steps) => EpsilonGreedy::linear(start, min, steps),
                    None => EpsilonGreedy::per_episode(start, decay, min),
                })
            }
            ExplorationSpec::OrnsteinUhlenbeck { theta, sigma, dt } => {
                Exploration::Ou((0..copies).map(|_| OrnsteinUhlenbeck::new(theta, sigma, dt, action_dim)).collect())
            }
            ExplorationSpec::Gaussian { sigma } => Exploration::Gaussian(GaussianNoise { sigma }),
            ExplorationSpec::TanhGaussian { .. } => Exploration::Sampled { last_std: 0.0 },
        }
    }

    /// ε, the noise's σ, or the mean σ of a sampling policy's last action, for metrics.
    pub fn level(&self) -> f64 {
        match self {
            Exploration::Epsilon(e) => e.epsilon,
            Exploration::Ou(ou) => ou.first().map_or(0.0, |o| o.sigma),
            Exploration::Gaussian(noise) => noise.sigma,
            Exploration::Sampled { last_std } => *last_std,
            Exploration::Greedy => 0.0,
        }
    }
}

/// Acts for K environment copies: the policy network on each observation, then exploration.
#[derive(Debug, Clone)]
pub struct Actor {
    shape: PolicyShape,
    params: Vec<f32>,
    /// The exploration state (checkpointed by its owner).
    pub exploration: Exploration,
    hidden: [Vec<f32>; 2],
    outputs: Vec<f32>,
    /// Several heads' combined action values.
    combined: Vec<f32>,
}

impl Actor {
    /// An actor of `shape` with `params` and `exploration`.
    pub fn new(shape: PolicyShape, params: Vec<f32>, exploration: Exploration) -> Self {
        let outputs = vec![0.0; *shape.widths.last().expect("policy has layers")];
        Self { shape, params, exploration, hidden: [Vec::new(), Vec::new()], outputs, combined: Vec::new() }
    }

    /// Numbers per action: 1 (an index) for a discrete policy, the action dimension for a continuous one.
    pub fn action_width(&self) -> usize {
        self.shape.action_bounds.as_ref().map_or(1, Vec::len)
    }

    /// The policy's parameters, to overwrite with newer ones (length [`PolicyShape::num_params`]).
    pub fn params_mut(&mut self) -> &mut Vec<f32> {
        &mut self.params
    }

    /// Writes one action per copy: `obs` is `K × obs_dim`, `actions` `K × action_dim`.
    pub fn act(&mut self, obs: &[f32], actions: &mut [f32], rng: &mut impl Rng) {
        let d = self.shape.widths[0];
        let copies = obs.len() / d;
        let a_dim = actions.len() / copies;
        for k in 0..copies {
            self.shape.forward(&self.params, &obs[k * d..(k + 1) * d], &mut self.hidden, &mut self.outputs);
            let action = &mut actions[k * a_dim..(k + 1) * a_dim];
            let bounds = self.shape.action_bounds.as_deref().unwrap_or_default();
            let values = self.shape.action_values(&self.params, &self.outputs, &mut self.combined);
            match &mut self.exploration {
                Exploration::Epsilon(e) => action[0] = e.act(values, rng) as f32,
                Exploration::Ou(ou) => {
                    action.copy_from_slice(&self.outputs);
                    ou[k].perturb(action, bounds, rng);
                }
                Exploration::Gaussian(noise) => {
                    action.copy_from_slice(&self.outputs);
                    noise.perturb(action, bounds, rng);
                }
                Exploration::Sampled { last_std } => {
                    *last_std = sample_tanh_gaussian(&self.outputs, bounds, action, rng);
                }
                Exploration::Greedy => self.shape.greedy(values, action),
            }
        }
    }

    /// Copy `k` finished an episode: decay ε, or restart that copy's noise process.
    pub fn end_episode(&mut self, k: usize) {
        match &mut self.exploration {
            Exploration::Epsilon(e) => e.end_episode(),
            Exploration::Ou(ou) => ou[k].reset(),
            Exploration::Gaussian(_) | Exploration::Sampled { .. } | Exploration::Greedy => {}
        }
    }
}

#[cfg(test)]
mod tests;
