//! Worker names: what a worker calls itself in the learner's status, logs and Prometheus labels.
//!
//! A name goes unescaped into places with their own syntax (prometheus-client writes label values as
//! they are, so `"}` and a newline in a name forged series), so the learner takes only names that
//! need no escaping anywhere: 1–64 ASCII letters, digits, `.`, `_` and `-`, which a hostname, a
//! Kubernetes pod name and `worker-<pid>` all are.

/// The longest name taken.
pub const MAX_NAME_LEN: usize = 64;

/// Whether `name` may name a worker; the error says what is allowed.
pub fn check_worker_name(name: &str) -> Result<(), String> {
    let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-');
    if name.is_empty() || name.len() > MAX_NAME_LEN || !name.chars().all(allowed) {
        let shown: String = name.chars().take(MAX_NAME_LEN).collect::<String>().escape_debug().to_string();
        return Err(format!(
            "worker name \"{shown}\" is not 1–{MAX_NAME_LEN} ASCII letters, digits, '.', '_' or '-' (it is printed \
             in status, logs and metric labels unescaped)"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hostnames_pod_names_and_pids_pass_and_label_syntax_does_not() {
        for good in ["rust", "worker-4242", "python-host.example-17", "rewardmux-worker-7d9f_0"] {
            assert_eq!(check_worker_name(good), Ok(()), "{good}");
        }
        let long = "a".repeat(MAX_NAME_LEN + 1);
        for bad in ["", "a\"} 1\nrewardmux_forged 1", "two words", "tab\t", "é", long.as_str()] {
            assert!(check_worker_name(bad).unwrap_err().contains("ASCII letters"), "{bad:?}");
        }
    }
}
