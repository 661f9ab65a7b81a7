//! Registrations that come and go, each against a real learner process on loopback: a slot is held by
//! sending transitions, not by holding a stream open; a worker that comes back keeps its slot; one that
//! stops gives it back; one address holds only its share; a registration has one stream; a learner
//! that stops answering does not hold a worker for good; one cannot ask for more environment copies
//! than a process steps; a crash-looping worker does not use up its address's slots.

mod support;

use std::time::Duration;

use support::{Proc, batch, learner, register, runtime, wait_for};

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use rewardmux_service::auth::{as_worker, with_worker_secret};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use tonic::transport::Channel;

/// A transition stream of `worker` left open after its first batch of `n` transitions was acked: the
/// sender keeps it open, the acks say how it ends.
async fn open_stream(
    client: &mut LearnerClient<Channel>,
    worker: &v1::RegisterResponse,
    n: usize,
) -> (mpsc::Sender<v1::TransitionBatch>, tonic::Streaming<v1::BatchAck>) {
    let (tx, rx) = mpsc::channel(1);
    tx.send(batch(worker.worker_id, n)).await.unwrap();
    let request = as_worker(ReceiverStream::new(rx), worker.worker_id, &worker.worker_secret);
    let mut acks = client.stream_transitions(request).await.unwrap().into_inner();
    acks.message().await.unwrap().expect("the first batch is acked");
    (tx, acks)
}

async fn ended_with(acks: &mut tonic::Streaming<v1::BatchAck>) -> tonic::Status {
    let next = tokio::time::timeout(Duration::from_secs(10), acks.message()).await.expect("the stream ends");
    next.expect_err("the learner ended the stream")
}

fn listed(s: &v1::LearnerStatus) -> Vec<(u32, String)> {
    s.workers.iter().map(|w| (w.worker_id, w.name.clone())).collect()
}

#[test]
fn a_stream_that_sends_no_transitions_holds_no_slot_past_the_idle_time() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &["--max-workers", "2", "--worker-idle-seconds", "1"]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        // Both slots held by registrations that keep a stream open after one empty batch.
        let (a, b) = (register(&mut client, "a").await.unwrap(), register(&mut client, "b").await.unwrap());
        let (_hold_a, mut acks_a) = open_stream(&mut client, &a, 0).await;
        let (_hold_b, _acks_b) = open_stream(&mut client, &b, 0).await;
        let full = register(&mut client, "honest").await.unwrap_err();
        assert_eq!(full.code(), Code::ResourceExhausted, "{}", full.message());
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let honest = register(&mut client, "honest").await.expect("the idle holders are forgotten");
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(listed(&s), vec![(honest.worker_id, "honest".into())]);
        let ended = ended_with(&mut acks_a).await;
        assert_eq!(ended.code(), Code::Aborted, "{}", ended.message());
        assert!(ended.message().contains("idle time"), "{}", ended.message());
    });
}

#[test]
fn a_worker_that_comes_back_keeps_its_slot_and_one_that_stops_gives_it_back() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &["--max-workers", "1"]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let first = register(&mut client, "w").await.unwrap();
        let (_hold, mut acks) = open_stream(&mut client, &first, 5).await;
        // Back with its id and secret: the same slot, a new session with a seed of its own; its old
        // stream is ended. Before, this took a second slot (refused here: one is all there is).
        let request = v1::RegisterRequest {
            name: "w-again".into(),
            num_envs: 1,
            worker_id: first.worker_id,
            ..Default::default()
        };
        let again = client.register(with_worker_secret(request.clone(), &first.worker_secret)).await.unwrap();
        let again = again.into_inner();
        assert_eq!((again.worker_id, again.session, &again.worker_secret), (first.worker_id, 2, &first.worker_secret));
        assert_ne!(again.seed, first.seed, "a session does not act out the one before");
        assert_eq!(ended_with(&mut acks).await.code(), Code::Aborted);
        let s = wait_for(&url, Duration::from_secs(10), "the batch counted", |s| s.env_steps == 5).await;
        assert_eq!(listed(&s), vec![(first.worker_id, "w-again".into())]);
        assert_eq!(s.workers[0].env_steps, 5, "its counts stay with the slot");
        // Another's secret with its id proves nothing: a new registration, refused as the slot is held.
        let forged = client.register(with_worker_secret(request, "00ff")).await.unwrap_err();
        assert_eq!(forged.code(), Code::ResourceExhausted, "{}", forged.message());
        let deregister = v1::DeregisterRequest { worker_id: first.worker_id };
        let denied = client.deregister(with_worker_secret(deregister, "00ff")).await.unwrap_err();
        assert_eq!(denied.code(), Code::PermissionDenied);
        client.deregister(with_worker_secret(deregister, &first.worker_secret)).await.unwrap();
        let next = register(&mut client, "next").await.expect("the slot given back is free at once");
        assert_ne!(next.worker_id, first.worker_id);
    });
}

#[test]
fn one_address_holds_only_its_share_and_a_registration_has_one_stream() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &["--max-workers-per-peer", "2"]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        let a = register(&mut client, "a").await.unwrap();
        register(&mut client, "b").await.unwrap();
        let refused = register(&mut client, "c").await.unwrap_err();
        assert_eq!(refused.code(), Code::ResourceExhausted);
        assert!(refused.message().contains("127.0.0.1 already holds 2"), "{}", refused.message());
        let (_old_tx, mut old) = open_stream(&mut client, &a, 3).await;
        let (new_tx, mut new) = open_stream(&mut client, &a, 4).await;
        let ended = ended_with(&mut old).await;
        assert_eq!(ended.code(), Code::Aborted, "{}", ended.message());
        assert!(ended.message().contains("newer one"), "{}", ended.message());
        new_tx.send(batch(a.worker_id, 2)).await.unwrap();
        new.message().await.unwrap().expect("the newer stream goes on");
        wait_for(&url, Duration::from_secs(10), "every accepted batch inserted", |s| s.env_steps == 9).await;
    });
}

#[test]
fn a_worker_process_that_is_stopped_deregisters() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let mut worker = Proc(
        support::lean_worker()
            .args(["--learner", &url, "--name", "leaving"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    runtime().block_on(async {
        let acting = |s: &v1::LearnerStatus| s.workers.iter().any(|w| w.name == "leaving" && w.env_steps > 0);
        wait_for(&url, Duration::from_secs(60), "the worker acting", acting).await;
        let pid = worker.0.id().to_string();
        assert!(std::process::Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
        let exited = tokio::task::spawn_blocking(move || worker.0.wait().unwrap()).await.unwrap();
        assert!(exited.success(), "{exited:?}");
        // Gone at once, not after the idle time.
        let s = LearnerClient::connect(url.clone()).await.unwrap().get_status(v1::StatusRequest {}).await;
        let s = s.unwrap().into_inner();
        assert!(s.workers.is_empty(), "{:?}", s.workers);
    });
}

#[test]
fn a_worker_whose_batch_is_refused_retries_once_with_a_fresh_session_and_keeps_its_slot() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    let log = dir.path().join("worker.log");
    let _worker = Proc(
        support::lean_worker()
            .args(["--learner", &url, "--name", "refused-once"])
            .env("REWARDMUX_FAILPOINT", "worker-invalid-batch:3")
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap(),
    );
    runtime().block_on(async {
        // Before, the refusal of its third batch ended the worker; now it comes back and trains on.
        let trained = |s: &v1::LearnerStatus| s.rejected_batches == 1 && s.env_steps > 2000;
        let s = wait_for(&url, Duration::from_secs(60), "training on after one refused batch", trained).await;
        assert_eq!(s.workers.len(), 1, "the same slot: {:?}", s.workers);
        assert!(s.workers[0].connected, "{:?}", s.workers);
    });
    let log = std::fs::read_to_string(log).unwrap();
    assert!(log.contains("retrying once with a fresh session"), "{log}");
}

#[test]
fn a_learner_that_never_answers_is_given_up_after_the_join_deadline_and_tried_again() {
    // A peer that accepts connections and answers nothing, as a learner whose server hung would.
    let silent = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}", silent.local_addr().unwrap());
    let accepted = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let _accepting = std::thread::spawn({
        let accepted = accepted.clone();
        move || {
            for stream in silent.incoming() {
                accepted.lock().unwrap().push((std::time::Instant::now(), stream.unwrap()));
            }
        }
    });
    let log = tempfile::NamedTempFile::new().unwrap();
    let _worker = Proc(
        support::lean_worker()
            .args(["--learner", &url])
            .stdout(std::process::Stdio::null())
            .stderr(log.reopen().unwrap())
            .spawn()
            .unwrap(),
    );
    let start = std::time::Instant::now();
    while accepted.lock().unwrap().len() < 2 {
        assert!(start.elapsed() < Duration::from_secs(60), "no second connection: the worker still waits");
        std::thread::sleep(Duration::from_millis(100));
    }
    let times: Vec<_> = accepted.lock().unwrap().iter().map(|(at, _)| *at).collect();
    let waited = times[1] - times[0];
    assert!(waited >= Duration::from_secs(29) && waited < Duration::from_secs(40), "gave up after {waited:?}");
    let said = std::fs::read_to_string(log.path()).unwrap();
    assert!(said.contains("the learner did not answer GetRunConfig within 30 s"), "{said}");
}

#[test]
fn a_registration_asking_for_more_environment_copies_than_a_process_steps_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url).await.unwrap();
        // Before: the learner allocated an episode in progress for each of 4e9 copies and aborted.
        let request = v1::RegisterRequest { name: "greedy".into(), num_envs: u32::MAX, ..Default::default() };
        let status = client.register(request).await.unwrap_err();
        assert_eq!(status.code(), Code::InvalidArgument, "{status:?}");
        assert!(status.message().contains("num_envs 4294967295 is above 4096"), "{status:?}");
        register(&mut client, "fair").await.unwrap();
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        assert_eq!(s.workers.iter().map(|w| w.name.as_str()).collect::<Vec<_>>(), ["fair"]);
    });
}

#[test]
fn a_crash_looping_worker_does_not_use_up_its_addresss_registrations() {
    let dir = tempfile::tempdir().unwrap();
    let (_learner, url) = learner(dir.path(), &[]);
    runtime().block_on(async {
        let mut client = LearnerClient::connect(url.clone()).await.unwrap();
        // 300 crash-restarts of one name: each registers, streams one batch and is gone without
        // deregistering. Before, the 65th was refused for its address until the idle time (120 s).
        for restart in 0..300 {
            let worker = register(&mut client, "crashing").await.unwrap_or_else(|e| panic!("restart {restart}: {e}"));
            let (tx, mut acks) = open_stream(&mut client, &worker, 1).await;
            drop(tx);
            assert!(acks.message().await.unwrap().is_none(), "the stream ends with its worker");
        }
        let again = register(&mut client, "crashing").await.expect("the crashing worker registers at once");
        let other = register(&mut client, "other").await.expect("and another beside it");
        let s = client.get_status(v1::StatusRequest {}).await.unwrap().into_inner();
        let names = listed(&s);
        assert!(
            names.contains(&(again.worker_id, "crashing".into())) && names.contains(&(other.worker_id, "other".into()))
        );
        // 64 from one address by default: the 65th restart and each after it evicted the oldest.
        assert_eq!(s.evicted_registrations, 300 + 2 - 64, "{names:?}");
    });
}
