//! The environment interface, with Gymnasium 1.x semantics.

use crate::{EnvError, Space};

/// What one step returned besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The environment's own reward (never shaped).
    pub reward: f64,
    /// The episode reached a terminal state: the value of the next state is zero.
    pub terminated: bool,
    /// The episode was cut (time limit): the next state still has a value, so it is bootstrapped.
    pub truncated: bool,
}

/// An environment's observation and action spaces.
#[derive(Debug, Clone, PartialEq)]
pub struct Spaces {
    /// What observations look like.
    pub observation: Space,
    /// What actions look like.
    pub action: Space,
}

/// A simulator with Gymnasium's `reset` / `step`. Stepping writes into caller buffers and allocates nothing.
///
/// `step` assumes a valid action (see [`Space::check`]); callers that take actions from outside check first.
pub trait Env: Send {
    /// The observation and action spaces.
    fn spaces(&self) -> &Spaces;
    /// The space of observations.
    fn observation_space(&self) -> &Space {
        &self.spaces().observation
    }
    /// The space of actions.
    fn action_space(&self) -> &Space {
        &self.spaces().action
    }
    /// Samples an initial state from Gymnasium's initial-state ranges and writes its observation.
    /// `seed` re-seeds the environment's generator; `None` continues its stream.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]);
    /// Applies `action` and writes the next observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step;
    /// The simulator state (see [`crate::EnvSpec::state_layout`]).
    fn state(&self) -> Vec<f64>;
    /// Sets the exact simulator state, as after a reset, and writes its observation.
    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError>;
    /// Writes the named state features (see [`crate::EnvSpec::features`]) of the current state.
    fn features(&self, out: &mut [f64]);
}
