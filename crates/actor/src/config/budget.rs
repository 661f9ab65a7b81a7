//! What stops a run, and how a config spells it.

use serde::{Deserialize, Serialize};

/// What stops a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Budget {
    /// This many finished episodes.
    Episodes(u64),
    /// This many environment steps.
    Steps(u64),
}

/// How a budget is spelt: serde's own enum reading said "wanted string or table" to `budget = 300` (a
/// string is not valid either) and "wanted exactly 1 element, more than 1 element" to two budgets.
const BUDGET_SPELLING: &str = "a table with one entry: `{ episodes = N }` or `{ steps = N }`";

impl<'de> Deserialize<'de> for Budget {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Spelling;
        impl<'de> serde::de::Visitor<'de> for Spelling {
            type Value = Budget;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(BUDGET_SPELLING)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Budget, A::Error> {
                use serde::de::Error;
                let Some((key, n)) = map.next_entry::<String, u64>()? else {
                    return Err(A::Error::custom(format!("the budget is empty: write {BUDGET_SPELLING}")));
                };
                if map.next_key::<String>()?.is_some() {
                    return Err(A::Error::custom(format!("one budget, not two: write {BUDGET_SPELLING}")));
                }
                match key.as_str() {
                    "episodes" => Ok(Budget::Episodes(n)),
                    "steps" => Ok(Budget::Steps(n)),
                    other => Err(A::Error::custom(format!("no budget of `{other}`: write {BUDGET_SPELLING}"))),
                }
            }
        }
        deserializer.deserialize_any(Spelling)
    }
}

impl Budget {
    /// Its size, in its own unit (episodes or environment steps).
    pub fn total(self) -> u64 {
        match self {
            Budget::Episodes(n) | Budget::Steps(n) => n,
        }
    }

    /// How much of it `episodes` finished episodes and `env_steps` steps have used, in its unit.
    pub fn used(self, episodes: u64, env_steps: u64) -> u64 {
        match self {
            Budget::Episodes(_) => episodes,
            Budget::Steps(_) => env_steps,
        }
    }

    /// Whether that is all of it.
    pub fn spent(self, episodes: u64, env_steps: u64) -> bool {
        self.used(episodes, env_steps) >= self.total()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    struct Train {
        #[allow(dead_code)]
        budget: Budget,
    }

    fn refusal(budget: &str) -> String {
        toml::from_str::<Train>(&format!("budget = {budget}")).unwrap_err().to_string()
    }

    #[test]
    fn a_budget_is_one_entry_and_a_wrong_one_is_told_how_to_write_it() {
        let read = |text: &str| toml::from_str::<Train>(text).unwrap().budget;
        assert_eq!(read("budget = { episodes = 300 }"), Budget::Episodes(300));
        assert_eq!(read("[budget]\nsteps = 7"), Budget::Steps(7));
        for (budget, says) in [
            ("300", "expected a table with one entry: `{ episodes = N }` or `{ steps = N }`"),
            ("\"300\"", "expected a table with one entry"),
            ("{ episodes = 3, steps = 5 }", "one budget, not two"),
            ("{ runs = 3 }", "no budget of `runs`"),
            ("{}", "the budget is empty"),
        ] {
            assert!(refusal(budget).contains(says), "{budget}: {}", refusal(budget));
        }
    }
}
