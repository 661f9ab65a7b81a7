//! What the Python worker's tests share: the worker venv's interpreter (scripts/setup.sh makes it), a
//! learner started on a config's text, and a child's whole output as text.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use super::{Proc, bin, spawn_announcing};

/// The repository's root (the manifests' module has it).
pub use super::manifests::root as repo;

pub fn python() -> Command {
    let path = repo().join(".native/worker-venv/bin/python");
    assert!(path.exists(), "{} is missing: run scripts/setup.sh", path.display());
    Command::new(path)
}

/// A learner on `config` (TOML text) with its run folder in `dir`, and `extra` flags; its URL.
pub fn learner_with(dir: &Path, config: &str, extra: &[&str]) -> (Proc, String) {
    let path = dir.join("config.toml");
    std::fs::write(&path, config).unwrap();
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--config"]).arg(&path).arg("--out").arg(dir.join("run"));
    let (child, addr) = spawn_announcing(cmd.args(extra).stderr(Stdio::null()), &["listening on "]);
    (child, format!("http://{}", addr[0]))
}

pub fn learner(dir: &Path, config: &str) -> (Proc, String) {
    learner_with(dir, config, &[])
}

/// Waits up to `limit` for `child` to exit.
pub fn finish(mut child: Proc, limit: Duration, what: &str) {
    let start = Instant::now();
    while child.0.try_wait().unwrap().is_none() {
        assert!(start.elapsed() < limit, "{what} did not finish within {limit:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// stdout then stderr.
pub fn text(output: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr))
}

/// The `env_return` column of a run folder's `episodes.csv`, read as the report reads it.
pub fn returns(run: &Path) -> Vec<f64> {
    rewardmux_learn::run_dir::read_returns(&run.join(rewardmux_learn::run_dir::EPISODES_FILE)).unwrap()
}

/// A CartPole run with Fu et al.'s signals, two copies; a test appends its `budget`.
pub const CARTPOLE: &str = "signals = \"fu-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\n\
                        hidden = [64, 64]\n[strategy]\nkind = \"select\"\n[train]\nnum_envs = 2\n";

/// The shipped Acrobot config with `budget`, to be written anywhere: its worker still starts in the
/// repository root, where its paths are (the shipped `worker_dir` is relative to configs/external/).
pub fn acrobot_config(budget: &str) -> String {
    let text = std::fs::read_to_string(repo().join("configs/external/acrobot-select.toml")).unwrap();
    let root = format!("worker_dir = {:?}", repo().canonicalize().unwrap().display().to_string());
    assert!(text.contains("worker_dir = \"../..\""), "{text}");
    text.replace("budget = { steps = 60000 }", budget).replace("worker_dir = \"../..\"", &root)
}
