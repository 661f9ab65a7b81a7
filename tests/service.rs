//! The distributed service with real processes and real sockets on loopback: training with two
//! workers, a worker killed and replaced, the learner killed and resumed, malformed batches, run
//! folders refused, lockstep. Tokens, names and TLS are tests/service_access.rs; status, reflection
//! and metrics tests/service_status.rs.

mod support;

use std::process::Stdio;
use std::time::Duration;

use support::{CONFIG, Proc, batch, bin, learner, learner_at, runtime, spawn_announcing, status, wait_for};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use rewardmux_service::auth::as_worker;
use tonic::Code;

fn worker(url: &str, name: &str) -> Proc {
    Proc(
        bin()
            .args(["worker", "--learner", url, "--name", name, "--num-envs", "2"])
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn two_workers_train_and_the_counters_agree() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let (_a, _b) = (worker(&url, "a"), worker(&url, "b"));
    runtime().block_on(async {
        let s = wait_for(&url, Duration::from_secs(60), "updates from two workers", |s| {
            s.updates > 300 && s.workers.len() == 2 && s.workers.iter().all(|w| w.env_steps > 0)
        })
        .await;
        // Every accepted transition is counted once, at the learner and at the worker that sent it.
        assert_eq!(s.env_steps, s.workers.iter().map(|w| w.env_steps).sum::<u64>());
        assert!(s.replay_len <= s.env_steps && s.replay_len > 0);
        assert_eq!(s.rejected_batches, 0);
        assert!(s.workers.iter().all(|w| w.num_envs == 2), "{:?}", s.workers);
        assert!(s.weights_version > 1, "weights were pushed");
        assert_eq!(s.selection_fraction.len(), 2);
        assert!((s.selection_fraction.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        // The rate limiter holds about one update per transition (within its 256-transition slack).
        assert!((s.updates as f64 - s.env_steps as f64).abs() <= 256.0 + 2.0 * 256.0 + 64.0, "{s:?}");
    });
    // `rewardmux status` names each share by its signal (paper-cartpole's, in the selector's order).
    let out = bin().args(["status", "--learner", &url]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("selection pole_angle ") && text.contains(" %, cart_position "), "{text}");
}

/// libtorch's intra-op count is per thread (issue 28): the learner thread, spawned after `main` set one,
/// ran MKL's matrix products on an OpenMP team of two, whose second thread takes the learner thread's
/// name, and on two busy cores trained at 50–170 updates/s instead of ~1,500. One thread of that name
/// means no team.
#[test]
fn the_learner_thread_trains_without_an_openmp_team() {
    let dir = tempfile::tempdir().unwrap();
    let (learner, url) = learner(dir.path(), &[]);
    let _worker = worker(&url, "a");
    runtime().block_on(wait_for(&url, Duration::from_secs(60), "updates", |s| s.updates > 500));
    let names: Vec<String> = std::fs::read_dir(format!("/proc/{}/task", learner.0.id()))
        .unwrap()
        .map(|task| std::fs::read_to_string(task.unwrap().path().join("comm")).unwrap().trim().to_owned())
        .collect();
    assert_eq!(names.iter().filter(|name| *name == "learner").count(), 1, "{names:?}");
}

#[test]
fn a_killed_worker_shows_gone_and_a_new_one_joins() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let mut first = worker(&url, "first");
    runtime().block_on(async {
        wait_for(&url, Duration::from_secs(60), "the first worker streaming", |s| {
            s.workers.iter().any(|w| w.name == "first" && w.env_steps > 500)
        })
        .await;
        first.0.kill().unwrap();
        first.0.wait().unwrap();
        let s = wait_for(&url, Duration::from_secs(30), "the killed worker shown disconnected", |s| {
            s.workers.iter().any(|w| w.name == "first" && !w.connected)
        })
        .await;
        let steps_after_kill = s.env_steps;
        let _second = worker(&url, "second");
        let s = wait_for(&url, Duration::from_secs(60), "a new worker streaming", |s| {
            s.workers.iter().any(|w| w.name == "second" && w.connected && w.env_steps > 0)
        })
        .await;
        assert!(s.env_steps > steps_after_kill, "the learner goes on with the new worker");
    });
}

#[test]
fn a_killed_learner_resumes_and_workers_reconnect() {
    let dir = tempfile::tempdir().unwrap();
    let (mut learner_proc, url) = learner(dir.path(), &[]);
    let _worker = worker(&url, "w");
    let rt = runtime();
    let before =
        rt.block_on(wait_for(&url, Duration::from_secs(60), "a checkpoint's worth of updates", |s| s.updates > 700));
    learner_proc.0.kill().unwrap();
    learner_proc.0.wait().unwrap();
    let latest = std::fs::read_to_string(dir.path().join("checkpoints/latest")).unwrap();
    let saved_updates: u64 = latest.trim().parse().unwrap();
    assert!(saved_updates >= 200 && saved_updates <= before.updates + 200, "{saved_updates}");
    // Restart on the same port, so the running worker finds it again by itself.
    let port = url.rsplit(':').next().unwrap().to_owned();
    let listen = format!("127.0.0.1:{port}");
    let (_resumed, resumed_url) = learner_at(dir.path(), &listen, true, &[]);
    assert_eq!(resumed_url, url);
    let saved: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("checkpoints").join(latest.trim()).join("service.json")).unwrap(),
    )
    .unwrap();
    let saved_steps = saved["progress"]["env_steps"].as_u64().unwrap();
    let saved_version = saved["counters"]["weights_version"].as_u64().unwrap();
    rt.block_on(async {
        // The restored rate limiter may allow updates at once (and the worker may already be back), so
        // the counters are at least, not exactly, the checkpoint's.
        let s = status(&url).await;
        assert!(s.updates >= saved_updates, "updates continue from the checkpoint: {} < {saved_updates}", s.updates);
        assert!(s.env_steps >= saved_steps && saved_steps > 0, "env steps continue: {} < {saved_steps}", s.env_steps);
        // Batches admitted but still queued for the learner thread at the checkpoint (at most the
        // worker's two in flight) are counted in env_steps, not in the saved replay.
        assert!(s.replay_len + 512 >= saved_steps.min(50_000), "replay restored: {s:?}");
        assert!(s.weights_version > saved_version, "weights versions stay monotonic");
        let resumed = s.clone();
        let s = wait_for(&url, Duration::from_secs(60), "the worker to reconnect", |s| {
            s.workers.iter().any(|w| w.connected && w.env_steps > 0) && s.updates > resumed.updates
        })
        .await;
        assert!(s.env_steps > resumed.env_steps && s.weights_version > resumed.weights_version);
    });
}

#[test]
fn malformed_batches_are_rejected_with_the_right_code_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    type Breaker = fn(&mut v1::TransitionBatch);
    let cases: Vec<(&str, Breaker, Code, &str)> = vec![
        ("short obs", |b| b.obs.truncate(7), Code::InvalidArgument, "obs has 7 values"),
        ("wrong len", |b| b.len = 3, Code::InvalidArgument, "obs has 8 values, expected 12 (3 transitions)"),
        ("NaN reward", |b| b.reward[0] = f32::NAN, Code::InvalidArgument, "reward[0] = NaN"),
        ("infinite obs", |b| b.next_obs[5] = f32::INFINITY, Code::InvalidArgument, "next_obs[5] = inf"),
        ("action outside the space", |b| b.action[1] = 2.0, Code::InvalidArgument, "transition 1: bad action"),
        ("fractional action", |b| b.action[0] = 0.5, Code::InvalidArgument, "not an integer"),
        ("missing φ", |b| b.phi.clear(), Code::InvalidArgument, "phi has 0 values"),
        ("too many", |b| *b = batch(b.worker_id, 5000), Code::InvalidArgument, "exceeds the limit"),
        ("another worker's id", |b| b.worker_id = 999, Code::PermissionDenied, "may not act as worker 999"),
        ("future policy", |b| b.weights_version[1] = 99, Code::InvalidArgument, "99 is newer than any the learner has"),
        (
            "empty episode",
            |b| {
                b.terminated[1] = true;
                b.episodes.push(v1::EpisodeSummary {
                    env_return: 0.0,
                    length: 0,
                    weights_version: 1,
                    exploration: 0.0,
                    env_index: 0,
                    incomplete: false,
                })
            },
            Code::InvalidArgument,
            "episode 0 has length 0",
        ),
    ];
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let registration = client
            .register(v1::RegisterRequest { name: "probe".into(), num_envs: 1, ..Default::default() })
            .await
            .unwrap()
            .into_inner();
        let (id, secret) = (registration.worker_id, registration.worker_secret);
        for (i, (what, breaker, code, message)) in cases.iter().enumerate() {
            let mut b = batch(id, 2);
            breaker(&mut b);
            let err = match client.stream_transitions(as_worker(tokio_stream::iter(vec![b]), id, &secret)).await {
                Ok(mut acks) => acks.get_mut().message().await.expect_err(what),
                Err(e) => e,
            };
            assert_eq!(err.code(), *code, "{what}: {}", err.message());
            assert!(err.message().contains(message), "{what}: {}", err.message());
            let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
            assert_eq!((s.env_steps, s.replay_len), (0, 0), "{what}: nothing from a rejected batch enters");
            assert_eq!(s.rejected_batches, i as u64 + 1);
        }
        // The learner keeps serving: a good batch goes in.
        let good = as_worker(tokio_stream::iter(vec![batch(id, 3)]), id, &secret);
        let mut acks = client.stream_transitions(good).await.unwrap().into_inner();
        assert_eq!(acks.message().await.unwrap().unwrap().accepted, 3);
        let s = wait_for(&url, Duration::from_secs(10), "the good batch in replay", |s| s.replay_len == 3).await;
        assert_eq!(s.env_steps, 3);
    });
}

#[test]
fn a_fresh_learner_refuses_a_folder_holding_a_run() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("checkpoints")).unwrap();
    std::fs::write(dir.path().join("checkpoints/latest"), "0000000200").unwrap();
    let config = dir.path().join("config-in.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let out = bin()
        .args(["learner", "--listen", "127.0.0.1:0", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("already holds a run") && err.contains("--resume"), "{err}");
    assert_eq!(std::fs::read_to_string(dir.path().join("checkpoints/latest")).unwrap(), "0000000200", "nothing lost");
}

#[test]
fn a_resumed_learner_refuses_a_changed_config_but_a_budget() {
    // The check comes before the checkpoint is read, so a folder with the run's config.toml and a
    // `latest` pointer is enough to see it.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("checkpoints")).unwrap();
    std::fs::write(dir.path().join("checkpoints/latest"), "0000000200").unwrap();
    std::fs::write(dir.path().join("config.toml"), CONFIG).unwrap();
    let resume_with = |text: String| {
        let config = dir.path().join("config-in.toml");
        std::fs::write(&config, text).unwrap();
        let out = bin()
            .args(["learner", "--listen", "127.0.0.1:0", "--config"])
            .arg(&config)
            .arg("--resume")
            .arg(dir.path())
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let changed = CONFIG
        .replace("hidden = [32, 32]", "hidden = [32, 32]\nlr = 0.01")
        .replace("kind = \"select\"", "kind = \"select\"\nc_eps = 0.1");
    let err = resume_with(changed);
    assert!(err.contains("trained with another config") && err.contains("agent.lr, strategy.c_eps differ"), "{err}");
    // Another budget passes the check (and fails here only because the checkpoint is a stub).
    let err = resume_with(CONFIG.replace("steps = 100000000", "steps = 200000000"));
    assert!(!err.contains("another config") && err.contains("checkpoint"), "{err}");
    assert_eq!(std::fs::read_to_string(dir.path().join("config.toml")).unwrap(), CONFIG, "the run's config is kept");
}

#[test]
fn a_worker_acts_for_a_learner_whose_config_it_only_partly_knows() {
    // The learner's config carries settings the worker's code never reads (a strategy, learner-only
    // schedule, terminal potential): the learner sends the acting part only, the lean worker registers
    // with the shape of the environment it built from it, and trains the run to its budget.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("config-in.toml");
    let text = "signals = \"paper-cartpole\"\n[env]\nid = \"CartPole-v1\"\n[agent]\nkind = \"dqn\"\nhidden = [16, 16]\n\
                lr = 0.002\nbatch_size = 32\n[strategy]\nkind = \"random\"\nscale = 0.5\n[train]\nreplay_ratio = 0.5\n\
                learning_starts = 100\nbudget = { episodes = 20 }\n[potential]\nterminal = \"observed\"\n";
    std::fs::write(&config, text).unwrap();
    let run_dir = dir.path().join("run");
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--config"]).arg(&config).arg("--out").arg(&run_dir);
    let (mut learner_proc, lines) = spawn_announcing(&mut cmd, &["listening on "]);
    let url = format!("http://{}", lines[0]);
    let acting = runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        client.get_run_config(v1::RunConfigRequest {}).await.unwrap().into_inner().acting_config_toml
    });
    for learner_only in ["strategy", "random", "replay_ratio", "learning_starts", "lr", "potential", "budget"] {
        assert!(!acting.contains(learner_only), "{learner_only} sent to workers:\n{acting}");
    }
    let worker = support::lean_worker().args(["--learner", &url, "--name", "partial"]).output().unwrap();
    assert!(worker.status.success(), "{}", String::from_utf8_lossy(&worker.stderr));
    assert!(learner_proc.0.wait().unwrap().success(), "the learner stops at its budget");
    let episodes = std::fs::read_to_string(run_dir.join("episodes.csv")).unwrap();
    assert!(episodes.lines().count() > 20, "{episodes}");
    assert!(episodes.lines().next().unwrap().contains("selected_pole_angle"), "random reports its draws");
}

#[test]
fn a_lockstep_run_is_the_trainers_run_and_repeats_bit_for_bit() {
    // The in-process trainer is the distributed path with the transport swapped: with lockstep and one
    // Rust worker, `run` trains what `train` trains, update for update. Only the columns naming who
    // acted (worker 0 in process, 1 remotely) and the policy's version label differ.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("lockstep.toml");
    std::fs::write(
        &config,
        CONFIG
            .replace("[train]\n", "[train]\nseed = 3\nlockstep = true\n")
            .replace("steps = 100000000", "episodes = 40"),
    )
    .unwrap();
    let train_dir = dir.path().join("train");
    let out = bin().args(["train", "--quiet", "--config"]).arg(&config).arg("--out").arg(&train_dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let runs: Vec<_> = (0..2)
        .map(|k| {
            let run_dir = dir.path().join(format!("run{k}"));
            let out = bin()
                .args(["run", "--workers", "1", "--config"])
                .arg(&config)
                .arg("--out")
                .arg(&run_dir)
                .output()
                .unwrap();
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            run_dir
        })
        .collect();
    let read = |dir: &std::path::Path, file: &str| std::fs::read_to_string(dir.join(file)).unwrap();
    // episode,env_steps,updates,env_return,length,mean_shaping,exploration,worker,weights_version,selected_…
    let without_labels = |text: String| -> Vec<String> {
        text.lines()
            .map(|l| {
                l.split(',')
                    .enumerate()
                    .filter(|(i, _)| *i != 7 && *i != 8)
                    .map(|(_, v)| v)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    let trained = without_labels(read(&train_dir, "episodes.csv"));
    assert!(trained.len() > 40, "{trained:?}");
    assert_eq!(without_labels(read(&runs[0], "episodes.csv")), trained, "the distributed run is the trainer's");
    assert_eq!(read(&runs[0], "updates.jsonl"), read(&train_dir, "updates.jsonl"));
    assert_eq!(read(&runs[1], "episodes.csv"), read(&runs[0], "episodes.csv"), "and repeats bit for bit");
    // The same policy: `rewardmux eval` plays the same greedy episodes from either run's checkpoint.
    let eval = |dir: &std::path::Path| {
        let out = bin().args(["eval", "--episodes", "3"]).arg(dir).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        text.split(" (policy from").next().unwrap().to_owned()
    };
    let evaluated = eval(&train_dir);
    assert!(
        evaluated.contains("episode 3: return") && evaluated.contains("mean return over 3 greedy episodes"),
        "{evaluated}"
    );
    assert_eq!(eval(&runs[0]), evaluated);
}

#[test]
fn auto_resume_starts_fresh_then_continues_after_a_kill() {
    let dir = tempfile::tempdir().unwrap();
    let checkpointed = runtime().block_on(async {
        let (learner, url) = learner(dir.path(), &["--auto-resume"]);
        let _worker = worker(&url, "a");
        wait_for(&url, Duration::from_secs(60), "a checkpoint", |_| dir.path().join("checkpoints/latest").exists())
            .await;
        drop(learner);
        std::fs::read_to_string(dir.path().join("checkpoints/latest")).unwrap().trim().parse::<u64>().unwrap()
    });
    // The same command again: it continues from the checkpoint instead of refusing the folder.
    let (mut resumed, url) = learner(dir.path(), &["--auto-resume"]);
    let s = runtime().block_on(status(&url));
    assert!(s.updates >= checkpointed && checkpointed > 0, "{} < {checkpointed}", s.updates);
    // Checkpoints every 200 updates; only the newest three (the default) stay on disk.
    let _worker = worker(&url, "b");
    let checkpoints = dir.path().join("checkpoints");
    runtime().block_on(wait_for(&url, Duration::from_secs(60), "five more checkpoints", |s| {
        s.updates > checkpointed + 1000
    }));
    // Counted once the learner has stopped (its final checkpoint written and pruned): while it runs, a
    // new checkpoint stands beside the three for a moment before the oldest goes.
    assert!(bin().args(["shutdown", "--learner", &url]).output().unwrap().status.success());
    assert!(resumed.0.wait().unwrap().success());
    let finished = std::fs::read_dir(&checkpoints)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.path().is_dir() && !e.file_name().to_string_lossy().starts_with('.'))
        .count();
    assert_eq!(finished, 3, "checkpoint folders kept");
}
