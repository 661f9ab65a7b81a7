//! `exp3`: online selection among the candidate signals, state-independent, after ORSO (Zhang et al.
//! 2024, "ORSO: Accelerating Reward Design via Online Reward Selection and Policy Optimization", arXiv
//! 2410.13837), with Exp3 (Auer et al. 2002) as the selection rule. One arm is in force for a block of
//! episodes, F = λΔΦ of its signal on every transition trained meanwhile (F = 0 for the no-shaping arm);
//! when the block ends, its mean environment return, scaled to [0, 1] by the lowest and highest returns
//! seen so far, is the arm's reward, and Exp3 draws the next arm.
//!
//! Departures, declared (docs/decisions.md): ORSO keeps one policy per candidate and chooses which to
//! train; here one learner trains under whichever arm is in force, so a block's returns are those of a
//! policy shaped by earlier arms too (a delayed, shared credit), and the rule is Exp3 rather than
//! ORSO's D³RB. The no-shaping arm is included by default, so that the choice can fall back on the
//! environment's reward when every signal misleads. Every arm is potential-based, and F changes only
//! between updates, so each block's shaping keeps the policy invariance of Ng et al. (1999); Devlin &
//! Kudenko (2012) extend it to a potential that changes over time.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::Tensor;

use rewardmux_actor::config::finite;

use super::{BuildContext, ShapingBatch, Strategy, StrategySpec};
use crate::LearnError;
use crate::update_terms::UpdateMetrics;

/// The arms, the block and Exp3's exploration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Shaping scale factor λ.
    pub scale: f32,
    /// Whether no shaping (F = 0) is an arm beside the signals.
    pub include_none: bool,
    /// Finished episodes each drawn arm stays in force for.
    pub block_episodes: u32,
    /// Exp3's γ ∈ (0, 1]: the share of each draw that is uniform over the arms.
    pub exploration: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self { scale: 1.0, include_none: true, block_episodes: 1, exploration: 0.1 }
    }
}

const STATE: &str = "exp3/state";
const POSITION: &str = "exp3/word_pos";

impl StrategySpec for Config {
    fn check(&self, _num_signals: usize) -> Result<(), String> {
        if !(self.exploration > 0.0 && self.exploration <= 1.0) {
            return Err(format!("exploration {} must lie in (0, 1]", self.exploration));
        }
        if self.block_episodes == 0 {
            return Err("block_episodes must be at least 1".into());
        }
        finite("scale", self.scale)?;
        Ok(())
    }

    fn build(&self, context: &mut BuildContext<'_>) -> Box<dyn Strategy> {
        let arms = context.num_signals + usize::from(self.include_none);
        let mut bandit = Exp3::new(arms, self.exploration, ChaCha8Rng::from_rng(context.rng));
        bandit.draw();
        Box::new(OnlineSelection { config: self.clone(), bandit, dphi: Vec::new() })
    }
}

/// Exp3 over `log_weights.len()` arms, with the block in progress.
#[derive(Clone)]
pub(crate) struct Exp3 {
    exploration: f64,
    log_weights: Vec<f64>,
    arm: usize,
    /// The probability the arm in force was drawn with.
    probability: f64,
    block_sum: f64,
    block_count: u32,
    /// The lowest and highest returns seen.
    range: Option<(f64, f64)>,
    rng: ChaCha8Rng,
}

impl Exp3 {
    fn new(arms: usize, exploration: f64, rng: ChaCha8Rng) -> Self {
        let (log_weights, probability) = (vec![0.0; arms], 1.0 / arms as f64);
        Self { exploration, log_weights, arm: 0, probability, block_sum: 0.0, block_count: 0, range: None, rng }
    }

    /// pₖ = (1 − γ)·wₖ/Σw + γ/K.
    fn probabilities(&self) -> Vec<f64> {
        let arms = self.log_weights.len() as f64;
        let top = self.log_weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let weights: Vec<f64> = self.log_weights.iter().map(|&l| (l - top).exp()).collect();
        let total: f64 = weights.iter().sum();
        weights.iter().map(|w| (1.0 - self.exploration) * w / total + self.exploration / arms).collect()
    }

    fn draw(&mut self) {
        let probabilities = self.probabilities();
        let u: f64 = self.rng.random();
        let mut cumulative = 0.0;
        self.arm = probabilities.len() - 1;
        for (k, &p) in probabilities.iter().enumerate() {
            cumulative += p;
            if u < cumulative {
                self.arm = k;
                break;
            }
        }
        self.probability = probabilities[self.arm];
    }

    /// Counts one finished episode's return into the block; when the block is full, credits the arm
    /// with x̂ = x/pₖ (x the block's mean return scaled to [0, 1]) and draws the next.
    fn observe(&mut self, env_return: f64, block_episodes: u32) {
        let (low, high) = self.range.unwrap_or((env_return, env_return));
        self.range = Some((low.min(env_return), high.max(env_return)));
        self.block_sum += env_return;
        self.block_count += 1;
        if self.block_count < block_episodes {
            return;
        }
        let reward = self.scaled(self.block_sum / f64::from(self.block_count));
        let arms = self.log_weights.len() as f64;
        self.log_weights[self.arm] += self.exploration * reward / self.probability / arms;
        (self.block_sum, self.block_count) = (0.0, 0);
        self.draw();
    }

    /// A return scaled to [0, 1] by the range seen (½ while every return was the same).
    fn scaled(&self, value: f64) -> f64 {
        match self.range {
            Some((low, high)) if high > low => (value - low) / (high - low),
            _ => 0.5,
        }
    }

    fn to_tensor(&self) -> Tensor {
        let (low, high) = self.range.unwrap_or((f64::NAN, f64::NAN));
        let head = [self.arm as f64, self.probability, self.block_sum, f64::from(self.block_count), low, high];
        Tensor::from_slice(&head.into_iter().chain(self.log_weights.iter().copied()).collect::<Vec<_>>())
    }

    fn load(&mut self, tensor: &Tensor) -> Result<(), LearnError> {
        let values = Vec::<f64>::try_from(tensor)?;
        let arms = self.log_weights.len();
        if values.len() != arms + 6 || values[0] < 0.0 || values[0] as usize >= arms {
            return Err(LearnError::Checkpoint(format!("{STATE} does not hold the state of {arms} arms")));
        }
        (self.arm, self.probability, self.block_sum, self.block_count) =
            (values[0] as usize, values[1], values[2], values[3] as u32);
        self.range = (!values[4].is_nan()).then_some((values[4], values[5]));
        self.log_weights.copy_from_slice(&values[6..]);
        Ok(())
    }
}

struct OnlineSelection {
    config: Config,
    bandit: Exp3,
    dphi: Vec<f32>,
}

impl Strategy for OnlineSelection {
    fn shape(&mut self, batch: &ShapingBatch<'_>, shaping: &mut Vec<f32>, _metrics: &mut UpdateMetrics) {
        let (n, arm) = (batch.num_signals(), self.bandit.arm);
        shaping.clear();
        if arm == n {
            shaping.resize(batch.rows(), 0.0);
            return;
        }
        batch.scaled_differences(self.config.scale, &mut self.dphi);
        shaping.extend(self.dphi.chunks_exact(n).map(|row| row[arm]));
    }

    fn observe_returns(&mut self, returns: &[f64]) {
        for &r in returns {
            self.bandit.observe(r, self.config.block_episodes);
        }
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        vec![(STATE.into(), self.bandit.to_tensor()), crate::rng_position::save(POSITION, &self.bandit.rng)]
    }

    fn load_state(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        let state = tensors.get(STATE).ok_or_else(|| LearnError::Checkpoint(format!("checkpoint lacks {STATE}")))?;
        self.bandit.load(state)?;
        crate::rng_position::restore(tensors, POSITION, &mut self.bandit.rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::tests::cartpole_agent_with_batch;

    #[test]
    fn the_arm_that_returns_more_is_drawn_more() {
        // Three arms; arm 1's episodes return 100, the others 0. Exp3's weights concentrate on arm 1.
        let mut bandit = Exp3::new(3, 0.1, ChaCha8Rng::seed_from_u64(0));
        bandit.draw();
        let mut late = [0u32; 3];
        for round in 0..600 {
            if round >= 400 {
                late[bandit.arm] += 1;
            }
            bandit.observe(if bandit.arm == 1 { 100.0 } else { 0.0 }, 1);
        }
        let p = bandit.probabilities();
        assert!(p[1] > 0.9 && (p.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{p:?}");
        assert!(late[1] > 170, "arm 1 drawn {} of the last 200 rounds", late[1]);
        assert!(p[0] >= 0.1 / 3.0 - 1e-12, "every arm keeps its uniform share γ/K");
    }

    #[test]
    fn f_is_the_arm_in_force_and_a_restored_bandit_draws_what_the_original_would_have() {
        let config = "kind = \"exp3\"\nscale = 0.5";
        let (mut original, batch) = cartpole_agent_with_batch(config, 2, &[1.0, 3.0]);
        let (mut restored, _) = cartpole_agent_with_batch(config, 2, &[1.0, 3.0]);
        original.observe_returns(&[10.0, 30.0, 20.0]);
        restored.load_named(&original.named_tensors().into_iter().collect()).unwrap();
        for episode in 0..20 {
            let (a, b) = (original.update(&batch, false).1, restored.update(&batch, false).1);
            assert_eq!(a, b);
            assert!([0.0, 16.0, 48.0].contains(&a), "ΣF over 32 rows is one arm's: {a}");
            let r = f64::from(episode % 7);
            original.observe_returns(&[r]);
            restored.observe_returns(&[r]);
        }
    }
}
