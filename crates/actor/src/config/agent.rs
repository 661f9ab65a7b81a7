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
        Ok(spec.clone().try_into()?)
    }
}
