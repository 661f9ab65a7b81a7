//! How a run ends, with real processes on loopback: `rewardmux run` to its budget, the budget reached
//! → final checkpoint → finished weights → workers exit by themselves, a graceful SIGTERM, the
//! Checkpoint and Shutdown RPCs, `rewardmux status` into a closed pipe, and `train` and `run` stopped by
//! Ctrl-C and continued with `--resume`.

mod support;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use support::{Proc, bin, episode_numbers, spawn_announcing};

fn config(dir: &Path, budget: &str) -> std::path::PathBuf {
    let path = dir.join("config-in.toml");
    let text = format!(
        "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [16, 16]\n\
         [strategy]\nkind = \"select\"\n[train]\nnum_envs = 3\nbudget = {budget}\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn learner(dir: &Path, budget: &str, extra: &[&str]) -> (Proc, String) {
    let config = config(dir, budget);
    let run_dir = dir.join("run");
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--config"]).arg(config).arg("--out").arg(run_dir);
    let (child, addr) = spawn_announcing(cmd.args(extra), &["listening on "]);
    (child, format!("http://{}", addr[0]))
}

fn worker(url: &str) -> Proc {
    // No --num-envs: the worker steps the run config's train.num_envs copies.
    Proc(bin().args(["worker", "--learner", url]).stdout(Stdio::null()).spawn().unwrap())
}

/// Waits for `proc` to exit by itself within `limit`; its exit status.
fn exits_within(proc: &mut Proc, limit: Duration, what: &str) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = proc.0.try_wait().unwrap() {
            return status;
        }
        assert!(start.elapsed() < limit, "{what} did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

async fn client(url: &str) -> LearnerClient<tonic::transport::Channel> {
    LearnerClient::connect(url.to_owned()).await.unwrap()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

/// The latest checkpoint's `service.json`, after checking its manifest.
fn final_service_file(run_dir: &Path) -> serde_json::Value {
    let (folder, _) = rewardmux_learn::run_dir::open_checkpoint(&run_dir.join("checkpoints")).unwrap();
    serde_json::from_slice(&std::fs::read(folder.join("service.json")).unwrap()).unwrap()
}

#[test]
fn run_trains_to_its_budget_and_its_output_agrees_with_the_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (config, out) = (config(dir.path(), "{ episodes = 40 }"), dir.path().join("run"));
    let output =
        bin().args(["run", "--workers", "2", "--config"]).arg(&config).arg("--out").arg(&out).output().unwrap();
    let stdout = String::from_utf8(output.stdout).unwrap();
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.starts_with("learner at http://127.0.0.1:"), "the learner's address comes first: {stdout}");
    let counts = stdout.lines().find(|l| l.contains(" episodes, ")).expect("a line of counts");
    let said: u64 = counts.split(" episodes,").next().unwrap().trim().parse().unwrap();
    let rows = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let header = rows.lines().next().unwrap();
    assert!(header.starts_with(rewardmux_learn::run_dir::EPISODE_COLUMNS), "{header}");
    assert_eq!(rows.lines().count() as u64 - 1, said, "one row per episode the output counts");
    assert_eq!(final_service_file(&out)["progress"]["episodes"], said);
    assert!(said >= 40, "{stdout}");
    assert_eq!(said > 40, stdout.contains("of a budget of 40"), "a count past the budget says why: {stdout}");
    assert!(out.join("learning-curve.png").exists());
}

#[test]
fn run_with_a_token_in_the_environment_follows_its_learner_with_that_token() {
    // The learner and workers that `run` starts take $REWARDMUX_TOKEN from it, so the learner requires
    // it: `run`'s own client, which follows the progress, must send it too.
    let dir = tempfile::tempdir().unwrap();
    let (config, out) = (config(dir.path(), "{ episodes = 5 }"), dir.path().join("run"));
    let output = bin()
        .args(["run", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .env("REWARDMUX_TOKEN", "a-token-for-this-test")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(rewardmux_learn::run_dir::read_returns(&out.join("episodes.csv")).unwrap().len() >= 5, "{stderr}");
}

#[test]
fn at_the_budget_the_learner_checkpoints_and_its_workers_exit_by_themselves() {
    let dir = tempfile::tempdir().unwrap();
    let (mut learner, url) = learner(dir.path(), "{ steps = 3000 }", &["--checkpoint-every", "0"]);
    let mut workers = [worker(&url), worker(&url)];
    assert!(exits_within(&mut learner, Duration::from_secs(120), "the learner").success());
    for w in &mut workers {
        assert!(exits_within(w, Duration::from_secs(20), "a worker").success(), "finished, not failed");
    }
    let saved = final_service_file(&dir.path().join("run"));
    assert!(saved["progress"]["env_steps"].as_u64().unwrap() >= 3000, "{saved}");
    assert!(saved["updates"].as_u64().unwrap() > 0);
}

#[test]
fn sigterm_stops_the_learner_gracefully_with_a_final_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (mut learner, url) = learner(dir.path(), "{ steps = 100000000 }", &["--checkpoint-every", "0"]);
    let mut w = worker(&url);
    let start = Instant::now();
    let updates = rt().block_on(async {
        let mut c = client(&url).await;
        loop {
            let s = c.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
            if s.updates > 200 {
                return s.updates;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "no updates: {s:?}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let pid = learner.0.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    assert!(exits_within(&mut learner, Duration::from_secs(30), "the learner after SIGTERM").success());
    assert!(exits_within(&mut w, Duration::from_secs(20), "the worker").success(), "told the run finished");
    let saved = final_service_file(&dir.path().join("run"));
    assert!(saved["updates"].as_u64().unwrap() >= updates, "the final checkpoint is from the stop: {saved}");
}

#[test]
fn checkpoint_and_shutdown_rpcs_do_what_they_say() {
    let dir = tempfile::tempdir().unwrap();
    let (mut learner, url) = learner(dir.path(), "{ steps = 100000000 }", &["--checkpoint-every", "0"]);
    let _w = worker(&url);
    rt().block_on(async {
        let mut c = client(&url).await;
        let start = Instant::now();
        let status = loop {
            let s = c.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
            if s.updates >= 50 {
                break s;
            }
            assert!(start.elapsed() < Duration::from_secs(60));
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert_eq!(status.workers[0].num_envs, 3, "the run config's num_envs reaches the worker");
        let made = c.checkpoint(v1::CheckpointRequest {}).await.unwrap().into_inner();
        let folder = std::path::PathBuf::from(&made.path);
        rewardmux_learn::run_dir::verify_checkpoint(&folder).unwrap();
        assert_eq!(folder.file_name().unwrap().to_str().unwrap(), format!("{:010}", made.updates));
        c.shutdown(v1::ShutdownRequest {}).await.unwrap();
    });
    assert!(exits_within(&mut learner, Duration::from_secs(30), "the learner after Shutdown").success());
}

#[test]
fn a_burst_of_checkpoint_requests_between_two_updates_writes_one_checkpoint() {
    // No worker, so no update happens between the requests: before, each of them wrote replay again
    // (under a -k suffix), carried out even for callers that had given up.
    let dir = tempfile::tempdir().unwrap();
    let (mut learner, url) = learner(dir.path(), "{ steps = 100000000 }", &["--checkpoint-every", "0"]);
    rt().block_on(async {
        let c = client(&url).await;
        let mut calls = tokio::task::JoinSet::new();
        for _ in 0..20 {
            let mut c = c.clone();
            calls.spawn(async move { c.checkpoint(v1::CheckpointRequest {}).await.unwrap().into_inner().path });
        }
        let paths = calls.join_all().await;
        assert!(paths.iter().all(|p| *p == paths[0]), "{paths:?}");
        let folders = std::fs::read_dir(dir.path().join("run/checkpoints"))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().is_dir());
        assert_eq!(folders.count(), 1, "one checkpoint folder");
        c.clone().shutdown(v1::ShutdownRequest {}).await.unwrap();
    });
    assert!(exits_within(&mut learner, Duration::from_secs(30), "the learner after Shutdown").success());
}

#[test]
fn status_into_a_closed_pipe_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), "{ steps = 100000000 }", &[]);
    let mut status = bin()
        .args(["status", "--watch", "--learner", &url])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(status.stdout.take().unwrap()).read_line(&mut first).unwrap();
    assert!(first.starts_with("env steps "), "{first}");
    // The reader is gone (as with `| head -1`): the next status line meets a closed pipe.
    let output = status.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success() && !stderr.contains("panicked"), "{:?}: {stderr}", output.status);
}

#[test]
fn ddpg_with_continuous_actions_trains_over_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("pendulum.toml");
    std::fs::write(
        &config,
        "signals = \"paper-pendulum\"\n[env]\nid = \"Pendulum-v1\"\n[agent]\nkind = \"ddpg\"\nhidden = [32, 32]\n\
         [strategy]\nkind = \"select\"\n[train]\nbudget = { steps = 100000000 }\n",
    )
    .unwrap();
    let mut cmd = bin();
    // `--run-dir`, the learner's earlier name for `--out`, still works.
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--config"])
        .arg(&config)
        .arg("--run-dir")
        .arg(dir.path().join("run"));
    let (_learner, addr) = spawn_announcing(&mut cmd, &["listening on "]);
    let url = format!("http://{}", addr[0]);
    let _worker = worker(&url);
    let s = rt().block_on(async {
        let mut c = client(&url).await;
        let start = Instant::now();
        loop {
            let s = c.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
            if s.updates > 300 && s.episodes >= 1 {
                // A checkpoint flushes the run folder's rows first.
                c.checkpoint(v1::CheckpointRequest {}).await.unwrap();
                return s;
            }
            assert!(start.elapsed() < Duration::from_secs(90), "DDPG did not train over gRPC: {s:?}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    assert_eq!(s.rejected_batches, 0, "every continuous action was inside the box");
    assert!(s.td_loss.is_finite() && s.actor_loss != 0.0, "{s:?}");
    assert_eq!(s.selection_fraction.len(), 2);
    // Pendulum episodes are 200 steps (truncated, never terminated): the first has its full length.
    let rows = std::fs::read_to_string(dir.path().join("run/episodes.csv")).unwrap();
    let first = rows.lines().nth(1).unwrap();
    assert_eq!(first.split(',').nth(4), Some("200"), "{first}");
}

/// Starts `command` (train or run) on an endless budget, interrupts it with SIGINT once `episodes.csv`
/// has rows, checks that it says how to continue, and continues it with `--resume` for `more` episodes.
fn interrupt_and_resume(command: &str, more: u64) {
    let dir = tempfile::tempdir().unwrap();
    let (config, out) = (config(dir.path(), "{ episodes = 100000000 }"), dir.path().join("run"));
    let mut cmd = bin();
    cmd.args([command, "--config"]).arg(&config).arg("--out").arg(&out);
    let mut child = Proc(cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap());
    let start = Instant::now();
    while std::fs::read_to_string(out.join("episodes.csv")).map_or(0, |t| t.lines().count()) < 10 {
        assert!(start.elapsed() < Duration::from_secs(60), "{command}: no episodes");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(Command::new("kill").args(["-INT", &child.0.id().to_string()]).status().unwrap().success());
    let status = exits_within(&mut child, Duration::from_secs(30), command);
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.0.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(!status.success(), "an interrupted run is not a finished one");
    let hint = format!("continue with: rewardmux {command} --resume {}", out.display());
    assert!(stderr.contains(&hint), "{stderr}");
    let before = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let target = episode_numbers(&out).len() as u64 + more;
    // Only the budget may change on a resume: another setting is refused by name, and nothing is written.
    let refused = bin().args([command, "--resume"]).arg(&out).args(["--set", "agent.lr=0.5"]).output().unwrap();
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("agent.lr differ"));
    assert_eq!(std::fs::read_to_string(out.join("episodes.csv")).unwrap(), before);
    let budget = format!("train.budget={{ episodes = {target} }}");
    // Killed while cutting episodes.csv back to its checkpoint: the file is the old one, whole (written
    // in place, a kill there could leave it empty), and the next resume goes on from it.
    let mut killed = bin();
    killed
        .args([command, "--resume"])
        .arg(&out)
        .args(["--set", &budget])
        .env("REWARDMUX_FAILPOINT", "write-episodes.csv");
    let killed = killed.stdout(Stdio::null()).output().unwrap();
    // `train` aborts itself; `run` reports its learner process's abort.
    let stderr = String::from_utf8_lossy(&killed.stderr);
    let aborted = std::os::unix::process::ExitStatusExt::signal(&killed.status) == Some(6)
        || stderr.contains("the learner exited before it listened (signal: 6 (SIGABRT)");
    assert!(aborted, "{command}: the resume was killed at its failpoint: {:?}\n{stderr}", killed.status);
    assert_eq!(std::fs::read_to_string(out.join("episodes.csv")).unwrap(), before, "{command}");
    let output = bin().args([command, "--resume"]).arg(&out).args(["--set", &budget]).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let after = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    assert!(after.starts_with(&before), "the rows before the stop are kept as they were");
    let numbers = episode_numbers(&out);
    assert!(numbers.len() as u64 >= target, "{} episodes", numbers.len());
    assert_eq!(numbers, (1..=numbers.len() as u64).collect::<Vec<_>>(), "every episode once, in order");
    assert!(out.join("summary.json").exists(), "complete: {}", String::from_utf8_lossy(&output.stdout));
}

#[test]
fn train_stopped_by_ctrl_c_continues_with_resume() {
    interrupt_and_resume("train", 30);
}

#[test]
fn run_stopped_by_ctrl_c_continues_with_resume() {
    interrupt_and_resume("run", 30);
}

#[test]
fn a_client_holding_a_stream_open_cannot_keep_a_stopped_learner_alive() {
    use tonic_reflection::pb::v1 as reflection;
    let dir = tempfile::tempdir().unwrap();
    let (mut learner, url) = learner(dir.path(), "{ steps = 100000000 }", &[]);
    rt().block_on(async {
        // A reflection stream the client never closes: the server has no reason to end it itself.
        let channel = tonic::transport::Endpoint::from_shared(url.clone()).unwrap().connect().await.unwrap();
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let request = reflection::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(reflection::server_reflection_request::MessageRequest::ListServices(String::new())),
        };
        tx.send(request).await.unwrap();
        let mut held = reflection::server_reflection_client::ServerReflectionClient::new(channel);
        let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
        let mut replies = held.server_reflection_info(stream).await.unwrap().into_inner();
        replies.message().await.unwrap().expect("a first reply");
        client(&url).await.shutdown(v1::ShutdownRequest {}).await.unwrap();
        let waited = tokio::task::spawn_blocking(move || {
            exits_within(&mut learner, Duration::from_secs(30), "the learner with a stream held open").success()
        });
        assert!(waited.await.unwrap(), "a clean exit after its final checkpoint");
        drop((tx, replies));
    });
    assert!(dir.path().join("run/checkpoints/latest").exists());
}

#[test]
fn health_follows_the_learner_thread_so_a_stuck_one_is_not_serving() {
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path(), "{ steps = 100000000 }");
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--stall-seconds", "1", "--config"])
        .arg(config)
        .arg("--out")
        .arg(dir.path().join("run"))
        .env("REWARDMUX_FAILPOINT", "learner-stall:100");
    let (_learner, addr) = spawn_announcing(&mut cmd, &["listening on "]);
    let url = format!("http://{}", addr[0]);
    let _w = worker(&url);
    rt().block_on(async {
        assert!(support::serving(&url).await, "serving while it trains");
        let start = Instant::now();
        // The thread stops at its 100th update and never comes back; the server still answers.
        while support::serving(&url).await {
            assert!(start.elapsed() < Duration::from_secs(60), "health never noticed the stuck learner thread");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let s = client(&url).await.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(s.updates, 99, "it answers, with the updates done before it got stuck");
    });
}

#[test]
fn a_worker_without_a_learner_says_it_waits_in_plain_text_when_its_log_is_not_a_terminal() {
    let mut worker = Proc(
        support::lean_worker()
            .args(["--learner", "http://127.0.0.1:9"])
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(1500));
    worker.0.kill().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(&mut worker.0.stderr.take().unwrap(), &mut log).unwrap();
    assert!(log.contains("no learner yet (no learner answers at http://127.0.0.1:9"), "{log}");
    assert!(!log.contains("connection lost"), "it never had one: {log}");
    assert!(!log.contains('\u{1b}'), "no terminal escape codes in a pipe: {log:?}");
}

#[test]
fn status_watch_redraws_in_place_at_a_terminal_and_shows_only_the_runs_losses() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), "{ steps = 100000000 }", &[]);
    // `script` gives the command a pseudo-terminal, as a user's shell does.
    let command = format!("{} status --watch --learner {url}", env!("CARGO_BIN_EXE_rewardmux"));
    let mut watch = Proc(
        std::process::Command::new("script")
            .args(["-qfec", &command, "/dev/null"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let shown = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let mut stdout = watch.0.stdout.take().unwrap();
    std::thread::spawn({
        let shown = shown.clone();
        move || {
            let mut chunk = [0u8; 4096];
            while let Ok(n @ 1..) = std::io::Read::read(&mut stdout, &mut chunk) {
                shown.lock().unwrap().push_str(&String::from_utf8_lossy(&chunk[..n]));
            }
        }
    });
    // Each status drawn on a cleared screen: at least three within 20 s (one a second when not loaded).
    let clear = "\u{1b}[H\u{1b}[2J";
    let start = Instant::now();
    while shown.lock().unwrap().matches(clear).count() < 3 {
        assert!(start.elapsed() < Duration::from_secs(20), "{:?}", shown.lock().unwrap());
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = watch.0.kill();
    let shown = shown.lock().unwrap().clone();
    assert!(shown.contains("losses: td ") && !shown.contains(" actor ") && !shown.contains(" selector "), "{shown}");
}

#[test]
fn status_before_fifty_episodes_says_what_it_waits_for_not_nan() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), "{ steps = 100000000 }", &[]);
    let out = bin().args(["status", "--learner", &url]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("episodes 0 | moving avg after 50 episodes |"), "{text}");
    assert!(!text.contains("NaN") && !text.contains("episode -1"), "{text}");
}
