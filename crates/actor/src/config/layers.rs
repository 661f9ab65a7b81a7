//! Settings layered over a run config's TOML, in one place and by one rule for every source: an
//! experiment's `overrides` tables merge ([`merge`]) and the command line's `--set KEY=VALUE` replaces
//! the value at its key ([`set`]); in both, a strategy or agent of another `kind` starts from its own
//! defaults.

use super::ConfigError;

/// Merges `over` into `base`: tables merge key by key, except one whose `kind` changes (a strategy or
/// agent of another kind), which is replaced whole, since its other keys belong to the old kind;
/// anything else replaces.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(inner)), toml::Value::Table(over))
                if over.get("kind").is_none_or(|kind| inner.get("kind") == Some(kind)) =>
            {
                merge(inner, over)
            }
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// Applies `--set KEY=VALUE` to `table`: the value at the dotted key is replaced whole (a budget of
/// steps over one of episodes is one budget, not both), making the tables the key passes through. A
/// `kind` that changes clears its table, as [`merge`] replaces one, since the other keys belong to the
/// old kind. The value is TOML; a bare word is taken as a string.
pub fn set(table: &mut toml::Table, text: &str) -> Result<(), ConfigError> {
    let Some((key, value)) = text.split_once('=') else {
        return Err(ConfigError::Invalid(format!("--set {text:?}: write KEY=VALUE, e.g. --set agent.lr=0.0005")));
    };
    let value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut parsed) => parsed.remove("v").expect("the key just written"),
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let path: Vec<&str> = key.trim().split('.').collect();
    if path.iter().any(|part| part.is_empty()) {
        return Err(ConfigError::Invalid(format!("--set {text:?}: {key:?} is not a dotted name like agent.lr")));
    }
    let (last, parents) = path.split_last().expect("split gives at least one part");
    let mut at = table;
    for part in parents {
        let entry = at.entry((*part).to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let toml::Value::Table(inner) = entry else {
            return Err(ConfigError::Invalid(format!("--set {key}: {part} is not a table")));
        };
        at = inner;
    }
    if *last == "kind" && at.get("kind") != Some(&value) {
        at.clear();
    }
    at.insert((*last).to_owned(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layered(base: &str, assignments: &[&str]) -> toml::Table {
        let mut table: toml::Table = toml::from_str(base).unwrap();
        for text in assignments {
            set(&mut table, text).unwrap();
        }
        table
    }

    #[test]
    fn a_dotted_assignment_sets_one_key_and_keeps_the_rest_of_its_table() {
        let table = layered("[agent]\nkind = \"dqn\"\nlr = 0.001\n", &["agent.gamma=0.9", "train.seed=3"]);
        assert_eq!(table.to_string(), "[agent]\nkind = \"dqn\"\nlr = 0.001\ngamma = 0.9\n\n[train]\nseed = 3\n");
    }

    #[test]
    fn another_kind_starts_from_its_own_defaults_and_the_same_kind_keeps_its_keys() {
        let base = "[strategy]\nkind = \"select\"\nlr = 0.01\n";
        assert_eq!(layered(base, &["strategy.kind=sum"]).to_string(), "[strategy]\nkind = \"sum\"\n");
        assert_eq!(layered(base, &["strategy.kind=select"]).to_string(), base);
        let over: toml::Table = toml::from_str("strategy = { kind = \"sum\", weights = [1.0, 0.0] }").unwrap();
        let mut table: toml::Table = toml::from_str(base).unwrap();
        merge(&mut table, &over);
        assert_eq!(table.to_string(), "[strategy]\nkind = \"sum\"\nweights = [1.0, 0.0]\n");
    }

    #[test]
    fn a_set_value_replaces_the_whole_value_at_its_key() {
        let base = "[train]\nseed = 1\nbudget = { episodes = 300 }\n";
        let table = layered(base, &["train.budget={ steps = 4000 }"]);
        let expected: toml::Table = toml::from_str("[train]\nseed = 1\nbudget = { steps = 4000 }\n").unwrap();
        assert_eq!(table, expected);
    }

    #[test]
    fn a_bare_word_is_a_string_and_a_malformed_assignment_says_how_to_write_one() {
        assert_eq!(layered("", &["strategy.kind=sum"])["strategy"]["kind"].as_str(), Some("sum"));
        assert_eq!(layered("", &["train.budget={ steps = 5 }"])["train"]["budget"]["steps"].as_integer(), Some(5));
        let mut table: toml::Table = toml::from_str("signals = \"paper-cartpole\"").unwrap();
        let mut error = |text: &str| set(&mut table, text).unwrap_err().to_string();
        assert!(error("agent.lr").contains("write KEY=VALUE, e.g. --set agent.lr=0.0005"));
        assert!(error("agent..lr=1").contains("is not a dotted name"));
        assert!(error("signals.near=1").contains("signals is not a table"));
    }
}
