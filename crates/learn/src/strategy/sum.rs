//! `sum`: the paper's "shaped" agent, F = λ·Σᵢ wᵢΔΦᵢ.

use serde::{Deserialize, Serialize};

use super::{BuildContext, ShapingBatch, Strategy, StrategySpec, weighted_shaping};
use crate::update_terms::UpdateMetrics;

/// Fixed weights and the scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Weights wᵢ (default: 1 for every signal).
    pub weights: Option<Vec<f32>>,
    /// Shaping scale factor λ.
    pub scale: f32,
}

impl Default for Config {
    fn default() -> Self {
        Self { weights: None, scale: 1.0 }
    }
}

impl StrategySpec for Config {
    fn check(&self, num_signals: usize) -> Result<(), String> {
        match &self.weights {
            Some(w) if w.len() != num_signals => Err(format!("{} weights for {num_signals} signals", w.len())),
            _ => Ok(()),
        }
    }

    fn unset_settings(&self) -> &'static [(&'static str, &'static str)] {
        &[("weights = [1.0, 1.0]", "1 each")]
    }

    fn build(&self, context: &mut BuildContext<'_>) -> Box<dyn Strategy> {
        let weights = self.weights.clone().unwrap_or_else(|| vec![1.0; context.num_signals]);
        Box::new(FixedSum { weights, scale: self.scale })
    }
}

struct FixedSum {
    weights: Vec<f32>,
    scale: f32,
}

impl Strategy for FixedSum {
    fn shape(&mut self, batch: &ShapingBatch<'_>, shaping: &mut Vec<f32>, _metrics: &mut UpdateMetrics) {
        weighted_shaping(batch, &self.weights, self.scale, shaping);
    }
}

#[cfg(test)]
mod tests {
    use crate::agent::tests::cartpole_agent_with_batch;

    #[test]
    fn f_is_the_weighted_sum_of_the_scaled_differences() {
        // ΔΦ = [1, 3], w = [1, 2], λ = 0.5: F = 0.5·1 + 2·0.5·3 = 3.5 in each of the 32 rows.
        let (mut agent, batch) = cartpole_agent_with_batch("kind = \"sum\"\nweights = [1.0, 2.0]\nscale = 0.5", 2, &[1.0, 3.0]);
        assert_eq!(agent.update(&batch, false).1, 32.0 * 3.5);
        assert!(agent.take_selection_counts().is_empty(), "a fixed sum chooses nothing");
        let (mut base, batch) = cartpole_agent_with_batch("kind = \"none\"", 2, &[1.0, 3.0]);
        assert_eq!(base.update(&batch, false).1, 0.0);
    }
}
