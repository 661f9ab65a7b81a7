//! The `[strategy]` table, kept as written: only the learner reads it (`rewardmux_learn::strategy`
//! parses it into its registered strategies), so acting never depends on which strategies exist and a
//! worker acts for a strategy it has never heard of.

use serde::{Deserialize, Serialize};

/// The `[strategy]` table of a run config; `kind` names the strategy (default `select`, the paper's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct StrategyTable(pub toml::Table);

impl Default for StrategyTable {
    fn default() -> Self {
        Self([("kind".to_string(), toml::Value::from("select"))].into_iter().collect())
    }
}

impl StrategyTable {
    /// The strategy's name (empty when the table has no `kind`).
    pub fn kind(&self) -> &str {
        self.0.get("kind").and_then(toml::Value::as_str).unwrap_or_default()
    }
}
