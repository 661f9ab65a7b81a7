//! What the process-level tests share: the binary, children killed on drop, the address lines the
//! services print, and an HTTP scrape with an OpenMetrics parser.

#![allow(dead_code)] // Each test file uses its own part.

pub mod manifests;
pub mod python;

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;

/// A child process killed (SIGKILL) when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The `rewardmux` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rewardmux"))
}

/// The lean `rewardmux-worker` binary, built beside `rewardmux` by `cargo test --workspace` (its own
/// package's tests need it).
pub fn lean_worker() -> Command {
    let path = std::path::Path::new(env!("CARGO_BIN_EXE_rewardmux")).with_file_name("rewardmux-worker");
    assert!(path.exists(), "{} is missing: run the tests with --workspace", path.display());
    Command::new(path)
}

/// Runs the binary with `args` to completion.
pub fn rewardmux(args: &[&str]) -> Output {
    bin().args(args).output().expect("binary runs")
}

/// Spawns `cmd` and reads one stdout line per prefix (`listening on `, `metrics on http://`, …),
/// returning what follows each prefix. The rest of stdout is drained in a thread, so later output
/// never meets a closed pipe.
pub fn spawn_announcing(cmd: &mut Command, prefixes: &[&str]) -> (Proc, Vec<String>) {
    let mut child = cmd.stdout(Stdio::piped()).spawn().expect("binary runs");
    let mut reader = BufReader::new(child.stdout.take().expect("piped"));
    let child = Proc(child);
    let values = prefixes
        .iter()
        .map(|prefix| {
            let mut line = String::new();
            reader.read_line(&mut line).expect("stdout readable");
            line.trim().strip_prefix(prefix).unwrap_or_else(|| panic!("expected {prefix:?}, got {line:?}")).to_owned()
        })
        .collect();
    std::thread::spawn(move || std::io::copy(&mut reader, &mut std::io::sink()));
    (child, values)
}

/// `host:port` of a printed `http://host:port/metrics`.
pub fn metrics_host(url_rest: &str) -> String {
    url_rest.strip_suffix("/metrics").unwrap_or_else(|| panic!("not a metrics URL: {url_rest}")).to_owned()
}

/// One HTTP/1.1 GET: status line, content type, body.
pub fn http_get(addr: &str, path: &str) -> (String, String, String) {
    http_get_with(addr, path, None)
}

/// One HTTP/1.1 GET carrying `token` as a bearer token, if any: status line, content type, body.
pub fn http_get_with(addr: &str, path: &str, token: Option<&str>) -> (String, String, String) {
    let mut stream = std::net::TcpStream::connect(addr).expect("metrics port open");
    let authorization = token.map_or_else(String::new, |t| format!("Authorization: Bearer {t}\r\n"));
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {addr}\r\n{authorization}Connection: close\r\n\r\n").unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let (head, body) = response.split_once("\r\n\r\n").expect("an HTTP response");
    let status = head.lines().next().unwrap_or_default().to_owned();
    let content_type = head
        .lines()
        .find_map(|l| l.to_ascii_lowercase().strip_prefix("content-type: ").map(str::to_owned))
        .unwrap_or_default();
    (status, content_type, body.to_owned())
}

/// Parses OpenMetrics text: every sample as `name{labels}` → value, checking that each sample's family
/// was declared with `# TYPE` and `# HELP` first, that counter samples end in `_total`, and that the
/// text ends with `# EOF`.
pub fn parse_openmetrics(text: &str) -> BTreeMap<String, f64> {
    let (mut typed, mut helped) = (BTreeMap::new(), BTreeSet::new());
    let mut samples = BTreeMap::new();
    assert_eq!(text.lines().last(), Some("# EOF"), "{text}");
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (family, kind) = rest.split_once(' ').expect("# TYPE name kind");
            typed.insert(family.to_owned(), kind.to_owned());
        } else if let Some(rest) = line.strip_prefix("# HELP ") {
            helped.insert(rest.split_once(' ').expect("# HELP name text").0.to_owned());
        } else if !line.starts_with('#') {
            let (key, value) = line.rsplit_once(' ').expect("name value");
            let name = key.split('{').next().unwrap_or_default();
            let family = typed.keys().filter(|f| name.starts_with(f.as_str())).max_by_key(|f| f.len());
            let family = family.unwrap_or_else(|| panic!("{name} has no # TYPE"));
            assert!(helped.contains(family), "{family} has no # HELP");
            if typed[family] == "counter" {
                assert!(name.ends_with("_total"), "counter sample {name}");
            }
            samples.insert(key.to_owned(), value.parse::<f64>().unwrap_or_else(|_| panic!("{line}")));
        }
    }
    samples
}

/// Asks the gRPC health service at `url` about the empty service name, as a Kubernetes gRPC probe does.
pub async fn serving(url: &str) -> bool {
    use tonic_health::pb::health_check_response::ServingStatus;
    let Ok(channel) = tonic::transport::Endpoint::from_shared(url.to_owned()).unwrap().connect().await else {
        return false;
    };
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let request = tonic_health::pb::HealthCheckRequest { service: String::new() };
    health.check(request).await.is_ok_and(|r| r.into_inner().status == ServingStatus::Serving as i32)
}

/// The learner's status at `url`, asked once.
pub async fn status(url: &str) -> v1::LearnerStatus {
    let mut client = v1::learner_client::LearnerClient::connect(url.to_owned()).await.unwrap();
    client.get_status(v1::StatusRequest {}).await.unwrap().into_inner()
}

/// Polls the status until `done` holds (or fails after `limit`).
pub async fn wait_for(
    url: &str,
    limit: Duration,
    what: &str,
    done: impl Fn(&v1::LearnerStatus) -> bool,
) -> v1::LearnerStatus {
    let start = Instant::now();
    loop {
        if let Ok(mut client) = LearnerClient::connect(url.to_owned()).await
            && let Ok(s) = client.get_status(v1::StatusRequest {}).await
        {
            let s = s.into_inner();
            if done(&s) {
                return s;
            }
            assert!(start.elapsed() < limit, "timed out waiting for {what}; last status {s:?}");
        }
        assert!(start.elapsed() < limit, "timed out waiting for {what}: learner unreachable");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

/// A CartPole selection run with a budget no test reaches.
pub const CONFIG: &str = r#"
signals = "paper-cartpole"
[env]
id = "CartPole-v1"
[agent]
kind = "dqn"
hidden = [32, 32]
[strategy]
kind = "select"
[train]
budget = { steps = 100000000 }
"#;

/// Starts a fresh learner on a free loopback port; returns it and its URL.
pub fn learner(dir: &Path, extra: &[&str]) -> (Proc, String) {
    learner_at(dir, "127.0.0.1:0", false, extra)
}

/// Starts a learner on `listen` with the run folder `dir` (continued from its checkpoint when `resume`).
pub fn learner_at(dir: &Path, listen: &str, resume: bool, extra: &[&str]) -> (Proc, String) {
    let config = dir.join("config-in.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let mut cmd = bin();
    cmd.args(["learner", "--listen", listen, "--checkpoint-every", "200", "--config"]).arg(&config);
    if resume {
        cmd.arg("--resume").arg(dir);
    } else {
        cmd.arg("--out").arg(dir);
    }
    let (child, addr) = spawn_announcing(cmd.args(extra), &["listening on "]);
    (child, format!("http://{}", addr[0]))
}

/// Registers a one-copy worker named `name`, as a worker process would, with no environment shape.
pub async fn register(
    client: &mut LearnerClient<tonic::transport::Channel>,
    name: &str,
) -> Result<v1::RegisterResponse, tonic::Status> {
    let request = v1::RegisterRequest { name: name.into(), num_envs: 1, ..Default::default() };
    client.register(request).await.map(tonic::Response::into_inner)
}

/// A well-formed batch of `n` CartPole transitions (no episode ends) of worker `worker_id`.
pub fn batch(worker_id: u32, n: usize) -> v1::TransitionBatch {
    v1::TransitionBatch {
        worker_id,
        len: n as u32,
        obs: vec![0.01; 4 * n],
        action: vec![1.0; n],
        reward: vec![1.0; n],
        next_obs: vec![0.02; 4 * n],
        terminated: vec![false; n],
        truncated: vec![false; n],
        phi: vec![-0.1; 2 * n],
        next_phi: vec![-0.2; 2 * n],
        weights_version: vec![1; n],
        episodes: vec![],
        env_index: vec![0; n],
    }
}

/// The episode numbers of a run folder's `episodes.csv`, in file order.
pub fn episode_numbers(run_dir: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(run_dir.join("episodes.csv")).unwrap();
    text.lines().skip(1).map(|row| row.split(',').next().unwrap().parse().unwrap()).collect()
}

/// A loopback port free a moment ago, for a process that must listen on a port known beforehand.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}
