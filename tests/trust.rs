//! What one registered worker can no longer do to a learner (issue 18's table), each against a real
//! learner process on loopback: poison it with absurd values, falsify its episodes, stream as another
//! worker, fill its registry for ever, or stop it without the operator's token.

mod support;

use std::time::Duration;

use support::{Proc, batch, learner, runtime, wait_for};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use rewardmux_service::auth::{as_worker, with_worker_secret};
use tonic::Code;
use tonic::transport::Channel;

async fn register(client: &mut LearnerClient<Channel>, name: &str) -> v1::RegisterResponse {
    support::register(client, name).await.unwrap()
}

/// Streams `batches` as the holder of `secret`; the first refusal, or the acks' count.
async fn stream(
    client: &mut LearnerClient<Channel>,
    secret: &str,
    batches: Vec<v1::TransitionBatch>,
) -> Result<usize, tonic::Status> {
    let sent = batches.len();
    // The stream names the worker its first batch names, as a worker's own stream does.
    let id = batches.first().map_or(0, |b| b.worker_id);
    let mut acks = client.stream_transitions(as_worker(tokio_stream::iter(batches), id, secret)).await?.into_inner();
    for _ in 0..sent {
        acks.message().await?;
    }
    Ok(sent)
}

fn refused(result: Result<usize, tonic::Status>, code: Code, message: &str) {
    let status = result.expect_err(message);
    assert_eq!(status.code(), code, "{}", status.message());
    assert!(status.message().contains(message), "{} lacks {message}", status.message());
}

#[test]
fn finite_but_absurd_values_and_invented_episodes_are_refused_with_nothing_inserted() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let r = register(&mut client, "poisoner").await;
        // Reward 1e30 and every 7th observation value 1e30: before the bound, accepted, and after a few
        // thousand updates td_loss was NaN and the published weights non-finite.
        let mut absurd = batch(r.worker_id, 256);
        absurd.reward.fill(1e30);
        absurd.obs.iter_mut().step_by(7).for_each(|v| *v = 1e30);
        refused(stream(&mut client, &r.worker_secret, vec![absurd]).await, Code::InvalidArgument, "obs[0] = 1e30");
        let mut reward = batch(r.worker_id, 4);
        reward.reward[2] = -3e7;
        refused(stream(&mut client, &r.worker_secret, vec![reward]).await, Code::InvalidArgument, "reward[2] = -3e7");
        // Four transitions reporting 1,000 finished episodes: before, such a batch (of 100,000) filled
        // episodes.csv and ended the run at its budget. (100,000 no longer gets past the decoding limit:
        // tests/admission.rs.)
        let mut invented = batch(r.worker_id, 4);
        let summary = v1::EpisodeSummary {
            env_return: 500.0,
            length: 1,
            weights_version: 1,
            exploration: 0.1,
            env_index: 0,
            incomplete: false,
        };
        invented.episodes = vec![summary; 1_000];
        refused(
            stream(&mut client, &r.worker_secret, vec![invented]).await,
            Code::InvalidArgument,
            "1000 episode summaries for 0 transitions that end an episode",
        );
        // 300 one-step episodes of reward 1 claimed as returns of 500: before, accepted, and the default
        // run ended "solved". The learner counts them itself now.
        let mut solved = batch(r.worker_id, 300);
        solved.terminated.fill(true);
        solved.episodes = vec![summary; 300];
        let says = "has length 1 and return 1 by the transitions received; its summary says 1 and 500";
        refused(stream(&mut client, &r.worker_secret, vec![solved]).await, Code::InvalidArgument, says);
        // One episode of a million steps in a four-transition batch.
        let mut long = batch(r.worker_id, 4);
        long.terminated[3] = true;
        long.episodes = vec![v1::EpisodeSummary { env_return: 4.0, length: 1_000_000, ..summary }];
        refused(
            stream(&mut client, &r.worker_secret, vec![long]).await,
            Code::InvalidArgument,
            "its summary says 1000000",
        );
        // A worker from before env_index is told what to upgrade.
        let mut old = batch(r.worker_id, 4);
        old.env_index.clear();
        refused(stream(&mut client, &r.worker_secret, vec![old]).await, Code::InvalidArgument, "upgrade it");
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!((s.env_steps, s.episodes, s.replay_len, s.rejected_batches), (0, 0, 0, 6), "nothing went in");
        // The bound is the run's, and the registration says it.
        assert_eq!(r.max_abs_value, 1e6);
        // A checkpoint flushes the run folder's rows.
        client.checkpoint(v1::CheckpointRequest {}).await.unwrap();
    });
    let rows = std::fs::read_to_string(dir.path().join("episodes.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1, "only the header: {rows}");
}

#[test]
fn a_stream_cannot_act_as_another_worker() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let (a, b) = (register(&mut client, "a").await, register(&mut client, "b").await);
        // B's secret with A's id, no secret, and a stream that switches ids after its first batch.
        refused(
            stream(&mut client, &b.worker_secret, vec![batch(a.worker_id, 3)]).await,
            Code::PermissionDenied,
            "worker 1",
        );
        refused(stream(&mut client, "", vec![batch(a.worker_id, 3)]).await, Code::PermissionDenied, "worker_secret");
        let switching = vec![batch(b.worker_id, 3), batch(a.worker_id, 3)];
        refused(stream(&mut client, &b.worker_secret, switching).await, Code::PermissionDenied, "worker 1");
        let request = with_worker_secret(v1::WatchWeightsRequest { worker_id: a.worker_id }, &b.worker_secret);
        let status = client.watch_weights(request).await.map(drop).unwrap_err();
        assert_eq!(status.code(), Code::PermissionDenied, "{}", status.message());
        // Only B's own first batch went in, and it counts to B.
        let s = wait_for(&url, Duration::from_secs(10), "B's batch in replay", |s| s.replay_len == 3).await;
        let steps: Vec<(u32, u64)> = s.workers.iter().map(|w| (w.worker_id, w.env_steps)).collect();
        assert_eq!(steps, vec![(a.worker_id, 0), (b.worker_id, 3)]);
        assert_eq!(stream(&mut client, &a.worker_secret, vec![batch(a.worker_id, 2)]).await.unwrap(), 1);
    });
}

#[test]
fn the_registry_forgets_idle_workers_and_refuses_past_its_cap() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &["--max-workers", "5", "--worker-idle-seconds", "1"]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        for k in 0..5 {
            register(&mut client, &format!("w{k}")).await;
        }
        let request = v1::RegisterRequest { name: "sixth".into(), num_envs: 1, ..Default::default() };
        let status = client.register(request.clone()).await.unwrap_err();
        assert_eq!(status.code(), Code::ResourceExhausted);
        assert!(status.message().contains("already holds 5 registered workers (its --max-workers)"), "{status:?}");
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert!(s.workers.iter().all(|w| !w.connected), "registered is not connected: no stream is open");
        // None of them ever streamed: past the idle time they are forgotten and a new one fits.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let sixth = client.register(request).await.unwrap().into_inner();
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        let listed: Vec<u32> = s.workers.iter().map(|w| w.worker_id).collect();
        assert_eq!(listed, vec![sixth.worker_id]);
    });
}

#[test]
fn with_an_operator_token_a_worker_token_cannot_stop_or_checkpoint_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (worker_token, admin_token) = (dir.path().join("token"), dir.path().join("admin"));
    std::fs::write(&worker_token, "worker-s3cret\n").unwrap();
    std::fs::write(&admin_token, "operator-s3cret\n").unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    let args = ["--token-file", worker_token.to_str().unwrap(), "--admin-token-file", admin_token.to_str().unwrap()];
    let (mut learner, url) = learner(&run, &args);
    let checkpoint = |token: &std::path::Path| {
        support::rewardmux(&["checkpoint", "--learner", &url, "--token-file", token.to_str().unwrap()])
    };
    let out = checkpoint(&worker_token);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("need the operator token"), "{stderr}");
    let shutdown = |token: &str| {
        let mut request = tonic::Request::new(v1::ShutdownRequest {});
        request.metadata_mut().insert("authorization", format!("Bearer {token}").parse().unwrap());
        request
    };
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let status = client.shutdown(shutdown("worker-s3cret")).await.unwrap_err();
        assert_eq!(status.code(), Code::PermissionDenied, "{}", status.message());
        // Workers keep working with their token.
        let mut request = tonic::Request::new(v1::StatusRequest {});
        request.metadata_mut().insert("authorization", "Bearer worker-s3cret".parse().unwrap());
        client.get_status(request).await.unwrap();
        let out = checkpoint(&admin_token);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    });
    let out = support::rewardmux(&["shutdown", "--learner", &url, "--token-file", admin_token.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let exited = (0..100).any(|_| {
        std::thread::sleep(Duration::from_millis(100));
        learner.0.try_wait().unwrap().is_some()
    });
    assert!(exited, "the operator's Shutdown stops the learner");
    drop::<Proc>(learner);
}

#[test]
fn a_ca_certificate_with_a_plaintext_url_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ca = dir.path().join("ca.pem");
    std::fs::write(&ca, "not read").unwrap();
    let out = support::rewardmux(&["status", "--learner", "http://127.0.0.1:9", "--tls-ca", ca.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("is not https://: write https://HOST:PORT"), "{stderr}");
}

#[test]
fn a_learner_killed_inside_a_checkpoint_write_resumes_from_one_that_verifies() {
    // Each step of write_checkpoint really interrupted: the learner aborts (as at a power cut) inside
    // its second checkpoint, and the same command with --auto-resume continues from the first.
    for point in ["checkpoint-written", "checkpoint-renamed", "checkpoint-pointer-written"] {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("config-in.toml");
        std::fs::write(&config, support::CONFIG).unwrap();
        let start = |failpoint: Option<&str>| {
            let mut cmd = support::bin();
            cmd.args(["learner", "--listen", "127.0.0.1:0", "--checkpoint-every", "200", "--auto-resume"])
                .arg("--config")
                .arg(&config)
                .arg("--out")
                .arg(dir.path());
            match failpoint {
                Some(f) => cmd.env("REWARDMUX_FAILPOINT", format!("{f}:2")),
                None => cmd.env_remove("REWARDMUX_FAILPOINT"),
            };
            let (child, addr) = support::spawn_announcing(&mut cmd, &["listening on "]);
            (child, format!("http://{}", addr[0]))
        };
        let (mut learner, url) = start(Some(point));
        let _worker = worker(&url);
        let aborted = (0..600).find_map(|_| {
            std::thread::sleep(Duration::from_millis(100));
            learner.0.try_wait().unwrap()
        });
        assert!(aborted.is_some_and(|s| !s.success()), "{point}: the learner aborted at its failpoint");
        let first = std::fs::read_to_string(dir.path().join("checkpoints/latest")).unwrap();
        assert_eq!(first.trim(), "0000000200", "{point}: latest still names the first checkpoint");
        let (_learner, url) = start(None);
        let s = runtime().block_on(wait_for(&url, Duration::from_secs(90), "resumed", |s| s.updates >= 200));
        assert!(s.env_steps > 0, "{point}: resumed with the first checkpoint's progress");
        let _worker = worker(&url);
        runtime().block_on(wait_for(&url, Duration::from_secs(60), "training on", |s| s.updates > 600));
    }
}

#[test]
fn a_first_checkpoint_the_pointer_does_not_name_yet_is_resumed_not_started_over() {
    // Killed after the first checkpoint's folder was renamed into place, before `latest` was written.
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("config-in.toml");
    std::fs::write(&config, support::CONFIG).unwrap();
    let start = |failpoint: Option<&str>| {
        let mut cmd = support::bin();
        cmd.args(["learner", "--listen", "127.0.0.1:0", "--checkpoint-every", "200", "--auto-resume", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(dir.path());
        match failpoint {
            Some(f) => cmd.env("REWARDMUX_FAILPOINT", f),
            None => cmd.env_remove("REWARDMUX_FAILPOINT"),
        };
        let (child, addr) = support::spawn_announcing(&mut cmd, &["listening on "]);
        (child, format!("http://{}", addr[0]))
    };
    let (mut learner, url) = start(Some("checkpoint-pointer-written:1"));
    let worker_first = worker(&url);
    let aborted = (0..600).find_map(|_| {
        std::thread::sleep(Duration::from_millis(100));
        learner.0.try_wait().unwrap()
    });
    assert!(aborted.is_some_and(|s| !s.success()), "the learner aborted at its failpoint");
    drop(worker_first);
    assert!(!dir.path().join("checkpoints/latest").exists(), "no pointer was written");
    let rows_before = support::episode_numbers(dir.path()).len();
    let (_learner, url) = start(None);
    let s = runtime().block_on(wait_for(&url, Duration::from_secs(30), "status", |_| true));
    // At least the checkpoint's 200: the restored replay and rate limiter let it sample on by itself
    // (a run started over has no replay and stays at 0).
    assert!(s.updates >= 200, "resumed from the unnamed first checkpoint, not started over: {s:?}");
    let rows_after = support::episode_numbers(dir.path()).len();
    assert!(rows_after > 0 && rows_after <= rows_before, "cut back to the checkpoint, not emptied: {rows_after}");
}

fn worker(url: &str) -> Proc {
    let args = ["worker", "--learner", url, "--num-envs", "2"];
    Proc(
        support::bin()
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    )
}

#[test]
fn tls_init_writes_private_keys_0600_exclusively_with_a_stated_lifetime() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let tls = dir.path().join("tls");
    let out = support::bin().args(["tls", "init", "--days", "30"]).arg(&tls).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mode = |file: &str| std::fs::metadata(tls.join(file)).unwrap().permissions().mode() & 0o777;
    assert_eq!((mode("ca-key.pem"), mode("server-key.pem")), (0o600, 0o600));
    assert_eq!((mode("ca.pem"), mode("server.pem")), (0o644, 0o644));
    // 30 days from now, by openssl's reading of the certificate.
    let valid_in = |days: u32| {
        let seconds = (days * 86_400).to_string();
        let args = ["x509", "-noout", "-checkend", &seconds, "-in"];
        std::process::Command::new("openssl").args(args).arg(tls.join("server.pem")).status().unwrap().success()
    };
    assert!(valid_in(29) && !valid_in(31), "valid for 29 more days, not for 31");
    // A symlink planted where a key goes is refused, and what it points at stays as it was.
    let planted = dir.path().join("planted");
    std::fs::create_dir(&planted).unwrap();
    let victim = dir.path().join("victim");
    std::fs::write(&victim, "keep me").unwrap();
    std::os::unix::fs::symlink(&victim, planted.join("ca-key.pem")).unwrap();
    let out = support::bin().args(["tls", "init"]).arg(&planted).output().unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me");
}

/// A learner on `dir` with `REWARDMUX_FAILPOINT=failpoint` and a worker: waits until health says
/// NOT_SERVING while the learner still answers, then for the learner to exit; its status and stderr, and
/// the worker (still running: the run was not announced finished).
fn learner_failing_at(dir: &std::path::Path, failpoint: &str) -> (std::process::ExitStatus, String, Proc) {
    let config = dir.join("config-in.toml");
    std::fs::write(&config, support::CONFIG).unwrap();
    let mut cmd = support::bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--checkpoint-every", "0", "--auto-resume", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir)
        .env("REWARDMUX_FAILPOINT", failpoint)
        .stderr(std::process::Stdio::piped());
    let (mut learner, addr) = support::spawn_announcing(&mut cmd, &["listening on "]);
    let url = format!("http://{}", addr[0]);
    let worker = worker(&url);
    let not_serving = runtime().block_on(async {
        use tonic_health::pb::health_check_response::ServingStatus;
        let channel = tonic::transport::Endpoint::from_shared(url.clone()).unwrap().connect().await.unwrap();
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        for _ in 0..300 {
            // An answer that says NOT_SERVING, not a connection that fails once the learner is gone.
            let request = tonic_health::pb::HealthCheckRequest { service: String::new() };
            match health.check(request).await {
                Ok(r) if r.get_ref().status == ServingStatus::NotServing as i32 => return true,
                Ok(_) => tokio::time::sleep(Duration::from_millis(20)).await,
                Err(e) => panic!("the learner stopped answering before health said NOT_SERVING: {e}"),
            }
        }
        false
    });
    assert!(not_serving, "{failpoint}: health turns NOT_SERVING while the failed learner still answers");
    let status = learner.0.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut learner.0.stderr.take().unwrap(), &mut stderr).unwrap();
    (status, stderr, worker)
}

#[test]
fn a_learner_thread_error_is_a_failure_not_a_finished_run() {
    // Before, an error of the learner thread (here the 20th episode row's write fails, as with a full
    // disk) published `finished` and exited 0: the workers stopped and the run looked complete.
    let dir = tempfile::tempdir().unwrap();
    let (status, stderr, mut worker) = learner_failing_at(dir.path(), "run-rows:20");
    assert!(!status.success() && stderr.contains("failpoint run-rows"), "{status:?}\n{stderr}");
    std::thread::sleep(Duration::from_millis(500));
    assert!(worker.0.try_wait().unwrap().is_none(), "the worker was not told the run finished: it waits to retry");
}

#[test]
fn a_learner_thread_panic_turns_health_not_serving_checkpoints_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let (status, stderr, worker) = learner_failing_at(dir.path(), "learner-update:300");
    assert!(!status.success() && stderr.contains("panicked (failpoint learner-update)"), "{status:?}\n{stderr}");
    // The final checkpoint holds the 299 complete updates; the same command resumes from it. (The
    // worker goes first: the resumed learner may get the old port back, and the worker would train it.
    // Another test's worker could still find it, so the resumed count is a lower bound.)
    drop(worker);
    let latest = std::fs::read_to_string(dir.path().join("checkpoints/latest")).unwrap();
    assert_eq!(latest.trim(), "0000000299");
    // It says it was written after a failure, and which (a resume logs it).
    let service = std::fs::read_to_string(dir.path().join("checkpoints/0000000299/service.json")).unwrap();
    assert!(
        service.contains(r#""written_after_failure":"the learner thread panicked (failpoint learner-update)"#),
        "{service}"
    );
    let (_learner, url) = support::learner_at(dir.path(), "127.0.0.1:0", true, &[]);
    let s = runtime().block_on(wait_for(&url, Duration::from_secs(90), "resumed", |s| s.updates >= 299));
    assert!(s.env_steps > 0);
}

#[test]
fn status_watchers_are_capped_and_a_freed_place_is_served() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let watch = v1::WatchStatusRequest { interval_ms: 50 };
        let mut watchers = Vec::new();
        for _ in 0..rewardmux_learner::snapshot::MAX_STATUS_WATCHERS {
            let mut stream = client.watch_status(watch).await.unwrap().into_inner();
            stream.message().await.unwrap().expect("a first status");
            watchers.push(stream);
        }
        let refused = client.watch_status(watch).await.map(drop).unwrap_err();
        assert_eq!(refused.code(), Code::ResourceExhausted, "{}", refused.message());
        assert!(refused.message().contains("poll GetStatus"), "{}", refused.message());
        client.get_status(v1::StatusRequest {}).await.expect("polling is still served");
        drop(watchers.pop());
        // The learner notices the closed stream at its next tick.
        let start = std::time::Instant::now();
        while client.watch_status(watch).await.is_err() {
            assert!(start.elapsed() < Duration::from_secs(5), "the freed place was not served");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

#[test]
fn a_learner_others_can_reach_needs_an_operator_token_and_its_metrics_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let config = support::manifests::root().join("configs/default.toml");
    let refused = |extra: &[&str], says: &str| {
        let mut cmd = support::bin();
        cmd.arg("learner").arg("--config").arg(&config).arg("--out").arg(dir.path().join("run"));
        let out = cmd.args(extra).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(says), "{extra:?}: {stderr}");
        assert!(!dir.path().join("run").exists(), "{extra:?}: a refused start leaves no run folder");
    };
    refused(&["--listen", "0.0.0.0:0"], "any worker could call Shutdown");
    let loopback_grpc = ["--listen", "127.0.0.1:0", "--metrics-listen"];
    refused(&[&loopback_grpc[..], &["0.0.0.0:0"]].concat(), "/metrics on 0.0.0.0:0 without a token");
    // Said in words, it serves.
    let mut cmd = support::bin();
    cmd.args(["learner", "--listen", "0.0.0.0:0", "--any-worker-may-stop-the-run", "--config"]).arg(&config);
    let (_learner, lines) = support::spawn_announcing(cmd.arg("--out").arg(dir.path().join("run")), &["listening on "]);
    assert!(lines[0].starts_with("0.0.0.0:"), "{lines:?}");
}
