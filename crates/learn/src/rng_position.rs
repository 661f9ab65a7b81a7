//! A generator's place in its stream as a checkpoint tensor: the generators a learner or strategy
//! draws from during updates are seeded from the run's seed at build, so a resumed run rebuilds them
//! and moves them to where they were.

use std::collections::BTreeMap;

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::LearnError;

/// `rng`'s word position under `name` (two halves of the `u128`).
pub(crate) fn save(name: &str, rng: &ChaCha8Rng) -> (String, Tensor) {
    let position = rng.get_word_pos();
    let halves = [(position >> 64) as i64, position as u64 as i64];
    (name.into(), Tensor::from_slice(&halves))
}

/// Moves `rng` to the position [`save`] wrote under `name`.
pub(crate) fn restore(tensors: &BTreeMap<String, Tensor>, name: &str, rng: &mut ChaCha8Rng) -> Result<(), LearnError> {
    let lacks = || LearnError::Checkpoint(format!("checkpoint lacks {name}"));
    let halves = Vec::<i64>::try_from(tensors.get(name).ok_or_else(lacks)?)?;
    let [high, low] = halves[..] else { return Err(LearnError::Checkpoint(format!("{name} is not two numbers"))) };
    rng.set_word_pos((u128::from(high as u64) << 64) | u128::from(low as u64));
    Ok(())
}
