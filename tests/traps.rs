//! The traps a new user fell into (issue 45), each refused with what to write instead: exploration out of
//! range, a range error without its line, a typo without a suggestion, exponent notation in a signal,
//! `status` with no learner behind the address, and a minimal SAC or TD3 config, once refused for a
//! default `learning_starts` below its batch.

mod support;

use support::{free_port, rewardmux};

/// The command's stderr, after checking that it failed.
fn refused(args: &[&str]) -> String {
    let out = rewardmux(args);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!out.status.success(), "{args:?} should fail: {stderr}");
    stderr
}

/// A DQN CartPole config with `agent` added to `[agent]` and `signals` as its signals.
fn config_file(dir: &std::path::Path, agent: &str, signals: &str) -> String {
    let text = format!(
        "signals = {signals}\n\n[env]\nid = \"CartPole-v1\"\n\n[agent]\nkind = \"dqn\"\n{agent}\n\n[strategy]\nkind = \"sum\"\n"
    );
    let path = dir.join("run.toml");
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_owned()
}

const SIGNAL: &str = "[{ name = \"angle\", expr = \"-abs(pole_angle)\" }]";

#[test]
fn exploration_out_of_range_is_refused_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    for (set, said) in [
        ("agent.epsilon_start=2.0", "epsilon_start 2 is outside [0, 1]"),
        ("agent.epsilon_decay=1.5", "epsilon_decay 1.5 is outside (0, 1]"),
        ("agent.epsilon_min=0.95", "epsilon_min 0.95 is above epsilon_start 0.9"),
    ] {
        let stderr = refused(&["train", "--quiet", "--out", out.to_str().unwrap(), "--set", set]);
        assert!(stderr.contains(said), "{set}: {stderr}");
        assert!(!out.join("episodes.csv").exists(), "{set}: nothing trained");
    }
}

#[test]
fn a_range_error_in_a_file_names_its_line_with_a_caret_and_a_typo_gets_a_suggestion() {
    let dir = tempfile::tempdir().unwrap();
    let file = config_file(dir.path(), "gamma = 1.5", SIGNAL);
    let stderr = refused(&["config", "check", &file]);
    assert!(
        stderr.contains("line 8, column 1") && stderr.contains("8 | gamma = 1.5") && stderr.contains("^^^^^"),
        "{stderr}"
    );
    let file = config_file(dir.path(), "epsilon_strat = 0.5", SIGNAL);
    let stderr = refused(&["config", "check", &file]);
    assert!(stderr.contains("did you mean `epsilon_start`?"), "{stderr}");
}

#[test]
fn exponent_notation_in_a_signal_says_the_decimal_to_write() {
    let dir = tempfile::tempdir().unwrap();
    let file = config_file(dir.path(), "", "[{ name = \"small\", expr = \"1e-3 * abs(pole_angle)\" }]");
    let stderr = refused(&["config", "check", &file]);
    assert!(stderr.contains("exponent notation") && stderr.contains("write 0.001"), "{stderr}");
    assert!(!stderr.contains("node"), "exmex's internals: {stderr}");
}

#[test]
fn status_without_a_learner_says_so_once() {
    let url = format!("127.0.0.1:{}", free_port());
    let stderr = refused(&["status", "--learner", &url]);
    assert!(stderr.contains(&format!("cannot connect to http://{url}: Connection refused")), "{stderr}");
    assert!(!stderr.contains("transport error") && stderr.matches("Connection refused").count() == 1, "{stderr}");
}

#[test]
fn a_minimal_sac_or_td3_config_waits_for_its_own_batch_unless_told_otherwise() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, set, expected) in [
        ("sac", None, "learning_starts = 256"),
        ("td3", None, "learning_starts = 256"),
        ("ddpg", None, "learning_starts = 64"),
        ("sac", Some("train.learning_starts=1000"), "learning_starts = 1000"),
    ] {
        let path = dir.path().join(format!("{kind}.toml"));
        std::fs::write(
            &path,
            format!("signals = \"paper-pendulum\"\n[env]\nid = \"Pendulum-v1\"\n[agent]\nkind = \"{kind}\"\n"),
        )
        .unwrap();
        let mut args = vec!["config", "check", path.to_str().unwrap()];
        args.extend(set.iter().flat_map(|s| ["--set", s]));
        let out = rewardmux(&args);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{kind}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(text.lines().any(|l| l == expected), "{kind} {set:?}: {text}");
    }
    // Set below the batch, it is still refused with what to write.
    std::fs::write(
        dir.path().join("low.toml"),
        "signals = \"paper-pendulum\"\n[env]\nid = \"Pendulum-v1\"\n[agent]\nkind = \"sac\"\n[train]\nlearning_starts = 100\n",
    )
    .unwrap();
    let stderr = refused(&["config", "check", dir.path().join("low.toml").to_str().unwrap()]);
    assert!(stderr.contains("learning_starts 100 is below the batch size 256"), "{stderr}");
}
