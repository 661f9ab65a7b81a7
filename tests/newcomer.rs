//! What a newcomer is told when a run ends: the trained policy played without exploration, and what a
//! return means for the environment (its step limit, Gymnasium's solved threshold), from facts checked
//! against Gymnasium's own registry; and what a start that is refused or fails leaves behind.

mod support;

use std::path::Path;

use support::python::{python, text};
use support::{bin, rewardmux};

/// The mean of the closing greedy evaluation that `run` or `train` printed.
fn closing_mean(said: &str) -> f64 {
    let line =
        said.lines().find(|l| l.starts_with("greedy policy (no exploration")).unwrap_or_else(|| panic!("{said}"));
    line.split("mean return ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap()
}

/// The mean `rewardmux eval DIR` prints for the same number of episodes.
fn eval_mean(dir: &Path) -> f64 {
    let out = rewardmux(&["eval", dir.to_str().unwrap(), "--episodes", "10"]);
    assert!(out.status.success(), "{}", text(&out));
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    said.split("mean return over 10 greedy episodes: ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn train_and_run_end_with_the_greedy_policys_returns_and_what_they_mean() {
    let dir = tempfile::tempdir().unwrap();
    for command in ["train", "run"] {
        let out_dir = dir.path().join(command);
        let out = rewardmux(&[command, "--set", "train.budget.episodes=40", "--out", out_dir.to_str().unwrap()]);
        assert!(out.status.success(), "{}", text(&out));
        let said = String::from_utf8_lossy(&out.stdout).into_owned();
        // The same policy on the same evaluation copy as `rewardmux eval`: the same numbers.
        assert_eq!(closing_mean(&said), eval_mean(&out_dir), "{command}: {said}");
        assert!(
            said.contains(
                "CartPole-v1: +1 for every step the pole stays up, so an episode scores at most its step limit \
                 (1000 steps in this run); Gymnasium counts an average return of 475 as solved at its own limit \
                 of 500 steps"
            ),
            "{command}: {said}"
        );
    }
}

#[test]
fn the_step_limits_and_solved_thresholds_are_gymnasiums() {
    let script = "import json, gymnasium as gym\n\
                  print(json.dumps({i: [gym.spec(i).max_episode_steps, gym.spec(i).reward_threshold] \
                  for i in ['CartPole-v1', 'Pendulum-v1', 'MountainCar-v0', 'MountainCarContinuous-v0', 'Reacher-v5']}))";
    let out = python().args(["-c", script]).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let gymnasium: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(gymnasium.as_object().unwrap().len(), rewardmux_envs::ENV_SPECS.len(), "every built-in id is asked");
    for spec in rewardmux_envs::ENV_SPECS {
        let theirs = &gymnasium[spec.id];
        assert_eq!(theirs[0].as_u64(), Some(u64::from(spec.max_episode_steps)), "{}", spec.id);
        assert_eq!(theirs[1].as_f64(), spec.reward_threshold, "{}", spec.id);
    }
}

/// TensorBoard's own reader (`.native/tensorboard`, made by scripts/setup.sh) over `dir`: every scalar
/// tag with its (step, value) pairs.
fn tensorboard_scalars(dir: &Path) -> serde_json::Value {
    let python = support::python::repo().join(".native/tensorboard/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup.sh", python.display());
    let script = "import json, sys\n\
                  from tensorboard.backend.event_processing.event_accumulator import EventAccumulator\n\
                  acc = EventAccumulator(sys.argv[1]); acc.Reload()\n\
                  print(json.dumps({t: [[e.step, e.value] for e in acc.Scalars(t)] for t in acc.Tags()['scalars']}))";
    let out = std::process::Command::new(python).args(["-c", script]).arg(dir).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_run_and_its_resumption_write_tensorboard_scalars_that_tensorboards_reader_reads_as_the_rows() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_arg = run.to_str().unwrap();
    let first = rewardmux(&["train", "--quiet", "--set", "train.budget.episodes=20", "--out", run_arg]);
    assert!(first.status.success(), "{}", text(&first));
    let resumed = rewardmux(&["train", "--quiet", "--resume", run_arg, "--set", "train.budget.episodes=40"]);
    assert!(resumed.status.success(), "{}", text(&resumed));

    let scalars = tensorboard_scalars(&run);
    let csv = std::fs::read_to_string(run.join("episodes.csv")).unwrap();
    let rows: Vec<(u64, f32)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            (cells[1].parse().unwrap(), cells[3].parse::<f64>().unwrap() as f32)
        })
        .collect();
    let returns: Vec<(u64, f32)> = scalars["episode/return"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap() as f32))
        .collect();
    assert_eq!(rows.len(), 40, "{csv}");
    assert_eq!(returns, rows, "one point per episode, at its environment step, from both event files");
    let updates = std::fs::read_to_string(run.join("updates.jsonl")).unwrap().lines().count();
    assert_eq!(scalars["train/td_loss"].as_array().unwrap().len(), updates);
    assert!(scalars["selection/pole_angle"].as_array().is_some_and(|s| s.len() == 40), "{scalars}");
    assert!(scalars["time/updates_per_second"].as_array().unwrap().iter().all(|p| p[1].as_f64().unwrap() > 0.0));
    assert!(scalars.get("train/actor_loss").is_none(), "DQN has no actor: no line at 0");
}

#[test]
fn a_run_whose_workers_cannot_start_leaves_only_their_logs_and_can_run_again() {
    let dir = tempfile::tempdir().unwrap();
    let shipped =
        std::fs::read_to_string(support::python::repo().join("configs/external/acrobot-select.toml")).unwrap();
    let config: String =
        shipped
            .lines()
            .map(|l| {
                if l.starts_with("worker = ") {
                    "worker = [\"python\", \"-c\", \"import sys; sys.exit(3)\"]"
                } else {
                    l
                }
            })
            .map(|l| format!("{l}\n"))
            .collect();
    let file = dir.path().join("broken-worker.toml");
    std::fs::write(&file, config).unwrap();
    let out = dir.path().join("run");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "the user's own file").unwrap();
    for attempt in 1..=2 {
        let said = rewardmux(&["run", "--config", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&said.stderr);
        assert!(!said.status.success() && stderr.contains("nothing was trained"), "attempt {attempt}: {stderr}");
        let mut left: Vec<String> =
            std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        left.sort();
        assert_eq!(left, ["notes.txt", "worker-0.log"], "attempt {attempt}");
    }
}

#[test]
fn a_network_or_a_replay_beyond_memory_is_refused_by_name_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    for (command, setting, expected) in [
        ("train", "agent.hidden=[0]", "agent dqn: hidden width 0 is outside 1 ..= 16384"),
        ("run", "agent.hidden=[100000000, 100000000]", "agent dqn: hidden width 100000000 is outside"),
        ("train", "strategy.hidden=[0]", "strategy select: selector hidden width 0 is outside"),
        // It aborted allocating 16 TB of replay.
        ("train", "agent.replay_capacity=1000000000000", "replay_capacity 1000000000000 is above 100000000"),
    ] {
        let out = dir.path().join(command);
        let said = rewardmux(&[command, "--set", setting, "--out", out.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&said.stderr);
        // Before: a zero width panicked in the initialisation and a huge one aborted on allocation.
        let refused = said.status.code() == Some(1) && stderr.contains(expected) && !stderr.contains("panicked");
        assert!(refused, "{command} --set {setting}: {:?} {stderr}", said.status);
        assert!(!out.exists(), "{command} --set {setting} wrote {}", out.display());
    }
}

#[test]
fn an_external_configs_worker_runs_in_the_configs_folder_from_any_current_folder() {
    // Before, the worker ran in the current folder: a shipped config's `--signals python/examples/…`
    // worked only from the repository root.
    let dir = tempfile::tempdir().unwrap();
    let shipped =
        std::fs::read_to_string(support::python::repo().join("configs/external/acrobot-select.toml")).unwrap();
    let with_worker = |worker: &str| -> String {
        let lines = shipped.lines().filter(|l| !l.starts_with("worker_dir = "));
        lines.map(|l| if l.starts_with("worker = ") { worker } else { l }).map(|l| format!("{l}\n")).collect()
    };
    // The worker writes its working folder to a relative path, then fails (nothing is trained).
    let config = with_worker("worker = [\"sh\", \"-c\", \"pwd > where.txt; exit 3\"]");
    let (folder, elsewhere) = (dir.path().join("my-configs"), dir.path().join("elsewhere"));
    for d in [&folder, &elsewhere] {
        std::fs::create_dir(d).unwrap();
    }
    std::fs::write(folder.join("acrobot.toml"), &config).unwrap();
    std::fs::create_dir(folder.join("env")).unwrap();
    std::fs::write(
        folder.join("moved.toml"),
        config.replace("[env.external]\n", "[env.external]\nworker_dir = \"env\"\n"),
    )
    .unwrap();
    for (file, expected) in [("acrobot.toml", folder.clone()), ("moved.toml", folder.join("env"))] {
        let said = bin()
            .current_dir(&elsewhere)
            .args(["run", "--config", &format!("../my-configs/{file}"), "--out", "run"])
            .output()
            .unwrap();
        assert!(!said.status.success(), "{}", text(&said));
        let wrote = std::fs::read_to_string(expected.join("where.txt")).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(Path::new(wrote.trim()), expected.canonicalize().unwrap(), "{file}");
        assert!(!elsewhere.join("where.txt").exists(), "{file}: the worker ran in the current folder");
    }
}

/// `(updates, seconds, updates per second)` of `run`'s count line: `… N updates in S s (R updates/s)…`.
fn counts(said: &str) -> (f64, f64, f64) {
    let line = said.lines().find(|l| l.contains(" updates/s)")).unwrap_or_else(|| panic!("{said}"));
    let number = |before: &str, after: &str| -> f64 {
        line.split(after).next().unwrap().rsplit(before).next().unwrap().trim().parse().unwrap()
    };
    (number(", ", " updates in "), number(" updates in ", " s ("), number(" s (", " updates/s)"))
}

#[test]
fn a_resumed_runs_update_rate_counts_only_its_own_updates() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let first = rewardmux(&["run", "--set", "train.budget.episodes=150", "--out", out.to_str().unwrap()]);
    assert!(first.status.success(), "{}", text(&first));
    let (before, _, _) = counts(&String::from_utf8_lossy(&first.stdout));
    let resumed = rewardmux(&["run", "--resume", out.to_str().unwrap(), "--set", "train.budget.episodes=153"]);
    assert!(resumed.status.success(), "{}", text(&resumed));
    let (total, seconds, rate) = counts(&String::from_utf8_lossy(&resumed.stdout));
    // The seconds are printed to 0.1 s: the rate of this invocation's updates within that rounding.
    let most = (total - before) / (seconds - 0.05).max(0.01) + 1.0;
    assert!(rate <= most, "{rate} updates/s for {} updates in {seconds} s (of {total})", total - before);
}

#[test]
fn train_run_and_eval_end_with_one_json_object_with_json() {
    let dir = tempfile::tempdir().unwrap();
    for command in ["train", "run"] {
        let out_dir = dir.path().join(command);
        let args = [command, "--json", "--set", "train.budget.episodes=60", "--out", out_dir.to_str().unwrap()];
        let out = rewardmux(&args);
        assert!(out.status.success(), "{}", text(&out));
        // stdout is the object alone: the learner's address and notes go to stderr.
        let ending: serde_json::Value =
            serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&out)));
        assert!(ending["episodes"].as_u64().unwrap() >= 60 && ending["updates_per_second"].as_f64().unwrap() > 0.0);
        assert!(
            ending["moving_average_peak"]["episode"]
                .as_u64()
                .is_some_and(|e| (50..=ending["episodes"].as_u64().unwrap()).contains(&e))
        );
        assert!(ending["returns_mean"].as_str().unwrap().starts_with("CartPole-v1: "), "{ending}");
        let eval = rewardmux(&["eval", out_dir.to_str().unwrap(), "--json"]);
        assert!(eval.status.success(), "{}", text(&eval));
        let eval: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
        assert_eq!(eval["episodes"].as_array().unwrap().len(), 10);
        assert_eq!(ending["greedy"]["mean_return"], eval["mean_return"], "{command}: the same policy, the same copy");
    }
}
