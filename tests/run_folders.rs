//! Run folders that survive what happens to them, each against real learner processes: a second
//! learner on a folder in use is refused before it changes anything, and a checkpoint that verifies but
//! does not load is passed over instead of failing every restart.

mod support;

use std::path::Path;
use std::process::Stdio;

use support::{CONFIG, bin, runtime, spawn_announcing};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;

/// A learner on `dir` with `extra` flags, its stderr in `dir/../NAME.log`: the process, its URL and the log.
fn learner_logged(dir: &Path, name: &str, extra: &[&str]) -> (support::Proc, String, std::path::PathBuf) {
    let config = dir.with_extension("toml");
    std::fs::write(&config, CONFIG).unwrap();
    let log = dir.with_file_name(format!("{name}.log"));
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--config"]).arg(&config).arg("--out").arg(dir).args(extra);
    cmd.stderr(std::fs::File::create(&log).unwrap());
    let (child, addr) = spawn_announcing(&mut cmd, &["listening on "]);
    (child, format!("http://{}", addr[0]), log)
}

fn checkpoint(url: &str) -> String {
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.to_owned()).await.unwrap();
        client.checkpoint(v1::CheckpointRequest {}).await.unwrap().into_inner().path
    })
}

#[test]
fn a_second_learner_on_a_folder_in_use_is_refused_and_changes_nothing() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let (first, url, _) = learner_logged(&dir, "first", &[]);
    checkpoint(&url);
    let rows = std::fs::read(dir.join("episodes.csv")).unwrap();
    let listing = |d: &Path| {
        let mut names: Vec<String> = std::fs::read_dir(d.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        names
    };
    let before = listing(&dir);
    for extra in [&[][..], &["--auto-resume"][..]] {
        let config = dir.with_extension("toml");
        let out = bin()
            .args(["learner", "--listen", "127.0.0.1:0", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&dir)
            .args(extra)
            .stdout(Stdio::null())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?}: {stderr}");
        assert!(stderr.contains(&format!("in use by process {}", first.0.id())), "{extra:?}: {stderr}");
    }
    assert_eq!(std::fs::read(dir.join("episodes.csv")).unwrap(), rows, "the rows are untouched");
    assert_eq!(listing(&dir), before, "and the checkpoints");
    // A killed holder leaves no stale lock: the kernel releases it with the process.
    drop(first);
    let (_again, url, _) = learner_logged(&dir, "again", &["--auto-resume"]);
    checkpoint(&url);
}

#[test]
fn a_checkpoint_that_verifies_but_does_not_load_is_passed_over_on_auto_resume() {
    let root = tempfile::tempdir().unwrap();
    let (run, other) = (root.path().join("run"), root.path().join("other"));
    let (learner, url, _) = learner_logged(&run, "run", &[]);
    let own = checkpoint(&url);
    drop(learner);
    // A whole, checksummed checkpoint of networks of another width, newest and named by `latest`.
    let (learner, url, _) = learner_logged(&other, "other", &["--set", "agent.hidden=[16]"]);
    let foreign = checkpoint(&url);
    drop(learner);
    let copied = run.join("checkpoints/9999999999");
    let copy = std::process::Command::new("cp").arg("-r").arg(&foreign).arg(&copied).status().unwrap();
    assert!(copy.success());
    std::fs::write(run.join("checkpoints/latest"), "9999999999").unwrap();

    let (_resumed, url, log) = learner_logged(&run, "resumed", &["--auto-resume"]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url).await.unwrap();
        client.get_status(v1::StatusRequest {}).await.expect("the learner serves");
    });
    let log = std::fs::read_to_string(log).unwrap();
    assert!(log.contains("9999999999 does not load"), "{log}");
    let own_name = Path::new(&own).file_name().unwrap().to_string_lossy().into_owned();
    assert!(log.contains(&format!("resuming from {}", run.join("checkpoints").join(&own_name).display())), "{log}");
}

#[test]
fn a_learner_killed_at_random_points_of_checkpointing_and_resuming_loses_only_what_was_in_flight() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    // Pseudo-random kill points from a fixed generator: other points each round, the same ones each run.
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next_delay = || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        std::time::Duration::from_millis(200 + (state >> 33) % 1500)
    };
    let mut resumed_from = Vec::new();
    for round in 0..8 {
        // A checkpoint every 20 updates: most kills land in or near one, some in a resume's cut-back.
        let flags = ["--auto-resume", "--checkpoint-every", "20"];
        let (learner, url, _) = learner_logged(&dir, &format!("round-{round}"), &flags);
        let _worker =
            support::Proc(support::lean_worker().args(["--learner", &url]).stderr(Stdio::null()).spawn().unwrap());
        let started = runtime().block_on(async {
            let mut client = LearnerClient::connect(url.clone()).await.unwrap();
            client.get_status(v1::StatusRequest {}).await.unwrap().into_inner().episodes
        });
        resumed_from.push(started);
        std::thread::sleep(next_delay());
        drop(learner); // SIGKILL
    }
    let (_learner, url, _) = learner_logged(&dir, "last", &["--auto-resume"]);
    let episodes = runtime().block_on(async {
        let mut client = LearnerClient::connect(url).await.unwrap();
        client.get_status(v1::StatusRequest {}).await.unwrap().into_inner().episodes
    });
    assert!(resumed_from.windows(2).all(|w| w[0] <= w[1]), "no resume went back: {resumed_from:?}");
    assert!(episodes >= *resumed_from.last().unwrap() && episodes > 0, "{episodes} after {resumed_from:?}");
    eprintln!("each round resumed at episode {resumed_from:?}; the last at {episodes}");
    // Every episode the checkpoint counts is in episodes.csv once, in order; nothing after it.
    let numbers = support::episode_numbers(&dir);
    assert_eq!(numbers, (1..=episodes).collect::<Vec<_>>(), "resumed from {resumed_from:?}");
}

#[test]
fn a_lockstep_learner_checkpoints_between_batches_never_among_a_batchs_updates() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    // Batches of 3 steps at 2 updates per step pay 6 updates each; a checkpoint falls due every 5.
    let config = dir.with_extension("toml");
    let text = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [8]\nreplay_capacity = 1000\n\
                [strategy]\nkind = \"select\"\nhidden = [8]\n[train]\nnum_envs = 3\nlockstep = true\nreplay_ratio = 2.0\n\
                budget = { steps = 450 }\n";
    std::fs::write(&config, text).unwrap();
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--checkpoint-every", "5", "--keep-checkpoints", "0", "--config"]);
    let (mut learner, addr) = spawn_announcing(cmd.arg(&config).arg("--out").arg(&dir), &["listening on "]);
    let url = format!("http://{}", addr[0]);
    let _worker =
        support::Proc(support::lean_worker().args(["--learner", &url]).stderr(Stdio::null()).spawn().unwrap());
    assert!(learner.0.wait().unwrap().success());
    let mut checked = 0;
    for entry in std::fs::read_dir(dir.join("checkpoints")).unwrap().map(|e| e.unwrap().path()) {
        let Ok(text) = std::fs::read_to_string(entry.join("service.json")) else { continue };
        let file: serde_json::Value = serde_json::from_str(&text).unwrap();
        let (updates, samples) = (&file["updates"], &file["limiter"]["samples"]);
        // The table counts a batch's updates when its steps pay for them: equal only between batches.
        assert_eq!(updates, samples, "{}: {text}", entry.display());
        checked += 1;
    }
    assert!(checked > 20, "{checked} checkpoints");
}
