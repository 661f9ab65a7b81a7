//! The `[agent]` table, kept as written: only the learner reads it (`rewardmux_learn::agent` parses it
//! into its registered value learners), so acting never depends on which learners exist. A worker
//! acts from the [`ActingSpec`] the learner adds to the table it sends (`[agent.acting]`), never from
//! the learner's own settings.

use serde::{Deserialize, Serialize};

use super::ConfigError;
use crate::policy::ActingSpec;

/// The key of the acting spec in the `[agent]` table a learner sends to its workers.
const ACTING: &str = "acting";

/// The `[agent]` table of a run config; `kind` names the value learner (`dqn`, `ddpg`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct AgentTable(pub toml::Table);

impl AgentTable {
    /// The table of a learner of `kind` with its default settings.
    pub fn of_kind(kind: &str) -> Self {
        Self([("kind".to_string(), toml::Value::from(kind))].into_iter().collect())
    }

    /// The learner's name (empty when the table has no `kind`).
    pub fn kind(&self) -> &str {
        self.0.get("kind").and_then(toml::Value::as_str).unwrap_or_default()
    }

    /// What a learner sends its workers in place of this table: the kind and how to act.
    pub fn for_workers(&self, acting: &ActingSpec) -> Self {
        let spec = toml::Table::try_from(acting).expect("an acting spec is a table of plain values");
        let mut table = Self::of_kind(self.kind());
        table.0.insert(ACTING.into(), toml::Value::Table(spec));
        table
    }

    /// How to act, from a table a learner sent ([`AgentTable::for_workers`]).
    pub fn acting(&self) -> Result<ActingSpec, ConfigError> {
        let Some(spec) = self.0.get(ACTING) else {
            return Err(ConfigError::Invalid(format!(
                "the learner's [agent] ({}) has no acting spec: it is older than this worker",
                self.kind()
            )));
        };
        let spec: ActingSpec = spec.clone().try_into()?;
        // A worker takes its widths from the learner: checked as a config's are.
        let widths: Vec<i64> = spec.hidden.iter().map(|&w| i64::try_from(w).unwrap_or(i64::MAX)).collect();
        check_hidden_widths(&widths).map_err(|e| ConfigError::Invalid(format!("the learner's acting spec: {e}")))?;
        Ok(spec)
    }
}

/// Checks every learning rate of an `[agent]` or `[strategy]` table, a key named `lr` or ending in
/// `_lr` (the registered learners' and strategies' convention): positive and finite. A negative one
/// trained away from the target and a zero one not at all, both without a word.
pub fn check_learning_rates(table: &toml::Table) -> Result<(), String> {
    for (key, value) in table.iter().filter(|(key, _)| *key == "lr" || key.ends_with("_lr")) {
        let rate = value.as_float().or_else(|| value.as_integer().map(|i| i as f64));
        if let Some(rate) = rate.filter(|rate| !(*rate > 0.0 && rate.is_finite())) {
            return Err(format!("{key} {rate} must be positive and finite"));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::ExplorationSpec;

    #[test]
    fn a_learners_acting_spec_with_a_zero_or_a_huge_width_is_refused_naming_it() {
        let table = AgentTable::of_kind("ddpg");
        let exploration = ExplorationSpec::Gaussian { sigma: 0.1 };
        let acting = |hidden: Vec<usize>| table.for_workers(&ActingSpec { hidden, exploration }).acting();
        assert_eq!(acting(vec![256, 256]).unwrap().hidden, [256, 256]);
        for (hidden, expected) in [
            (vec![0], "hidden width 0 is outside 1 ..= 16384"),
            (vec![64, 1 << 40], "hidden width 1099511627776 is outside"),
            (vec![16_384; 3], "hold 536870912 weights between them; at most 268435456"),
        ] {
            let error = acting(hidden.clone()).unwrap_err().to_string();
            assert!(error.contains("the learner's acting spec: ") && error.contains(expected), "{hidden:?}: {error}");
        }
    }
}
