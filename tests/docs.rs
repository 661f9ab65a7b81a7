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
        "agent" => rewardmux_learn::agent::NAMES.iter().map(|k| Some(format!("agent.kind={k}"))).collect(),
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

/// The settings of `config defaults`'s commented lines (`# key = value  # unset: …`, under `# [table]`
/// headers or the text's own): (key, value, whether the comment says it is unset by default).
fn commented_pairs(text: &str) -> BTreeSet<(String, String, bool)> {
    let mut table = String::new();
    let mut pairs = BTreeSet::new();
    for line in text.lines() {
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = format!("{header}.");
            continue;
        }
        let Some(setting) = line.strip_prefix("# ") else { continue };
        let (setting, comment) = setting.split_once(" # ").unwrap_or((setting, ""));
        let setting = setting.trim();
        if let Some(header) = setting.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = format!("{header}.");
        } else if let Some((key, value)) = setting.split_once(" = ") {
            pairs.insert((format!("{table}{key}"), value.to_owned(), comment.starts_with("unset")));
        }
    }
    pairs
}

#[test]
fn the_configuration_reference_has_every_key_with_its_default_and_no_other() {
    let doc = repo_file("docs/configuration.md");
    let dqn = stdout(&["config", "defaults"]);
    assert_eq!(marked(&doc, "defaults").trim(), format!("```toml\n{dqn}```"), "the block is the command's output");
    let dir = tempfile::tempdir().unwrap();
    let (mut printed, mut commented) = (BTreeSet::new(), BTreeSet::new());
    for kind in rewardmux_learn::agent::NAMES {
        let text = stdout(&["config", "defaults", "--agent", kind]);
        // A valid config as printed: a user starts from it.
        let file = dir.path().join(format!("{kind}.toml"));
        std::fs::write(&file, &text).unwrap();
        stdout(&["config", "check", file.to_str().unwrap()]);
        printed.extend(printed_pairs(&text));
        commented.extend(commented_pairs(&text));
    }
    let rows = documented_rows(&doc);
    let row = |key: &str| rows.iter().find(|(k, _)| k == key).map(|(_, d)| d.as_str());
    // The minimal configs' own keys: given, not defaulted (TD3's learning_starts follows its batch).
    let given = ["signals", "env.id", "train.learning_starts"];
    for (key, value) in printed.iter().filter(|(key, _)| !given.contains(&key.as_str())) {
        assert!(rows.contains(&(key.clone(), value.clone())), "no row `{key}` | `{value}` in docs/configuration.md");
    }
    for (key, value, unset) in &commented {
        let expected = if *unset { "unset" } else { value.as_str() };
        // A commented table's `kind` names another strategy: each kind has a row of its own.
        let kind_row = rows.contains(&(key.clone(), value.clone()));
        assert!(row(key) == Some(expected) || kind_row, "the commented `{key} = {value}`: {:?}", row(key));
    }
    let defaults: BTreeSet<(String, String)> =
        commented.iter().filter(|c| !c.2).map(|(k, v, _)| (k.clone(), v.clone())).chain(printed.clone()).collect();
    for (key, default) in &rows {
        match default.as_str() {
            "required" => assert!(printed.iter().any(|(k, _)| k == key), "{key} is not printed"),
            "unset" => {
                let shown = given.contains(&key.as_str()) || commented.iter().any(|(k, _, unset)| k == key && *unset);
                assert!(shown, "`{key}` is not among config defaults's commented settings");
                assert!(is_read(key), "docs/configuration.md lists `{key}`, which no config reads");
            }
            _ => assert!(defaults.contains(&(key.clone(), default.clone())), "`{key}` = {default} is not a default"),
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

/// One command of the README's synopsis: its subcommand path and its flags, each with whether it is
/// written in brackets (optional).
struct Synopsis {
    path: Vec<String>,
    flags: Vec<(String, bool)>,
}

/// The `rewardmux …` entries of the README's Commands block (continuation lines join the entry above).
fn readme_synopsis() -> Vec<Synopsis> {
    let readme = repo_file("README.md");
    let block = readme.split("## Commands\n\n```sh\n").nth(1).expect("a Commands block").split("```").next().unwrap();
    let mut entries: Vec<String> = Vec::new();
    for line in block.lines() {
        let line = line.split("  #").next().unwrap();
        match line.strip_prefix("rewardmux ") {
            Some(rest) => entries.push(rest.to_owned()),
            None if line.starts_with(' ') && !entries.is_empty() => entries.last_mut().unwrap().push_str(line),
            None => {} // rewardmux-worker: the lean binary, its flags the worker's
        }
    }
    entries.iter().map(|entry| parse_entry(entry)).collect()
}

fn parse_entry(entry: &str) -> Synopsis {
    let words: Vec<&str> = entry.split_whitespace().collect();
    let path: Vec<String> =
        words.iter().take_while(|w| w.chars().all(|c| c.is_ascii_lowercase())).map(|w| (*w).to_owned()).collect();
    let (mut depth, mut flags) = (0i32, Vec::new());
    let mut chars = entry.char_indices().peekable();
    while let Some((at, c)) = chars.next() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            '-' if entry[at..].starts_with("--")
                && (at == 0 || !entry[..at].ends_with(|c: char| c.is_alphanumeric())) =>
            {
                let name: String = entry[at..].chars().take_while(|c| c.is_ascii_lowercase() || *c == '-').collect();
                for _ in 1..name.len() {
                    chars.next();
                }
                flags.push((name, depth > 0));
            }
            _ => {}
        }
    }
    Synopsis { path, flags }
}

/// The options `rewardmux PATH --help` lists (not --help, --version), each with whether it has a default,
/// and the ones its usage line requires.
fn help_options(path: &[String]) -> (Vec<(String, bool)>, BTreeSet<String>) {
    let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
    args.push("--help");
    let help = stdout(&args);
    let usage = help.lines().find(|l| l.starts_with("Usage:")).unwrap();
    let required = usage.split_whitespace().filter(|w| w.starts_with("--")).map(str::to_owned).collect();
    let mut options: Vec<(String, bool)> = Vec::new();
    for line in help.lines() {
        let trimmed = line.trim_start();
        let option =
            trimmed.strip_prefix("-h, ").or(Some(trimmed)).filter(|t| t.starts_with("--") && line.starts_with("  "));
        match option.map(|t| t.split([' ', ',']).next().unwrap()) {
            Some(name) if name != "--help" && name != "--version" => options.push((name.to_owned(), false)),
            Some(_) => options.push((String::new(), false)),
            None => {}
        }
        if line.contains("[default:") {
            options.last_mut().expect("a default after its option").1 = true;
        }
    }
    options.retain(|(name, _)| !name.is_empty());
    (options, required)
}

#[test]
fn the_readme_synopsis_is_what_help_says() {
    let synopsis = readme_synopsis();
    let mut documented = BTreeSet::new();
    for entry in &synopsis {
        documented.insert(entry.path.clone());
    }
    for path in &documented {
        let entries: Vec<&Synopsis> = synopsis.iter().filter(|e| &e.path == path).collect();
        let (options, required) = help_options(path);
        let written: BTreeSet<&str> = entries.iter().flat_map(|e| e.flags.iter().map(|(f, _)| f.as_str())).collect();
        let listed: BTreeSet<&str> = options.iter().map(|(f, _)| f.as_str()).collect();
        assert_eq!(written, listed, "rewardmux {}: the README's flags against --help", path.join(" "));
        for entry in &entries {
            for (flag, optional) in &entry.flags {
                if required.contains(flag) {
                    assert!(!optional, "rewardmux {}: {flag} is required, the README brackets it", path.join(" "));
                }
                if options.iter().any(|(f, has_default)| f == flag && *has_default) {
                    assert!(
                        optional,
                        "rewardmux {}: {flag} has a default, the README shows it required",
                        path.join(" ")
                    );
                }
            }
        }
    }
    // Every command has its line: the top level's, and each group's subcommands.
    let commands = |args: &[&str]| -> Vec<String> {
        let help = stdout(args);
        let list = help.split("Commands:\n").nth(1).unwrap().split("\n\n").next().unwrap();
        list.lines().map(|l| l.split_whitespace().next().unwrap().to_owned()).filter(|c| c != "help").collect()
    };
    for command in commands(&["--help"]) {
        let nested = stdout(&[&command, "--help"]).contains("Commands:\n");
        let paths: Vec<Vec<String>> = if nested {
            commands(&[&command, "--help"]).into_iter().map(|sub| vec![command.clone(), sub]).collect()
        } else {
            vec![vec![command.clone()]]
        };
        for path in paths {
            assert!(documented.contains(&path), "the README's Commands block has no `rewardmux {}`", path.join(" "));
        }
    }
}

#[test]
fn every_relative_link_of_the_documentation_names_a_file_that_exists() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut documents = vec![root.join("README.md"), root.join("CONTRIBUTING.md"), root.join("docs/results/README.md")];
    for entry in std::fs::read_dir(root.join("docs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "md") {
            documents.push(path);
        }
    }
    for document in &documents {
        let text = std::fs::read_to_string(document).unwrap();
        for target in text.split("](").skip(1).filter_map(|rest| rest.split(')').next()) {
            let file = target.split('#').next().unwrap();
            if file.is_empty() || file.contains("://") {
                continue;
            }
            let path = document.parent().unwrap().join(file);
            assert!(path.exists(), "{}: the link ({target}) names no file", document.display());
        }
    }
}
