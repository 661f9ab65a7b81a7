//! A trap of exmex's grammar: its unary minus binds tighter than `^`, so `-x ^ 2` is (−x)² = +x², the
//! opposite sign of the usual reading −(x²). A potential written that way silently rewards what it
//! was meant to punish, so it is refused with both unambiguous forms suggested.

/// The position of a unary `-` (or `+`) whose operand is raised by `^`, if there is one.
pub fn negated_power(expr: &str) -> Option<usize> {
    let chars: Vec<(usize, char)> = expr.char_indices().collect();
    let mut expect_operand = true;
    let mut i = 0;
    while i < chars.len() {
        let (at, c) = chars[i];
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if expect_operand && (c == '-' || c == '+') {
            let end = operand_end(&chars, i + 1);
            let next = chars[end.min(chars.len())..].iter().find(|(_, c)| !c.is_whitespace());
            if next.is_some_and(|(_, c)| *c == '^') {
                return Some(at);
            }
            i += 1;
            continue;
        }
        expect_operand = matches!(c, '(' | ',' | '+' | '-' | '*' | '/' | '^');
        i += 1;
    }
    None
}

/// The index just past the operand starting at `start` (after whitespace): a number, a name, a name
/// applied to a parenthesised argument, or a parenthesised group; unary signs before it included.
fn operand_end(chars: &[(usize, char)], start: usize) -> usize {
    let mut i = start;
    while i < chars.len() && (chars[i].1.is_whitespace() || matches!(chars[i].1, '-' | '+')) {
        i += 1;
    }
    while i < chars.len() && (chars[i].1.is_alphanumeric() || matches!(chars[i].1, '_' | '.')) {
        i += 1;
    }
    while i < chars.len() && chars[i].1.is_whitespace() {
        i += 1;
    }
    if i < chars.len() && chars[i].1 == '(' {
        let mut depth = 0;
        while i < chars.len() {
            match chars[i].1 {
                '(' => depth += 1,
                ')' => depth -= 1,
                _ => {}
            }
            i += 1;
            if depth == 0 {
                break;
            }
        }
    }
    i
}

#[cfg(test)]
mod tests {
    use super::negated_power;
    use crate::signals::{SignalDef, SignalSet};

    #[test]
    fn a_signal_with_a_sign_before_a_power_is_refused_and_the_parenthesised_form_is_negative() {
        let def = |expr: &str| [SignalDef { name: "centred".into(), expr: expr.into() }];
        let err = SignalSet::compile("CartPole-v1", &def("-cart_position ^ 2")).unwrap_err().to_string();
        assert!(err.contains("write -(x ^ 2) for the negated power, or (-x) ^ 2"), "{err}");
        let signals = SignalSet::compile("CartPole-v1", &def("-(cart_position ^ 2)")).unwrap();
        let mut phi = [0f32];
        signals.evaluate(&[0.5, 0.0, 0.0, 0.0], &mut phi);
        assert_eq!(phi, [-0.25]);
    }

    #[test]
    fn a_sign_before_a_power_is_found_and_the_unambiguous_forms_pass() {
        for (expr, at) in [
            ("-cart_position ^ 2", 0),
            ("-x^2", 0),
            ("2 * -pole_angle ^ 2", 4),
            ("1 - -abs(x) ^ 2", 4),
            ("-(x + 1) ^ 2", 0),
            ("min(0, -x ^ 3)", 7),
            ("-2^2", 0),
        ] {
            assert_eq!(negated_power(expr), Some(at), "{expr}");
        }
        for expr in ["-(x ^ 2)", "(-x) ^ 2", "1 - x ^ 2", "-x * 2", "x ^ -2", "-abs(x)", "a - b ^ 2", "-10 * abs(x)"] {
            assert_eq!(negated_power(expr), None, "{expr}");
        }
    }
}
