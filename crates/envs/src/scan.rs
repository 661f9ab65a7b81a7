//! Scans of a signal expression's text for what exmex would misread or answer in its own terms, so
//! that the error names what the user wrote.

/// The first name called as a function, `name(`, that is not one of `known` (exmex's own message for
/// it is about parentheses).
pub fn unknown_function<'a>(expr: &'a str, known: &[&str]) -> Option<&'a str> {
    let bytes = expr.as_bytes();
    let mut at = 0;
    while at < bytes.len() {
        if bytes[at].is_ascii_alphabetic() || bytes[at] == b'_' {
            let start = at;
            while at < bytes.len() && is_name_byte(bytes[at]) {
                at += 1;
            }
            let name = &expr[start..at];
            let next = expr[at..].trim_start().as_bytes().first();
            if next == Some(&b'(') && !known.contains(&name) {
                return Some(name);
            }
        } else {
            at += 1;
        }
    }
    None
}

/// The first number written in exponent notation (`1e-3`, `2.5E4`), with its byte position: exmex reads
/// it as a number, a variable `e` and an operator, and fails deep in its own parser.
pub fn exponent_literal(expr: &str) -> Option<(usize, &str)> {
    let bytes = expr.as_bytes();
    let mut at = 0;
    while at < bytes.len() {
        let starts_number = bytes[at].is_ascii_digit() && (at == 0 || !is_name_byte(bytes[at - 1]));
        if !starts_number {
            at += 1;
            continue;
        }
        let start = at;
        while at < bytes.len() && (bytes[at].is_ascii_digit() || bytes[at] == b'.') {
            at += 1;
        }
        let mut end = at;
        if end < bytes.len() && matches!(bytes[end], b'e' | b'E') {
            end += 1;
            if end < bytes.len() && matches!(bytes[end], b'+' | b'-') {
                end += 1;
            }
            let digits = end;
            while end < bytes.len() && bytes[end].is_ascii_digit() {
                end += 1;
            }
            if end > digits {
                return Some((start, &expr[start..end]));
            }
        }
    }
    None
}

fn is_name_byte(byte: u8) -> bool {
    byte.is_ascii_alphanumeric() || byte == b'_'
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponent_notation_is_found_and_names_are_not_numbers() {
        assert_eq!(exponent_literal("1e-3 * abs(x)"), Some((0, "1e-3")));
        assert_eq!(exponent_literal("x + 2.5E4"), Some((4, "2.5E4")));
        assert_eq!(exponent_literal("x1e2 + 3 * e"), None, "x1e2 is a name, e a variable");
        assert_eq!(exponent_literal("2e + 0.001"), None, "no digits after e");
        assert_eq!(unknown_function("-10 * absx(pole_angle)", &["abs"]), Some("absx"));
    }
}
