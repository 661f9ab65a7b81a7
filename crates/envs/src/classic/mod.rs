//! Gymnasium's classic-control environments in pure Rust, step for step the same arithmetic
//! (including where Gymnasium computes in `float32`).

mod cartpole;
mod mountain_car;
mod pendulum;

pub use cartpole::CartPole;
pub use mountain_car::{ContinuousCarReward, MountainCar, MountainCarContinuous};
pub use pendulum::Pendulum;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::EnvError;

/// The generator behind `reset`: re-seeded by `Some(seed)`, else continues (first use: OS entropy).
#[derive(Debug, Default)]
pub(crate) struct ResetRng(Option<ChaCha8Rng>);

impl ResetRng {
    pub(crate) fn get(&mut self, seed: Option<u64>) -> &mut ChaCha8Rng {
        if let Some(seed) = seed {
            self.0 = Some(ChaCha8Rng::seed_from_u64(seed));
        }
        self.0.get_or_insert_with(ChaCha8Rng::from_os_rng)
    }
}

/// Checks a state's length and finiteness before an environment adopts it.
pub(crate) fn check_state(state: &[f64], expected: usize) -> Result<(), EnvError> {
    if state.len() != expected {
        return Err(EnvError::BadState(format!("expected {expected} value(s), got {}", state.len())));
    }
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(EnvError::BadState(format!("value at index {i} is not finite")));
    }
    Ok(())
}
