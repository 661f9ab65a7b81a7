//! The seams between acting and learning, in Acme's words: an [`Adder`] takes what the environment loop
//! produced (columnar transitions and finished episodes) and a [`VariableSource`] hands it newer policy
//! weights. In one process the adder is the learner's replay and the source its agent; in a worker they
//! are the wire batch and the learner's weights stream. The acting code is the same in both.

/// Transitions held column by column (a vector environment's step, a wire batch): field `i` of row `t`
/// is at `[t · width + i]`. Every column has the same number of rows, [`Transitions::len`].
#[derive(Debug, Clone, Copy)]
pub struct Transitions<'a> {
    /// States acted in (`rows × obs_dim`).
    pub obs: &'a [f32],
    /// Actions taken (`rows × action_dim`; a discrete action is one value holding its index).
    pub action: &'a [f32],
    /// Environment rewards.
    pub reward: &'a [f32],
    /// States reached (`rows × obs_dim`).
    pub next_obs: &'a [f32],
    /// Whether the state reached is terminal: only this masks the bootstrap.
    pub terminated: &'a [bool],
    /// Whether a time limit cut the episode: the bootstrap is kept.
    pub truncated: &'a [bool],
    /// φᵢ(s) per signal (`rows × n`).
    pub phi: &'a [f32],
    /// φᵢ(s′) per signal (`rows × n`).
    pub next_phi: &'a [f32],
}

impl Transitions<'_> {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }
}

/// Owned columns with the layout of [`Transitions`], reused across steps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransitionBuffer {
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    phi: Vec<f32>,
    next_phi: Vec<f32>,
}

impl TransitionBuffer {
    /// Empties the buffer, keeping its memory.
    pub fn clear(&mut self) {
        for column in [&mut self.obs, &mut self.action, &mut self.reward, &mut self.next_obs, &mut self.phi] {
            column.clear();
        }
        self.next_phi.clear();
        self.terminated.clear();
        self.truncated.clear();
    }

    /// Appends row `t` of `from`.
    pub fn push_row(&mut self, from: &Transitions<'_>, t: usize) {
        let rows = from.len();
        let row = |column: &[f32]| {
            let width = column.len() / rows;
            t * width..(t + 1) * width
        };
        self.obs.extend_from_slice(&from.obs[row(from.obs)]);
        self.action.extend_from_slice(&from.action[row(from.action)]);
        self.reward.push(from.reward[t]);
        self.next_obs.extend_from_slice(&from.next_obs[row(from.next_obs)]);
        self.terminated.push(from.terminated[t]);
        self.truncated.push(from.truncated[t]);
        self.phi.extend_from_slice(&from.phi[row(from.phi)]);
        self.next_phi.extend_from_slice(&from.next_phi[row(from.next_phi)]);
    }

    /// The buffer as columns.
    pub fn view(&self) -> Transitions<'_> {
        Transitions {
            obs: &self.obs,
            action: &self.action,
            reward: &self.reward,
            next_obs: &self.next_obs,
            terminated: &self.terminated,
            truncated: &self.truncated,
            phi: &self.phi,
            next_phi: &self.next_phi,
        }
    }
}

/// An episode an environment copy finished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    /// Return in the environment's own reward (never the shaped one).
    pub env_return: f64,
    /// Steps in the episode.
    pub length: u32,
    /// Exploration level when it ended: ε for DQN, OU σ for DDPG, the Gaussian σ for TD3, SAC's mean σ.
    pub exploration: f64,
    /// Policy version the episode's last action was taken with.
    pub weights_version: u64,
    /// The environment copy that ran it.
    pub copy: u32,
}

/// Where the environment loop puts what it produced.
pub trait Adder {
    /// Takes transitions acted with policy version `weights_version` (every φ in them is finite), row `t`
    /// from environment copy `copies[t]`.
    fn add(&mut self, transitions: &Transitions<'_>, copies: &[u32], weights_version: u64);

    /// Takes a finished episode, after the transitions of the step that ended it.
    fn end_episode(&mut self, episode: EpisodeEnd);

    /// Notes that copy `copy`'s episode ended at a transition just added, but is not reported (one of
    /// its transitions was dropped, or its return is not a number). Only a wire adder needs it: the
    /// learner pairs every ending transition it receives with a summary.
    fn end_unreported_episode(&mut self, copy: u32) {
        let _ = copy;
    }
}

/// Where the environment loop gets newer policy weights from.
pub trait VariableSource {
    /// Writes the newest policy parameters into `params` when their version differs from `version`,
    /// and updates `version`; returns whether anything changed.
    fn refresh(&mut self, version: &mut u64, params: &mut Vec<f32>) -> bool;
}
