//! `MountainCar-v0` and `MountainCarContinuous-v0`, as in Gymnasium 1.x.
//!
//! The discrete car keeps a float64 state throughout. The continuous car stores its state as float32
//! after every step (while `reset` leaves float64), so its arithmetic follows numpy's promotion rules:
//! float32 where the state or the float32 action is float32, float64 where Python floats meet float64.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{ResetRng, check_state};
use crate::{Env, EnvError, Space, Spaces, Step};

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GRAVITY: f64 = 0.0025;

/// The reward the continuous car pays per step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContinuousCarReward {
    /// Gymnasium's: +100 on reaching the goal, −0.1·a² every step (a unclipped).
    #[default]
    Gymnasium,
    /// Fu et al. (2019)'s variant: −1 every step until the goal, whatever the action.
    MinusOnePerStep,
}

fn observation_space() -> Space {
    Space::Box { low: vec![MIN_POSITION as f32, -MAX_SPEED as f32], high: vec![MAX_POSITION as f32, MAX_SPEED as f32] }
}

/// Initial state: position uniform in [−0.6, −0.4), velocity 0.
fn initial_state(rng: &mut impl Rng) -> [f64; 2] {
    [rng.random_range(-0.6..-0.4), 0.0]
}

fn write_obs(state: [f64; 2], obs: &mut [f32]) {
    obs[0] = state[0] as f32;
    obs[1] = state[1] as f32;
}

/// Drive an under-powered car up the right hill: push left (0), none (1) or right (2); −1 per step.
#[derive(Debug)]
pub struct MountainCar {
    /// `[position, velocity]`.
    state: [f64; 2],
    rng: ResetRng,
    spaces: Spaces,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self {
            state: [0.0; 2],
            rng: ResetRng::default(),
            spaces: Spaces { observation: observation_space(), action: Space::Discrete { n: 3 } },
        }
    }
}

impl Env for MountainCar {
    fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.state = initial_state(self.rng.get(seed));
        write_obs(self.state, obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        const FORCE: f64 = 0.001;
        let [mut position, mut velocity] = self.state;
        velocity += (f64::from(action[0]) - 1.0) * FORCE + (3.0 * position).cos() * (-GRAVITY);
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position = (position + velocity).clamp(MIN_POSITION, MAX_POSITION);
        // The left wall is inelastic.
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        self.state = [position, velocity];
        write_obs(self.state, obs);
        Step { reward: -1.0, terminated: position >= 0.5 && velocity >= 0.0, truncated: false }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_state(state, 2)?;
        self.state.copy_from_slice(state);
        write_obs(self.state, obs);
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.state);
    }
}

/// The same car with a force in [−1, 1]; goal at 0.45.
#[derive(Debug)]
pub struct MountainCarContinuous {
    /// `[position, velocity]`.
    state: [f64; 2],
    /// Whether `state` holds float32 values (after a step) or float64 ones (after a reset).
    state_is_f32: bool,
    reward: ContinuousCarReward,
    rng: ResetRng,
    spaces: Spaces,
}

impl MountainCarContinuous {
    /// A continuous car paying `reward` per step.
    pub fn new(reward: ContinuousCarReward) -> Self {
        Self {
            state: [0.0; 2],
            state_is_f32: false,
            reward,
            rng: ResetRng::default(),
            spaces: Spaces { observation: observation_space(), action: Space::uniform_box(1, -1.0, 1.0) },
        }
    }
}

impl Env for MountainCarContinuous {
    fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.state = initial_state(self.rng.get(seed));
        self.state_is_f32 = false;
        write_obs(self.state, obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        const POWER: f32 = 0.0015;
        const GOAL_POSITION: f64 = 0.45;
        let a = action[0];
        let [p, v] = self.state;
        // `math.cos(3 * position)`: the product is float32 when the state is.
        let three_p = if self.state_is_f32 { f64::from(3.0f32 * p as f32) } else { 3.0 * p };
        let gravity_term = GRAVITY * three_p.cos();
        // `min(max(a, -1.0), 1.0)` keeps the float32 action inside the range (float32 product),
        // and yields a Python float outside it (float64 product).
        let dv = if (-1.0..=1.0).contains(&a) {
            f64::from(a * POWER - gravity_term as f32)
        } else {
            f64::from(a.clamp(-1.0, 1.0)) * f64::from(POWER) - gravity_term
        };
        let (position, velocity) = if self.state_is_f32 {
            let v = (v as f32 + dv as f32).clamp(-MAX_SPEED as f32, MAX_SPEED as f32);
            let p = (p as f32 + v).clamp(MIN_POSITION as f32, MAX_POSITION as f32);
            let v = if p == MIN_POSITION as f32 && v < 0.0 { 0.0 } else { v };
            (f64::from(p), f64::from(v))
        } else {
            let v = (v + dv).clamp(-MAX_SPEED, MAX_SPEED);
            let p = (p + v).clamp(MIN_POSITION, MAX_POSITION);
            let v = if p == MIN_POSITION && v < 0.0 { 0.0 } else { v };
            (p, v)
        };
        let terminated =
            if self.state_is_f32 { position as f32 >= GOAL_POSITION as f32 } else { position >= GOAL_POSITION }
                && velocity >= 0.0;
        self.state = [f64::from(position as f32), f64::from(velocity as f32)];
        self.state_is_f32 = true;
        write_obs(self.state, obs);
        let reward = match self.reward {
            ContinuousCarReward::Gymnasium => (if terminated { 100.0 } else { 0.0 }) - f64::from(a).powi(2) * 0.1,
            ContinuousCarReward::MinusOnePerStep => -1.0,
        };
        Step { reward, terminated, truncated: false }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_state(state, 2)?;
        self.state.copy_from_slice(state);
        self.state_is_f32 = false;
        write_obs(self.state, obs);
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.state);
    }
}
