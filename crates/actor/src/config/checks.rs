//! The range checks a learner's or a strategy's settings share, each with the message it refuses with,
//! so that one rule reads the same wherever it applies.

use std::fmt::Display;

/// `value` of setting `name` positive and finite.
pub fn positive<T: Into<f64> + Display + Copy>(name: &str, value: T) -> Result<(), String> {
    let x: f64 = value.into();
    if x > 0.0 && x.is_finite() { Ok(()) } else { Err(format!("{name} {value} must be positive and finite")) }
}

/// `value` of setting `name` finite and at least 0.
pub fn non_negative<T: Into<f64> + Display + Copy>(name: &str, value: T) -> Result<(), String> {
    let x: f64 = value.into();
    if x >= 0.0 && x.is_finite() { Ok(()) } else { Err(format!("{name} {value} must be finite and at least 0")) }
}

/// `value` of setting `name` a rate in (0, 1], as a Polyak rate τ is.
pub fn unit_rate<T: Into<f64> + Display + Copy>(name: &str, value: T) -> Result<(), String> {
    let x: f64 = value.into();
    if x > 0.0 && x <= 1.0 { Ok(()) } else { Err(format!("{name} {value} is outside (0, 1]")) }
}

/// `value` of setting `name` finite.
pub fn finite<T: Into<f64> + Display + Copy>(name: &str, value: T) -> Result<(), String> {
    if value.into().is_finite() { Ok(()) } else { Err(format!("{name} {value} must be finite")) }
}

/// `value` of setting `name` a probability in [0, 1], as ε is.
pub fn probability<T: Into<f64> + Display + Copy>(name: &str, value: T) -> Result<(), String> {
    let x: f64 = value.into();
    if (0.0..=1.0).contains(&x) { Ok(()) } else { Err(format!("{name} {value} is outside [0, 1]")) }
}

/// Checks every learning rate of an `[agent]` or `[strategy]` table, a key named `lr` or ending in
/// `_lr` (the registered learners' and strategies' convention): positive and finite. A negative one
/// trained away from the target and a zero one not at all, both without a word.
pub fn check_learning_rates(table: &toml::Table) -> Result<(), String> {
    for (key, value) in table.iter().filter(|(key, _)| *key == "lr" || key.ends_with("_lr")) {
        if let Some(rate) = value.as_float().or_else(|| value.as_integer().map(|i| i as f64)) {
            positive(key, rate)?;
        }
    }
    Ok(())
}

/// The widest hidden layer a config may ask for. Two layers this wide hold 268 M weights between them
/// (1 GiB of f32, before Adam's moments and a target copy), where the field's networks are 64 to 400
/// wide: a wider one is a typo, refused before the learner or a worker allocates it.
pub const MAX_HIDDEN_WIDTH: i64 = 16_384;

/// The most weights a network's hidden layers may hold between them (2²⁸: 1 GiB of f32).
pub const MAX_HIDDEN_WEIGHTS: i64 = 1 << 28;

/// Checks hidden widths as a config gives them: each from 1 to [`MAX_HIDDEN_WIDTH`], and the weights
/// between consecutive ones at most [`MAX_HIDDEN_WEIGHTS`] together. A zero width divided the
/// initialisation's bound by zero and panicked; a huge one aborted on allocation.
pub fn check_hidden_widths(hidden: &[i64]) -> Result<(), String> {
    if let Some(width) = hidden.iter().find(|w| !(1..=MAX_HIDDEN_WIDTH).contains(*w)) {
        return Err(format!("hidden width {width} is outside 1 ..= {MAX_HIDDEN_WIDTH}"));
    }
    let weights: i64 = hidden.windows(2).map(|pair| pair[0] * pair[1]).sum();
    if weights > MAX_HIDDEN_WEIGHTS {
        return Err(format!(
            "hidden widths {hidden:?} hold {weights} weights between them; at most {MAX_HIDDEN_WEIGHTS}"
        ));
    }
    Ok(())
}
