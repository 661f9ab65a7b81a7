//! `Pendulum-v1`, as in Gymnasium 1.x `pendulum.py`: float64 state, the cost taken from the pre-step
//! state, and the torque (a float32 action) entering the arithmetic in float32 where numpy keeps it so.

use rand::Rng;
use std::f64::consts::PI;

use super::{ResetRng, check_state};
use crate::{Env, EnvError, Space, Spaces, Step};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;

/// Swing a pendulum up and keep it upright with a torque in [−2, 2]; never terminates.
#[derive(Debug)]
pub struct Pendulum {
    /// `[theta, theta_dot]`, theta = 0 upright.
    state: [f64; 2],
    rng: ResetRng,
    spaces: Spaces,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self {
            state: [0.0; 2],
            rng: ResetRng::default(),
            spaces: Spaces {
                observation: Space::Box {
                    low: vec![-1.0, -1.0, -MAX_SPEED as f32],
                    high: vec![1.0, 1.0, MAX_SPEED as f32],
                },
                action: Space::uniform_box(1, -MAX_TORQUE, MAX_TORQUE),
            },
        }
    }
}

/// Gymnasium's `angle_normalize`: `((x + π) mod 2π) − π` with Python's floored modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    fn write_obs(&self, obs: &mut [f32]) {
        let [theta, theta_dot] = self.state;
        obs[0] = theta.cos() as f32;
        obs[1] = theta.sin() as f32;
        obs[2] = theta_dot as f32;
    }
}

impl Env for Pendulum {
    fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = self.rng.get(seed);
        self.state = [rng.random_range(-PI..PI), rng.random_range(-1.0..1.0)];
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        let [theta, theta_dot] = self.state;
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        // numpy: `0.001 * u**2` and `3.0 * u` stay float32 (u is a float32 scalar), then promote.
        let cost = angle_normalize(theta).powi(2) + 0.1 * theta_dot * theta_dot + f64::from(0.001f32 * (u * u));
        let new_theta_dot =
            (theta_dot + (3.0 * G / 2.0 * theta.sin() + f64::from(3.0f32 * u)) * DT).clamp(-MAX_SPEED, MAX_SPEED);
        self.state = [theta + new_theta_dot * DT, new_theta_dot];
        self.write_obs(obs);
        Step { reward: -cost, terminated: false, truncated: false }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_state(state, 2)?;
        self.state.copy_from_slice(state);
        self.write_obs(obs);
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.state);
    }
}
