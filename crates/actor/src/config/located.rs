//! Errors pointed at the line that caused them. serde reads a table whose `kind` picks its type
//! (`[agent]`, `[strategy]`) as a whole before it knows the type, so toml can point only at the
//! table's header; an unknown field is then found again in the text, and the caret put under it.

/// `message` as toml would print it with a caret under the key it names as an unknown field, when
/// that key is written in the table `[table]` of `text`.
pub fn at_unknown_field(text: &str, table: &str, message: &str) -> Option<String> {
    let key = message.strip_prefix("unknown field `")?.split('`').next()?;
    at_key(text, Some(table), key, message)
}

/// `message`, a range check's refusal that starts with the setting it names ("gamma 1.5 is outside
/// [0, 1]", "agent dqn: epsilon_start 2 …", "strategy exp3: exploration …"), with a caret under that
/// setting where the text writes it: in the table the prefix names, or else in `[agent]`, `[train]`,
/// `[strategy]` or at the top.
pub fn at_setting(text: &str, message: &str) -> Option<String> {
    let (table, rest) = match message.split_once(": ") {
        Some((prefix, rest)) if prefix.starts_with("agent ") => (Some("agent"), rest),
        Some((prefix, rest)) if prefix.starts_with("strategy ") => (Some("strategy"), rest),
        _ => (None, message),
    };
    let key = rest.split_whitespace().next().filter(|k| k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))?;
    let message = format!("config: {message}");
    match table {
        Some(table) => at_key(text, Some(table), key, &message),
        None => ["agent", "train", "strategy"]
            .iter()
            .map(Some)
            .chain([None])
            .find_map(|t| at_key(text, t.copied(), key, &message)),
    }
}

/// `message` with a caret under `key` where it is written in `[table]` of `text` (`None`: before the
/// first table).
fn at_key(text: &str, table: Option<&str>, key: &str, message: &str) -> Option<String> {
    let lines: Box<dyn Iterator<Item = (usize, &str)>> = match table {
        Some(table) => {
            let header = format!("[{table}]");
            Box::new(text.lines().enumerate().skip_while(move |(_, line)| line.trim() != header).skip(1))
        }
        None => Box::new(text.lines().enumerate()),
    };
    let (index, line) = lines
        .take_while(|(_, line)| !line.trim_start().starts_with('['))
        .find(|(_, line)| line.trim_start().strip_prefix(key).is_some_and(|rest| rest.trim_start().starts_with('=')))?;
    let column = line.len() - line.trim_start().len();
    let number = (index + 1).to_string();
    let gutter = " ".repeat(number.len());
    let caret = format!("{}{}", " ".repeat(column), "^".repeat(key.len()));
    Some(format!(
        "TOML parse error at line {number}, column {}\n{gutter} |\n{number} | {line}\n{gutter} | {caret}\n{message}",
        column + 1
    ))
}

/// "did you mean `lr`?" for a message that names an unknown field (serde's "unknown field `lrr`,
/// expected one of `kind`, `lr`, …") within a typo's distance of one of the expected ones: at most one
/// edit for a short key, a third of its length for a longer one.
pub fn did_you_mean(message: &str) -> Option<String> {
    let rest = message.split("unknown field `").nth(1)?;
    let (key, expected) = rest.split_once('`')?;
    let expected = expected.lines().next().unwrap_or("");
    let candidates = expected.split('`').skip(1).step_by(2);
    let (distance, best) = candidates.map(|c| (strsim::damerau_levenshtein(key, c), c)).min()?;
    (distance <= (key.chars().count() / 3).max(1)).then(|| format!("did you mean `{best}`?"))
}

/// The name of the table whose header `[name]` starts at byte `at` of `text`.
pub fn table_at(text: &str, at: usize) -> Option<&str> {
    let rest = text.get(at..)?;
    let header = rest.lines().next()?.trim();
    header.strip_prefix('[')?.strip_suffix(']').filter(|name| !name.starts_with('['))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "[agent]\nkind = \"dqn\"\nlr = 1\n\n[strategy]\nkind = \"sum\"\n  scale_x = 2\n";

    #[test]
    fn a_range_error_points_at_its_setting_in_the_table_that_holds_it() {
        let text = "signals = []\n[agent]\nkind = \"dqn\"\ngamma = 1.5\n[train]\nlearning_starts = 3\n";
        let pointed = at_setting(text, "gamma 1.5 is outside [0, 1]").unwrap();
        assert!(
            pointed.starts_with("TOML parse error at line 4, column 1")
                && pointed.contains("4 | gamma = 1.5\n  | ^^^^^"),
            "{pointed}"
        );
        assert!(pointed.ends_with("config: gamma 1.5 is outside [0, 1]"), "{pointed}");
        let pointed = at_setting(text, "learning_starts 3 is below the batch size 64").unwrap();
        assert!(pointed.starts_with("TOML parse error at line 6"), "{pointed}");
        assert_eq!(at_setting(text, "agent dqn: epsilon_start 2 is outside [0, 1]"), None, "not written: no caret");
        assert_eq!(at_setting(text, "needs at least one shaping signal"), None);
    }

    #[test]
    fn a_typo_of_an_expected_field_is_suggested_and_a_stranger_is_not() {
        let message = "unknown field `epsilon_strat`, expected one of `kind`, `epsilon_start`, `epsilon_min`";
        assert_eq!(did_you_mean(message).as_deref(), Some("did you mean `epsilon_start`?"));
        assert_eq!(did_you_mean("unknown field `lrr`, expected `kind` or `lr`").as_deref(), Some("did you mean `lr`?"));
        assert_eq!(did_you_mean("unknown field `banana`, expected one of `kind`, `lr`"), None);
        assert_eq!(did_you_mean("gamma 1.5 is outside [0, 1]"), None);
    }

    #[test]
    fn the_caret_goes_under_the_unknown_key_of_its_own_table() {
        let pointed = at_unknown_field(TEXT, "strategy", "unknown field `scale_x`, expected `scale`").unwrap();
        assert_eq!(
            pointed,
            "TOML parse error at line 7, column 3\n  |\n7 |   scale_x = 2\n  |   ^^^^^^^\nunknown field `scale_x`, expected `scale`"
        );
        assert_eq!(at_unknown_field(TEXT, "agent", "unknown field `scale_x`"), None, "not in [agent]");
        assert_eq!(at_unknown_field(TEXT, "agent", "invalid type: string"), None);
        assert_eq!(table_at(TEXT, 0), Some("agent"));
        assert_eq!(table_at(TEXT, TEXT.find("[strategy]").unwrap()), Some("strategy"));
        assert_eq!(table_at(TEXT, 1), None);
    }
}
