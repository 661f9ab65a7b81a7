//! `CartPole-v1` (Barto, Sutton & Anderson 1983), as in Gymnasium 1.x `cartpole.py`: float64 state,
//! semi-implicit-free Euler integration, float32 observation.

use rand::Rng;

use super::{ResetRng, check_state};
use crate::{Env, EnvError, Space, Spaces, Step};

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
const HALF_LENGTH: f64 = 0.5;
const POLEMASS_LENGTH: f64 = MASS_POLE * HALF_LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

/// Balance a pole on a cart by pushing left (0) or right (1); +1 per step, including the terminal one.
#[derive(Debug)]
pub struct CartPole {
    /// `[x, x_dot, theta, theta_dot]`.
    state: [f64; 4],
    rng: ResetRng,
    spaces: Spaces,
}

impl Default for CartPole {
    fn default() -> Self {
        let high = [X_THRESHOLD * 2.0, f64::MAX, THETA_THRESHOLD * 2.0, f64::MAX].map(|h| h as f32);
        Self {
            state: [0.0; 4],
            rng: ResetRng::default(),
            spaces: Spaces {
                observation: Space::Box { low: high.map(|h| -h).to_vec(), high: high.to_vec() },
                action: Space::Discrete { n: 2 },
            },
        }
    }
}

impl CartPole {
    fn write_obs(&self, obs: &mut [f32]) {
        for (o, s) in obs.iter_mut().zip(self.state) {
            *o = s as f32;
        }
    }
}

impl Env for CartPole {
    fn spaces(&self) -> &Spaces {
        &self.spaces
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = self.rng.get(seed);
        self.state = std::array::from_fn(|_| rng.random_range(-0.05..0.05));
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        let [mut x, mut x_dot, mut theta, mut theta_dot] = self.state;
        let force = if action[0] == 1.0 { FORCE_MAG } else { -FORCE_MAG };
        let (sin_theta, cos_theta) = theta.sin_cos();
        let temp = (force + POLEMASS_LENGTH * theta_dot * theta_dot * sin_theta) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sin_theta - cos_theta * temp)
            / (HALF_LENGTH * (4.0 / 3.0 - MASS_POLE * cos_theta * cos_theta / TOTAL_MASS));
        let x_acc = temp - POLEMASS_LENGTH * theta_acc * cos_theta / TOTAL_MASS;
        // Gymnasium's default "euler" integrator: positions move with the old velocities.
        x += TAU * x_dot;
        x_dot += TAU * x_acc;
        theta += TAU * theta_dot;
        theta_dot += TAU * theta_acc;
        self.state = [x, x_dot, theta, theta_dot];
        self.write_obs(obs);
        let terminated =
            !(-X_THRESHOLD..=X_THRESHOLD).contains(&x) || !(-THETA_THRESHOLD..=THETA_THRESHOLD).contains(&theta);
        Step { reward: 1.0, terminated, truncated: false }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_state(state, 4)?;
        self.state.copy_from_slice(state);
        self.write_obs(obs);
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.state);
    }
}
