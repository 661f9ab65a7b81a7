//! What the service says about itself, with real processes and sockets on loopback: `rewardmux status`
//! and `config check` without a learner, a worker's own status and health, reflection in both
//! protocol versions, the learner's and the worker's Prometheus metrics.

mod support;

use std::time::{Duration, Instant};

use support::{
    CONFIG, bin, http_get, learner, metrics_host, parse_openmetrics, runtime, serving, spawn_announcing, status,
    wait_for,
};

use rewardmux_proto::v1;

#[test]
fn status_without_a_learner_and_config_check_say_what_they_see() {
    let out = bin().args(["status", "--learner", "http://127.0.0.1:9"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && err.contains("no learner answers at http://127.0.0.1:9")
            && err.contains("rewardmux run"),
        "{err}"
    );
    // A worker with no learner keeps trying, and says what to do meanwhile.
    let mut worker = support::Proc(
        bin().args(["worker", "--learner", "http://127.0.0.1:9"]).stderr(std::process::Stdio::piped()).spawn().unwrap(),
    );
    let mut stderr = std::io::BufReader::new(worker.0.stderr.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stderr, &mut line).unwrap();
    assert!(line.contains("no learner answers at http://127.0.0.1:9") && line.contains("--learner URL"), "{line}");
    drop(worker);
    // The config a run would use, every default written out, with the command line's changes.
    let out = bin()
        .args(["config", "check", "--seed", "9", "--set", "strategy.kind=sum", "--set", "train.num_envs=3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        text.contains("seed = 9") && text.contains("num_envs = 3") && text.contains("kind = \"sum\"\nscale = 1.0"),
        "{text}"
    );
    let out = bin().args(["config", "check", "--set", "agent.learning_rate=0.1"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("unknown field `learning_rate`"));
}

#[test]
fn a_worker_serves_its_own_status_and_health() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let mut cmd = bin();
    cmd.args(["worker", "--learner", &url, "--num-envs", "1", "--listen", "127.0.0.1:0"]);
    let (_worker, addr) = spawn_announcing(&mut cmd, &["worker status on "]);
    let addr = &addr[0];
    runtime().block_on(async {
        let channel =
            tonic::transport::Endpoint::from_shared(format!("http://{addr}")).unwrap().connect().await.unwrap();
        let mut worker = v1::worker_client::WorkerClient::new(channel);
        let start = Instant::now();
        loop {
            let s = worker.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
            if s.connected && s.env_steps > 0 {
                assert!(s.worker_id >= 1);
                assert_eq!(s.skipped_nonfinite, 0, "the paper's CartPole potentials are finite");
                break;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "worker never streamed: {s:?}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(serving(&format!("http://{addr}")).await);
    });
}

/// The services `url`'s reflection lists, asked in protocol `v1` and `v1alpha` (the one Python's
/// grpcio-reflection and grpc_cli speak).
async fn reflected_services(url: &str) -> (Vec<String>, Vec<String>) {
    use tonic_reflection::pb::{v1, v1alpha};
    let channel = tonic::transport::Endpoint::from_shared(url.to_owned()).unwrap().connect().await.unwrap();
    let request = v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(v1::server_reflection_request::MessageRequest::ListServices(String::new())),
    };
    let mut client = v1::server_reflection_client::ServerReflectionClient::new(channel.clone());
    let reply = client.server_reflection_info(tokio_stream::iter(vec![request])).await.unwrap().into_inner();
    let reply = { reply }.message().await.unwrap().unwrap();
    let Some(v1::server_reflection_response::MessageResponse::ListServicesResponse(list)) = reply.message_response
    else {
        panic!("{reply:?}")
    };
    let mut current: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    let request = v1alpha::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(v1alpha::server_reflection_request::MessageRequest::ListServices(String::new())),
    };
    let mut client = v1alpha::server_reflection_client::ServerReflectionClient::new(channel);
    let reply = client.server_reflection_info(tokio_stream::iter(vec![request])).await.unwrap().into_inner();
    let reply = { reply }.message().await.unwrap().unwrap();
    let Some(v1alpha::server_reflection_response::MessageResponse::ListServicesResponse(list)) = reply.message_response
    else {
        panic!("{reply:?}")
    };
    let mut alpha: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    current.sort();
    alpha.sort();
    (current, alpha)
}

#[test]
fn reflection_in_both_versions_lists_exactly_what_each_server_serves() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let mut cmd = bin();
    cmd.args(["worker", "--learner", &url, "--listen", "127.0.0.1:0"]);
    let (_worker, lines) = spawn_announcing(&mut cmd, &["worker status on "]);
    let reflection = ["grpc.reflection.v1.ServerReflection", "grpc.reflection.v1alpha.ServerReflection"];
    runtime().block_on(async {
        for (server, own) in
            [(url.clone(), "rewardmux.v1.Learner"), (format!("http://{}", lines[0]), "rewardmux.v1.Worker")]
        {
            let mut expected: Vec<String> =
                [own, "grpc.health.v1.Health"].into_iter().chain(reflection).map(String::from).collect();
            expected.sort();
            let (current, alpha) = reflected_services(&server).await;
            assert_eq!(current, expected, "v1 at {server}");
            assert_eq!(alpha, expected, "v1alpha at {server}");
        }
    });
}

#[test]
fn learner_and_worker_metrics_scrape_and_parse() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("config-in.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let mut cmd = bin();
    cmd.args(["learner", "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.path());
    let (_learner, lines) = spawn_announcing(&mut cmd, &["listening on ", "metrics on http://"]);
    let (url, learner_metrics) = (format!("http://{}", lines[0]), metrics_host(&lines[1]));
    let mut cmd = bin();
    cmd.args(["worker", "--learner", &url, "--name", "w", "--metrics-listen", "127.0.0.1:0"]);
    let (_worker, lines) = spawn_announcing(&mut cmd, &["metrics on http://"]);
    let worker_metrics = metrics_host(&lines[0]);
    let before = runtime().block_on(wait_for(&url, Duration::from_secs(60), "updates", |s| s.updates > 300));
    let (http_status, content_type, body) = http_get(&learner_metrics, "/metrics");
    let after = runtime().block_on(status(&url));
    assert!(http_status.contains("200"), "{http_status}");
    assert!(content_type.starts_with("application/openmetrics-text"), "{content_type}");
    let m = parse_openmetrics(&body);
    // The scrape reads the state GetStatus reads: its counters lie between a status before and one after.
    for (key, low, high) in [
        ("rewardmux_env_steps_total", before.env_steps, after.env_steps),
        ("rewardmux_updates_total", before.updates, after.updates),
        ("rewardmux_episodes_total", before.episodes, after.episodes),
        ("rewardmux_weights_version", before.weights_version, after.weights_version),
    ] {
        assert!((low as f64..=high as f64).contains(&m[key]), "{key} = {} outside [{low}, {high}]", m[key]);
    }
    let (steps, updates) = (m["rewardmux_env_steps_total"], m["rewardmux_updates_total"]);
    assert!(updates > 300.0 && steps >= updates - 256.0, "{body}");
    let fill = m["rewardmux_replay_fill_ratio"];
    assert!(fill > 0.0 && fill <= 1.0 && m["rewardmux_replay_size"] <= steps);
    assert_eq!(m["rewardmux_replay_capacity"], after.replay_capacity as f64);
    assert_eq!(m["rewardmux_workers_connected"], 1.0);
    assert_eq!(m["rewardmux_rejected_batches_total"], 0.0);
    assert!(m.keys().any(|k| k.starts_with("rewardmux_policy_lag_versions{worker=\"1/w\"}")), "{body}");
    // A CartPole worker outruns the learner: its batches wait for the rate limiter.
    assert!(m["rewardmux_rate_limiter_insert_waits_total"] > 0.0, "{body}");
    assert!(m["rewardmux_rate_limiter_insert_wait_seconds_total"] > 0.0, "{body}");
    // The paper's CartPole signals, by name, with fractions that sum to one.
    let selection: Vec<(&String, &f64)> =
        m.iter().filter(|(k, _)| k.starts_with("rewardmux_selection_fraction{")).collect();
    assert_eq!(selection.len(), 2, "{body}");
    assert!((selection.iter().map(|(_, v)| **v).sum::<f64>() - 1.0).abs() < 1e-9, "{selection:?}");

    let (_, _, body) = http_get(&worker_metrics, "/metrics");
    let w = parse_openmetrics(&body);
    assert!(w["rewardmux_worker_env_steps_total"] > 0.0 && w["rewardmux_worker_connected"] == 1.0, "{body}");
    assert!(http_get(&worker_metrics, "/other").0.contains("404"));
}
