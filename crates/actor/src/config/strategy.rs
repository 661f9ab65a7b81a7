//! How the shaping signals become one shaping reward: the strategies and their settings.

use serde::{Deserialize, Serialize};

/// How the n shaping signals become one shaping reward F.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StrategyConfig {
    /// The paper's "base" agent: no shaping.
    None,
    /// The paper's "shaped" agent: F = scale · Σᵢ wᵢΔΦᵢ.
    Sum {
        /// Weights wᵢ (default: 1 for every signal).
        #[serde(default)]
        weights: Option<Vec<f32>>,
        /// Shaping scale factor.
        #[serde(default = "one")]
        scale: f32,
    },
    /// The paper's selection method (Section 4.2, Algorithm 1).
    Select(SelectConfig),
    /// A re-implementation of Fu et al. (2019)'s automatic weighting (see `strategy::asr_weights`).
    Asr(AsrConfig),
}

impl Default for StrategyConfig {
    fn default() -> Self {
        StrategyConfig::Select(SelectConfig::default())
    }
}

fn one() -> f32 {
    1.0
}

/// How the selector's output becomes F.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectShaping {
    /// Eq. 4: F = ΔΦ of the most probable signal.
    #[default]
    Argmax,
    /// Eq. 5: F = c_k · ΔΦ_k for the most probable signal k.
    Probability,
    /// The paper's future work: F = Σᵢ cᵢΔΦᵢ.
    Mixture,
}

/// The selector Σ(s, a).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectConfig {
    /// Adam learning rate of the selector (paper: CartPole 0.002, Pendulum 0.01, MountainCar and Reacher 0.003).
    pub lr: f32,
    /// Hidden widths of the selector (the paper gives none; 64).
    pub hidden: Vec<i64>,
    /// c in Eq. 6, keeping the division finite (the paper: "a small constant"; 0.001).
    pub c_eps: f32,
    /// How F is formed from the selector's output.
    pub shaping: SelectShaping,
    /// Shaping scale factor.
    pub scale: f32,
    /// Eq. 6's denominator.
    pub denominator: Denominator,
    /// What the selector sees.
    pub input: SelectorInput,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            lr: 0.002,
            hidden: vec![64],
            c_eps: 0.001,
            shaping: SelectShaping::Argmax,
            scale: 1.0,
            denominator: Denominator::Discounted,
            input: SelectorInput::StateAction,
        }
    }
}

/// Eq. 6's denominator |ΔΦᵢ| + c: which potential difference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Denominator {
    /// |λ(γφᵢ(s′) − φᵢ(s))| + c: the same discounted difference as the numerator, so a signal is
    /// judged by the shaping it would apply.
    #[default]
    Discounted,
    /// |λ(φᵢ(s′) − φᵢ(s))| + c, as the paper prints it.
    Printed,
}

/// The selector's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectorInput {
    /// Σ(s, a), as the paper writes it: the state with the encoded action.
    #[default]
    StateAction,
    /// Σ(s): the state alone (one choice per state, whatever the action).
    State,
}

/// Whether ASR picks one signal or keeps a normalised weighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AsrMode {
    /// One-hot on the best-aligned signal.
    Selection,
    /// Positive alignments, L2-normalised.
    #[default]
    Shrinking,
}

/// Fu et al. (2019) re-implementation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AsrConfig {
    /// Updates between two recomputations of the weights.
    pub interval: u64,
    /// Selection or shrinking.
    pub mode: AsrMode,
    /// Shaping scale factor.
    pub scale: f32,
}

impl Default for AsrConfig {
    fn default() -> Self {
        Self { interval: 100, mode: AsrMode::Shrinking, scale: 1.0 }
    }
}

impl StrategyConfig {
    /// Name as in configs and reports.
    pub fn name(&self) -> &'static str {
        match self {
            StrategyConfig::None => "none",
            StrategyConfig::Sum { .. } => "sum",
            StrategyConfig::Select(_) => "select",
            StrategyConfig::Asr(_) => "asr",
        }
    }
}
