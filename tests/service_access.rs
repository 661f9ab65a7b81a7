//! Who may use the service, with real processes and sockets on loopback: the bearer token (health
//! open without it), TLS with verified clients only, a self-signed CA refused with advice, names that
//! are not plain refused before they reach status or metrics.

mod support;

use std::process::Stdio;
use std::time::{Duration, Instant};

use support::{Proc, batch, bin, learner, runtime, serving, status};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use tonic::Code;

#[test]
fn a_name_that_is_not_plain_is_refused_before_it_reaches_status_or_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    // Before, this name went unescaped into a Prometheus label value and forged a series.
    let forged = "a\"} 1\nrewardmux_forged_total 1\n#";
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let refused = client
            .register(v1::RegisterRequest { name: forged.into(), num_envs: 1, ..Default::default() })
            .await
            .unwrap_err();
        assert_eq!(refused.code(), Code::InvalidArgument, "{refused:?}");
        assert!(refused.message().contains("ASCII letters, digits"), "{}", refused.message());
        assert!(status(&url).await.workers.is_empty(), "nothing registered");
    });
    // The Rust worker refuses such a name itself, before connecting, and exits with the reason.
    let out = bin().args(["worker", "--learner", &url, "--name", "two words"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("is not 1–64 ASCII letters"), "{stderr}");
}

#[test]
fn calls_without_the_token_are_unauthenticated_and_health_is_open() {
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, "s3cret\n").unwrap();
    let (_learner, url) = learner(dir.path(), &["--token-file", token_file.to_str().unwrap()]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let err = client.get_status(v1::StatusRequest {}).await.unwrap_err();
        assert_eq!(err.code(), Code::Unauthenticated);
        assert!(err.message().contains("missing bearer token"));
        let err = client
            .register(v1::RegisterRequest { name: "x".into(), num_envs: 1, ..Default::default() })
            .await
            .unwrap_err();
        assert_eq!(err.code(), Code::Unauthenticated);
        let mut wrong = tonic::Request::new(v1::StatusRequest {});
        wrong.metadata_mut().insert("authorization", "Bearer guess".parse().unwrap());
        let err = client.get_status(wrong).await.unwrap_err();
        assert_eq!((err.code(), err.message()), (Code::Unauthenticated, "wrong bearer token"));
        let mut right = tonic::Request::new(v1::StatusRequest {});
        right.metadata_mut().insert("authorization", "Bearer s3cret".parse().unwrap());
        let s = client.get_status(right).await.unwrap().into_inner();
        assert!(s.workers.is_empty(), "the rejected register changed nothing");
        assert!(serving(&url).await, "health needs no token");
        // Every other RPC, streams included, refuses a call without the token.
        let unauthenticated = |r: Result<(), tonic::Status>, what: &str| {
            assert_eq!(r.expect_err(what).code(), Code::Unauthenticated, "{what}");
        };
        let batches = tokio_stream::iter(vec![batch(1, 1)]);
        unauthenticated(client.stream_transitions(batches).await.map(drop), "StreamTransitions");
        unauthenticated(client.watch_weights(v1::WatchWeightsRequest { worker_id: 1 }).await.map(drop), "WatchWeights");
        unauthenticated(
            client.watch_status(v1::WatchStatusRequest { interval_ms: 100 }).await.map(drop),
            "WatchStatus",
        );
        unauthenticated(client.checkpoint(v1::CheckpointRequest {}).await.map(drop), "Checkpoint");
        unauthenticated(client.shutdown(v1::ShutdownRequest {}).await.map(drop), "Shutdown");
        let channel = tonic::transport::Endpoint::from_shared(url.clone()).unwrap().connect().await.unwrap();
        let mut reflection = tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient::new(channel);
        let request = tonic_reflection::pb::v1::ServerReflectionRequest {
            host: String::new(),
            message_request: Some(tonic_reflection::pb::v1::server_reflection_request::MessageRequest::ListServices(
                String::new(),
            )),
        };
        let refused = reflection.server_reflection_info(tokio_stream::iter(vec![request])).await;
        unauthenticated(refused.map(drop), "reflection");
        tokio::time::sleep(Duration::from_millis(200)).await;
        assert!(serving(&url).await, "a refused Shutdown stops nothing");
    });
}

/// `rewardmux status` at `url` with `extra` arguments: (success, stdout, stderr).
fn status_command(url: &str, extra: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let out = bin().args(["status", "--json", "--learner", url]).args(extra).output().unwrap();
    let text = |b: Vec<u8>| String::from_utf8(b).unwrap();
    (out.status.success(), text(out.stdout), text(out.stderr))
}

#[test]
fn tls_learner_serves_verified_clients_only() {
    let dir = tempfile::tempdir().unwrap();
    let tls = dir.path().join("tls");
    assert!(bin().args(["tls", "init"]).arg(&tls).output().unwrap().status.success());
    let (cert, key, ca) = (tls.join("server.pem"), tls.join("server-key.pem"), tls.join("ca.pem"));
    let (_learner, url) =
        learner(dir.path(), &["--tls-cert", cert.to_str().unwrap(), "--tls-key", key.to_str().unwrap()]);
    let port = url.rsplit(':').next().unwrap();
    let (ca_flag, ca_arg) = (std::ffi::OsStr::new("--tls-ca"), ca.as_os_str());
    for host in ["localhost", "127.0.0.1"] {
        let (ok, stdout, stderr) = status_command(&format!("https://{host}:{port}"), &[ca_flag, ca_arg]);
        assert!(ok, "{host}: {stderr}");
        let status: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert_eq!(status["env_steps"], 0);
    }
    let https = format!("https://localhost:{port}");
    // Plain HTTP/2 to a TLS port, TLS without a CA, and TLS with another CA all fail, each saying why.
    // (hyper reports this one as a protocol error or a closed connection, depending on timing.)
    let (ok, _, stderr) = status_command(&url, &[]);
    assert!(!ok && (stderr.contains("transport error") || stderr.contains("cannot connect to")), "{stderr}");
    let (ok, _, stderr) = status_command(&https, &[]);
    assert!(!ok && stderr.contains("an https:// learner needs --tls-ca"), "{stderr}");
    let other = rcgen::generate_simple_self_signed(vec!["localhost".to_owned()]).unwrap();
    let other_ca = dir.path().join("other.pem");
    std::fs::write(&other_ca, other.cert.pem()).unwrap();
    let (ok, _, stderr) = status_command(&https, &[ca_flag, other_ca.as_os_str()]);
    assert!(!ok && stderr.contains("UnknownIssuer"), "{stderr}");
    // A worker over TLS streams transitions.
    let _worker = Proc(
        bin()
            .args(["worker", "--learner", &https, "--num-envs", "1", "--tls-ca"])
            .arg(&ca)
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let start = Instant::now();
    loop {
        let (_, stdout, _) = status_command(&https, &[ca_flag, ca_arg]);
        let status: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        if status["env_steps"].as_u64().unwrap() > 0 {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "no transitions over TLS");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn a_self_signed_ca_certificate_as_the_servers_own_is_refused_with_advice() {
    // What `openssl req -x509 -subj /CN=localhost` makes: a self-signed certificate with CA:TRUE.
    let dir = tempfile::tempdir().unwrap();
    let mut params = rcgen::CertificateParams::new(vec!["localhost".to_owned()]).unwrap();
    params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = params.self_signed(&key).unwrap();
    let (cert_file, key_file) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert_file, cert.pem()).unwrap();
    std::fs::write(&key_file, key.serialize_pem()).unwrap();
    let (_learner, url) =
        learner(dir.path(), &["--tls-cert", cert_file.to_str().unwrap(), "--tls-key", key_file.to_str().unwrap()]);
    let https = format!("https://localhost:{}", url.rsplit(':').next().unwrap());
    let (ok, _, stderr) = status_command(&https, &[std::ffi::OsStr::new("--tls-ca"), cert_file.as_os_str()]);
    assert!(!ok && stderr.contains("is a CA certificate") && stderr.contains("rewardmux tls init"), "{stderr}");
}
