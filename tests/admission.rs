//! Nothing is decoded before it is checked, each against a real learner process on loopback: a
//! transition stream proves its worker from its metadata before any batch of it is read, a batch larger
//! than the run allows is refused before it is decoded, a TLS handshake that never ends is cut, idle
//! connections cannot hold the connection cap's slots, nor one address all of them, and a connection
//! without an RPC that passes the token check is closed 5 s after its preface.

mod support;

use std::io::Read;
use std::time::{Duration, Instant};

use support::{Proc, batch, learner, register, runtime};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use rewardmux_service::auth::{as_worker, with_worker_secret};
use tonic::Code;

fn resident_kib(proc: &Proc) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", proc.0.id())).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn a_stream_proves_its_worker_before_any_batch_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let a = register(&mut client, "a").await.unwrap();
        // Streams that send nothing: the refusal comes from the metadata alone.
        let silent = || tokio_stream::pending::<v1::TransitionBatch>();
        let forged = client.stream_transitions(as_worker(silent(), a.worker_id, "00ff")).await.unwrap_err();
        assert_eq!(forged.code(), Code::PermissionDenied, "{}", forged.message());
        let unnamed = client.stream_transitions(with_worker_secret(silent(), &a.worker_secret)).await.unwrap_err();
        assert_eq!(unnamed.code(), Code::InvalidArgument, "{}", unnamed.message());
        assert!(unnamed.message().contains("x-rewardmux-worker-id"), "{}", unnamed.message());
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!((s.rejected_batches, s.workers[0].connected), (1, false), "{s:?}");
        let mut acks = client
            .stream_transitions(as_worker(
                tokio_stream::iter(vec![batch(a.worker_id, 3)]),
                a.worker_id,
                &a.worker_secret,
            ))
            .await
            .unwrap()
            .into_inner();
        acks.message().await.unwrap().expect("its own stream is served");
    });
}

#[test]
fn a_batch_larger_than_the_run_allows_is_refused_before_it_is_decoded() {
    let dir = tempfile::tempdir().unwrap();
    let (learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let a = register(&mut client, "a").await.unwrap();
        let before = resident_kib(&learner);
        // ~13 MiB of empty episode summaries (2 wire bytes each, ~16× that decoded), on four streams.
        let mut huge = batch(a.worker_id, 4);
        huge.episodes = vec![v1::EpisodeSummary::default(); 6_500_000];
        let mut refusals = Vec::new();
        for _ in 0..4 {
            let outbound = as_worker(tokio_stream::iter(vec![huge.clone()]), a.worker_id, &a.worker_secret);
            let mut acks = client.stream_transitions(outbound).await.unwrap().into_inner();
            refusals.push(acks.message().await.expect_err("refused"));
        }
        let grown_mib = resident_kib(&learner).saturating_sub(before) / 1024;
        for refused in &refusals {
            assert_eq!(refused.code(), Code::OutOfRange, "{}", refused.message());
            assert!(refused.message().contains("limit"), "{}", refused.message());
        }
        assert!(grown_mib < 64, "the learner grew by {grown_mib} MiB before refusing");
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!((s.env_steps, s.episodes), (0, 0));
    });
}

#[test]
fn a_tls_handshake_that_never_ends_is_cut() {
    let dir = tempfile::tempdir().unwrap();
    let tls = dir.path().join("tls");
    let out = support::bin().args(["tls", "init"]).arg(&tls).args(["--name", "localhost"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cert = tls.join("server.pem").display().to_string();
    let key = tls.join("server-key.pem").display().to_string();
    let run = dir.path().join("run");
    std::fs::create_dir(&run).unwrap();
    let (_learner, url) = learner(&run, &["--tls-cert", &cert, "--tls-key", &key]);
    let addr = url.trim_start_matches("http://");
    let mut silent = std::net::TcpStream::connect(addr).unwrap();
    silent.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let start = Instant::now();
    // Not a byte of a ClientHello: the server closes the connection when its handshake time is up.
    let read = silent.read(&mut [0u8; 16]);
    let waited = start.elapsed();
    assert!(matches!(read, Ok(0)) || read.is_err() && waited < Duration::from_secs(29), "{read:?} after {waited:?}");
    assert!(waited >= Duration::from_secs(9) && waited < Duration::from_secs(20), "closed after {waited:?}");
}

#[test]
fn idle_connections_hold_the_connection_slots_only_until_the_preface_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &["--max-connections", "4"]);
    let status = || support::bin().args(["status", "--learner", &url]).output().unwrap();
    assert!(status().status.success(), "served below the cap");
    let address = url.trim_start_matches("http://");
    let mut idle: Vec<std::net::TcpStream> = (0..4).map(|_| std::net::TcpStream::connect(address).unwrap()).collect();
    // One starts the HTTP/2 preface and stops: a few bytes are not the preface.
    std::io::Write::write_all(&mut idle[0], b"PRI * HT").unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // Four silent connections hold every slot: a fifth is closed as it is accepted.
    let refused = status();
    assert!(!refused.status.success(), "{}", String::from_utf8_lossy(&refused.stdout));
    let start = Instant::now();
    for stream in &mut idle {
        stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        // The learner's own HTTP/2 settings come first; then it closes: end of stream (or a reset), not
        // the read timeout.
        let closed = loop {
            match stream.read(&mut [0u8; 256]) {
                Ok(0) => break true,
                Ok(_) => continue,
                Err(e) => break e.kind() == std::io::ErrorKind::ConnectionReset,
            }
        };
        assert!(closed, "closed by the learner after {:?}", start.elapsed());
    }
    let waited = start.elapsed();
    assert!(waited >= Duration::from_secs(8) && waited < Duration::from_secs(15), "closed after {waited:?}");
    assert!(status().status.success(), "served again once the silent ones are gone");
}

/// The HTTP/2 client preface and an empty SETTINGS frame: what any HTTP/2 client sends first.
const PREFACE_AND_SETTINGS: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00";

#[test]
fn a_flood_of_idle_http2_connections_from_one_address_leaves_room_for_another() {
    use tokio::io::AsyncWriteExt;
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let address: std::net::SocketAddr = url.trim_start_matches("http://").parse().unwrap();
    runtime().block_on(async {
        // 1,100 connections from 127.0.0.2 (another peer on loopback), each a whole HTTP/2 start, then
        // silence; more than the 1,024 of --max-connections. Those past the address's share are
        // closed as they are accepted.
        let mut flood = Vec::new();
        for _ in 0..1100 {
            let socket = tokio::net::TcpSocket::new_v4().unwrap();
            socket.bind("127.0.0.2:0".parse().unwrap()).unwrap();
            if let Ok(mut stream) = socket.connect(address).await {
                let _ = stream.write_all(PREFACE_AND_SETTINGS).await;
                flood.push(stream);
            }
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        // A worker from 127.0.0.1 registers and streams within 2 s (before: refused until keepalive
        // closed the silent ones, 44 s).
        let honest = async {
            let mut client = LearnerClient::connect(url.clone()).await.expect("a slot for another address");
            let worker = register(&mut client, "honest").await.unwrap();
            let request =
                as_worker(tokio_stream::iter([batch(worker.worker_id, 4)]), worker.worker_id, &worker.worker_secret);
            let mut acks = client.stream_transitions(request).await.unwrap().into_inner();
            acks.message().await.unwrap().expect("its batch is acked");
        };
        tokio::time::timeout(Duration::from_secs(2), honest).await.expect("served within 2 s");
        drop(flood);
    });
}

/// A unary `GetStatus` on the HTTP/2 connection `send` with bearer `token`: its response's gRPC status.
async fn status_on(send: &mut h2::client::SendRequest<bytes::Bytes>, token: &str) -> Result<String, h2::Error> {
    let request = http::Request::post("http://127.0.0.1/rewardmux.v1.Learner/GetStatus")
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .header("authorization", format!("Bearer {token}"))
        .body(())
        .unwrap();
    let (response, mut body) = send.clone().ready().await?.send_request(request, false)?;
    // An empty StatusRequest: no compression, length 0.
    body.send_data(bytes::Bytes::from_static(&[0, 0, 0, 0, 0]), true)?;
    let mut response = response.await?;
    let headers = response.headers().get("grpc-status").map(|v| v.to_str().unwrap().to_owned());
    while let Some(chunk) = response.body_mut().data().await {
        let _ = response.body_mut().flow_control().release_capacity(chunk?.len());
    }
    let trailers = response.body_mut().trailers().await?.unwrap_or_default();
    let status = trailers.get("grpc-status").map(|v| v.to_str().unwrap().to_owned());
    Ok(status.or(headers).unwrap_or_default())
}

#[test]
fn a_connection_without_an_rpc_that_passes_the_token_check_is_closed_soon_after_its_preface() {
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, "s3cret\n").unwrap();
    let (_learner, url) = learner(dir.path(), &["--token-file", token_file.to_str().unwrap()]);
    let address: std::net::SocketAddr = url.trim_start_matches("http://").parse().unwrap();
    runtime().block_on(async {
        // Three HTTP/2 connections that answer PINGs and SETTINGS (the h2 crate does): one silent, one
        // whose RPC has the wrong token, one whose RPC has the right one.
        let connect = || async {
            let (send, connection) =
                h2::client::handshake(tokio::net::TcpStream::connect(address).await.unwrap()).await.unwrap();
            let start = Instant::now();
            let closed = tokio::spawn(async move {
                let _ = connection.await;
                start.elapsed()
            });
            (send, closed)
        };
        let (_silent, silent_closed) = connect().await;
        let (mut wrong, wrong_closed) = connect().await;
        let (mut right, right_closed) = connect().await;
        assert_eq!(status_on(&mut wrong, "guess").await.unwrap(), "16", "UNAUTHENTICATED");
        assert_eq!(status_on(&mut right, "s3cret").await.unwrap(), "0", "OK");
        for (what, closed) in [("silent", silent_closed), ("wrong token", wrong_closed)] {
            let after = tokio::time::timeout(Duration::from_secs(15), closed).await.expect(what).unwrap();
            assert!(
                after >= Duration::from_secs(4) && after < Duration::from_secs(9),
                "{what}: closed after {after:?}"
            );
        }
        // Past the first RPC's deadline, the vouched-for connection still serves.
        assert!(!right_closed.is_finished(), "the connection with the right token was closed");
        assert_eq!(status_on(&mut right, "s3cret").await.unwrap(), "0", "served on the same connection");
    });
}
