//! `rewardmux env list` and `rewardmux env trace`, run as a real process.

mod support;

use std::process::Output;

use support::rewardmux;

fn lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn list_shows_every_id_with_spaces_and_features() {
    let out = rewardmux(&["env", "list"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for id in ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Reacher-v5"] {
        assert!(text.contains(id), "{id} missing");
    }
    assert!(text.contains("Discrete(2)") && text.contains("fingertip_target_distance"));
    assert!(text.contains("paper-cartpole") && text.contains("fu-mountaincar"));
}

#[test]
fn trace_prints_one_object_per_step_with_potentials() {
    let out = rewardmux(&[
        "env",
        "trace",
        "--env",
        "MountainCar-v0",
        "--state",
        "[0.45, 0.06]",
        "--actions",
        "[2, 2, 2]",
        "--signals",
        "fu-mountaincar",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let steps = lines(&out);
    // From 0.45 at 0.06 pushing right, the goal (0.5) is reached on the first step, so one line.
    assert_eq!(steps.len(), 1);
    let s = &steps[0];
    assert_eq!(s["step"], 1);
    assert_eq!(s["terminated"], true);
    assert_eq!(s["reward"], -1.0);
    let pos = s["obs"][0].as_f64().unwrap();
    assert!(pos >= 0.5);
    assert_eq!(s["phi"].as_array().unwrap().len(), 3);
    assert!((s["phi"][0].as_f64().unwrap() - pos).abs() < 1e-6, "φ₁ is the position");
}

#[test]
fn trace_reads_a_signals_file() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("signals.toml");
    std::fs::write(&file, "[[signals]]\nname = \"speed\"\nexpr = \"abs(cart_velocity) * 2\"\n").unwrap();
    let out = rewardmux(&[
        "env",
        "trace",
        "--env",
        "CartPole-v1",
        "--state",
        "[0, 1, 0, 0]",
        "--actions",
        "[0, 1]",
        "--signals",
        file.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let steps = lines(&out);
    assert_eq!(steps.len(), 2);
    let v = steps[1]["obs"][1].as_f64().unwrap();
    assert!((steps[1]["phi"][0].as_f64().unwrap() - 2.0 * v.abs()).abs() < 1e-5);
}

#[test]
fn bad_input_exits_nonzero_with_one_clear_line() {
    for (args, expected) in [
        (vec!["--env", "Nope-v0", "--state", "[0]", "--actions", "[]"], "unknown environment"),
        (vec!["--env", "CartPole-v1", "--state", "[0, 0]", "--actions", "[1]"], "expected 4 value(s), got 2"),
        (vec!["--env", "CartPole-v1", "--state", "[0,0,0,0]", "--actions", "[2]"], "not an integer in 0..2"),
        (vec!["--env", "Pendulum-v1", "--state", "[0, 0]", "--actions", "[[2.5]]"], "outside [-2, 2]"),
        (vec!["--env", "Pendulum-v1", "--state", "[0, 0]", "--actions", "[[1, 1]]"], "expected 1 value(s)"),
        (vec!["--env", "Pendulum-v1", "--state", "not json", "--actions", "[]"], "--state must be a JSON list"),
        (
            vec!["--env", "CartPole-v1", "--state", "[0,0,0,0]", "--actions", "[1]", "--signals", "nope"],
            "unknown preset",
        ),
    ] {
        let out = rewardmux(&[&["env", "trace"], args.as_slice()].concat());
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(out.stdout.is_empty(), "{args:?} printed steps");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}
