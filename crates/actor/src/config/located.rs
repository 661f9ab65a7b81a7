//! Errors pointed at the line that caused them. serde reads a table whose `kind` picks its type
//! (`[agent]`, `[strategy]`) as a whole before it knows the type, so toml can point only at the
//! table's header; an unknown field is then found again in the text, and the caret put under it.

/// `message` as toml would print it with a caret under the key it names as an unknown field, when
/// that key is written in the table `[table]` of `text`.
pub fn at_unknown_field(text: &str, table: &str, message: &str) -> Option<String> {
    let key = message.strip_prefix("unknown field `")?.split('`').next()?;
    let header = format!("[{table}]");
    let lines = text.lines().enumerate().skip_while(|(_, line)| line.trim() != header).skip(1);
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
