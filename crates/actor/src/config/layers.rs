//! Settings layered over a run config's TOML, one way for every source: an experiment's `overrides`
//! tables and the command line's `--set KEY=VALUE` are both tables merged with [`merge`].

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

/// `KEY=VALUE` as the table it sets: `agent.lr=0.0005` is `{ agent = { lr = 0.0005 } }`. The value is
/// TOML; a bare word is taken as a string.
pub fn assignment(text: &str) -> Result<toml::Table, ConfigError> {
    let Some((key, value)) = text.split_once('=') else {
        return Err(ConfigError::Invalid(format!("--set {text:?}: write KEY=VALUE, e.g. --set agent.lr=0.0005")));
    };
    let mut value: toml::Value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
        Ok(mut parsed) => parsed.remove("v").expect("the key just written"),
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let parts: Vec<&str> = key.trim().split('.').collect();
    if parts.iter().any(|part| part.is_empty()) {
        return Err(ConfigError::Invalid(format!("--set {text:?}: {key:?} is not a dotted name like agent.lr")));
    }
    for part in parts.iter().skip(1).rev() {
        value = toml::Value::Table(toml::Table::from_iter([((*part).to_owned(), value)]));
    }
    Ok(toml::Table::from_iter([(parts[0].to_owned(), value)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layered(base: &str, assignments: &[&str]) -> toml::Table {
        let mut table: toml::Table = toml::from_str(base).unwrap();
        for text in assignments {
            merge(&mut table, &assignment(text).unwrap());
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
    fn a_bare_word_is_a_string_and_a_malformed_assignment_says_how_to_write_one() {
        assert_eq!(layered("", &["strategy.kind=sum"])["strategy"]["kind"].as_str(), Some("sum"));
        assert_eq!(layered("", &["train.budget={ steps = 5 }"])["train"]["budget"]["steps"].as_integer(), Some(5));
        let error = assignment("agent.lr").unwrap_err().to_string();
        assert!(error.contains("write KEY=VALUE, e.g. --set agent.lr=0.0005"), "{error}");
        let error = assignment("agent..lr=1").unwrap_err().to_string();
        assert!(error.contains("is not a dotted name"), "{error}");
    }
}
