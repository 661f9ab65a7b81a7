//! Observation and action spaces, as in Gymnasium.

use crate::EnvError;

/// The set of valid observations or actions.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// Integers `0..n`; an action of this space travels as one `f32` holding the integer.
    Discrete {
        /// Number of actions.
        n: u32,
    },
    /// A box `low ≤ x ≤ high`, element-wise (bounds may be infinite).
    Box {
        /// Lower bounds, one per dimension.
        low: Vec<f32>,
        /// Upper bounds, one per dimension.
        high: Vec<f32>,
    },
}

impl Space {
    /// A box with the same bounds on every one of `dim` dimensions.
    pub fn uniform_box(dim: usize, low: f32, high: f32) -> Self {
        Space::Box { low: vec![low; dim], high: vec![high; dim] }
    }

    /// Number of `f32` values one element takes (1 for `Discrete`).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { low, .. } => low.len(),
        }
    }

    /// Checks that `x` is an element of the space; the error says which value is wrong and why.
    pub fn check(&self, x: &[f32]) -> Result<(), EnvError> {
        if x.len() != self.flat_dim() {
            return Err(EnvError::BadAction(format!("expected {} value(s), got {}", self.flat_dim(), x.len())));
        }
        match self {
            Space::Discrete { n } => {
                let a = x[0];
                if a.fract() != 0.0 || a < 0.0 || a >= *n as f32 {
                    return Err(EnvError::BadAction(format!("discrete action {a} is not an integer in 0..{n}")));
                }
            }
            Space::Box { low, high } => {
                for (i, ((&v, &lo), &hi)) in x.iter().zip(low).zip(high).enumerate() {
                    if !(lo..=hi).contains(&v) {
                        return Err(EnvError::BadAction(format!("value {v} at index {i} is outside [{lo}, {hi}]")));
                    }
                }
            }
        }
        Ok(())
    }

    /// Short text form, as in `env list`: `Discrete(2)` or `Box(1, [-2, 2])`.
    pub fn describe(&self) -> String {
        match self {
            Space::Discrete { n } => format!("Discrete({n})"),
            Space::Box { low, high } => {
                let (lo, hi) = (low[0], high[0]);
                if low.iter().all(|&l| l == lo) && high.iter().all(|&h| h == hi) {
                    format!("Box({}, [{lo}, {hi}])", low.len())
                } else {
                    format!("Box({}, low={low:?}, high={high:?})", low.len())
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_accepts_only_integers_in_range() {
        let s = Space::Discrete { n: 3 };
        assert!(s.check(&[0.0]).is_ok());
        assert!(s.check(&[2.0]).is_ok());
        assert!(s.check(&[3.0]).is_err());
        assert!(s.check(&[-1.0]).is_err());
        assert!(s.check(&[0.5]).is_err());
        assert!(s.check(&[f32::NAN]).is_err());
        assert!(s.check(&[0.0, 1.0]).is_err());
    }

    #[test]
    fn box_checks_bounds_and_nan() {
        let s = Space::uniform_box(2, -1.0, 1.0);
        assert!(s.check(&[1.0, -1.0]).is_ok());
        assert!(s.check(&[1.01, 0.0]).is_err());
        assert!(s.check(&[f32::NAN, 0.0]).is_err());
        assert!(s.check(&[0.0]).is_err());
        assert_eq!(s.describe(), "Box(2, [-1, 1])");
    }
}
