//! The documentation against the program: `docs/configuration.md` against the config types (every key
//! the program prints has its row with the same default, every row names a key the program reads) and
//! the expression grammar, and the README's command synopsis against `--help`.

mod support;

use std::collections::BTreeSet;

use support::rewardmux;

fn repo_file(path: &str) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    std::fs::read_to_string(root.join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn stdout(args: &[&str]) -> String {
    let output = rewardmux(args);
    assert!(output.status.success(), "{args:?}: {}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8(output.stdout).unwrap()
}

/// The text between `<!-- NAME -->` and `<!-- /NAME -->`.
fn marked<'a>(doc: &'a str, name: &str) -> &'a str {
    let start = doc.find(&format!("<!-- {name} -->")).unwrap_or_else(|| panic!("no <!-- {name} -->")) + name.len() + 9;
    let end = doc.find(&format!("<!-- /{name} -->")).unwrap_or_else(|| panic!("no <!-- /{name} -->"));
    &doc[start..end]
}

/// Every `dotted.key = value` of TOML text as printed (one key per line, `[table]` headers).
fn printed_pairs(text: &str) -> BTreeSet<(String, String)> {
    let mut table = String::new();
    let mut pairs = BTreeSet::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with('#')) {
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = format!("{header}.");
        } else if let Some((key, value)) = line.split_once(" = ") {
            pairs.insert((format!("{table}{key}"), value.to_owned()));
        }
    }
    pairs
}

/// The key rows of the reference: (key, default) with the default's backticks taken off.
fn documented_rows(doc: &str) -> Vec<(String, String)> {
    marked(doc, "keys")
        .lines()
        .filter_map(|row| {
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            let key = cells.get(1)?.strip_prefix('`')?.strip_suffix('`')?;
            let default = cells.get(2)?;
            Some((key.to_owned(), default.trim_matches('`').to_owned()))
        })
        .collect()
}

/// Whether the program reads `key`: set to `true` over the default config (under each kind of its
/// table), some parse takes it as a known key, whether or not `true` is a good value for it.
fn is_read(key: &str) -> bool {
    let last = key.rsplit('.').next().unwrap();
    let kinds: Vec<Option<String>> = match key.split('.').next().unwrap() {
        "agent" => ["dqn", "ddpg"].iter().map(|k| Some(format!("agent.kind={k}"))).collect(),
        "strategy" => rewardmux_learn::strategy::NAMES.iter().map(|k| Some(format!("strategy.kind={k}"))).collect(),
        _ => vec![None],
    };
    kinds.iter().any(|kind| {
        let mut args = vec!["config", "check"];
        if let Some(kind) = kind {
            args.extend(["--set", kind]);
        }
        let assignment = format!("{key}=true");
        args.extend(["--set", &assignment]);
        let output = rewardmux(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        output.status.success()
            || !(stderr.contains(&format!("unknown field `{last}`"))
                || stderr.contains(&format!("unknown variant `{last}`")))
    })
}

#[test]
fn the_configuration_reference_has_every_key_with_its_default_and_no_other() {
    let doc = repo_file("docs/configuration.md");
    let defaults = stdout(&["config", "defaults"]);
    assert_eq!(
        marked(&doc, "defaults").trim(),
        format!("```toml\n{}```", defaults),
        "the block is the command's output"
    );
    let printed = printed_pairs(&defaults);
    let rows = documented_rows(&doc);
    // The minimal config's own keys: given, not defaulted.
    let given = ["signals", "env.id"];
    for (key, value) in printed.iter().filter(|(key, _)| !given.contains(&key.as_str())) {
        assert!(
            rows.iter().any(|(k, d)| k == key && d == value),
            "no row `{key}` | `{value}` in docs/configuration.md"
        );
    }
    for (key, default) in &rows {
        match default.as_str() {
            "required" => assert!(printed.iter().any(|(k, _)| k == key), "{key} is not printed"),
            "unset" => assert!(is_read(key), "docs/configuration.md lists `{key}`, which no config reads"),
            _ => assert!(printed.contains(&(key.clone(), default.clone())), "`{key}` = {default} is not a default"),
        }
    }
}

#[test]
fn the_expression_grammar_and_feature_names_are_the_programs() {
    let doc = repo_file("docs/configuration.md");
    assert_eq!(marked(&doc, "functions"), format!("functions: {}", rewardmux_envs::signals::functions().join(", ")));
    assert_eq!(
        marked(&doc, "infix"),
        format!("between two operands: {}", rewardmux_envs::signals::infix_operators().join(", "))
    );
    let features: Vec<String> =
        rewardmux_envs::ENV_SPECS.iter().map(|spec| format!("- `{}`: {}", spec.id, spec.features.join(", "))).collect();
    assert_eq!(marked(&doc, "features").trim(), features.join("\n"));
    let presets = marked(&doc, "presets");
    for preset in rewardmux_envs::signals::PRESETS {
        assert!(presets.contains(&format!("`{}` ({})", preset.name, preset.env_id)), "{} is not listed", preset.name);
    }
    let listed = presets.matches("` (").count();
    assert_eq!(listed, rewardmux_envs::signals::PRESETS.len(), "a listed preset that does not exist");
}
