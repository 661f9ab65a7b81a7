//! The rollout worker: registers with the learner, steps K environment copies with the latest pushed
//! policy, streams columnar batches of transitions (with φ computed here, where the state is), and
//! reconnects with exponential backoff when the learner goes away.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rewardmux_proto::v1;
use tokio_stream::StreamExt;
use tokio_util::sync::CancellationToken;
use tonic::{Status, Streaming};

use rewardmux_service::ServiceError;
use rewardmux_service::auth::{as_worker, with_worker_secret};
use rewardmux_service::transport::{Client, learner_client};

use crate::acting::{BATCHES_IN_FLIGHT, Batching, LatestWeights, Link, SharedWeights, act_loop};
use crate::counters::WorkerCounters;
use crate::environments::{BuiltinEnvironments, Environments};

mod join;
pub use join::JOIN_DEADLINE;
use join::{Identity, Join, Joined, join};

/// Runtime settings of a worker.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// The learner's URL, e.g. `http://127.0.0.1:50051`.
    pub learner: String,
    /// Name shown in the learner's status.
    pub name: String,
    /// Environment copies stepped together (`None`: the run config's `train.num_envs`).
    pub num_envs: Option<usize>,
    /// Transitions per batch sent (`None`: [`BATCH_STEPS`] steps of every copy).
    pub batch_transitions: Option<usize>,
    /// Bearer token for the learner (and required by this worker's own status server).
    pub token: Option<String>,
    /// PEM certificate authority to verify a TLS (`https://`) learner with.
    pub tls_ca: Option<std::path::PathBuf>,
    /// First and largest wait between reconnection attempts.
    pub backoff: (Duration, Duration),
    /// Where the environment copies come from (the built-in environments unless told otherwise).
    pub environments: Arc<dyn Environments>,
}

impl WorkerOptions {
    /// Defaults for a worker of `learner`.
    pub fn new(learner: &str) -> Self {
        Self {
            learner: learner.to_owned(),
            name: format!("worker-{}", std::process::id()),
            num_envs: None,
            batch_transitions: None,
            token: None,
            tls_ca: None,
            backoff: (Duration::from_millis(100), Duration::from_secs(5)),
            environments: Arc::new(BuiltinEnvironments),
        }
    }
}

/// Steps of each environment copy in one batch. A worker acts up to two batches ahead of the policy it
/// was last sent, so a batch is what acting runs stale for: with 256 (the default before), the paper's
/// CartPole run (ε decayed per episode, 300 episodes) spent its exploration on the first weights and
/// ended at a best 50-episode mean of 11.5 (two runs), where 32 gave 236.8, 283.5 and 366.1 (`train`:
/// 199.4) at about the same updates/s (Intel Xeon, `rewardmux run` on `configs/default.toml`).
pub const BATCH_STEPS: usize = 32;

async fn connect(options: &WorkerOptions) -> Result<Client, ServiceError> {
    learner_client(&options.learner, options.token.as_deref(), options.tls_ca.as_deref()).await
}

/// How one session with the learner ended.
enum SessionEnd {
    /// The run reached its budget.
    Finished,
    /// The connection broke or the learner restarted: register again (`joined`: after acting, so the
    /// backoff starts over).
    Lost { why: String, joined: bool },
    /// The learner refused a batch: retried once with a fresh session, fatal the second time in a row.
    Refused(String),
}

/// Runs until the learner says the run is finished or `cancel` fires, reconnecting as needed.
pub async fn run_worker(
    options: WorkerOptions,
    counters: Arc<WorkerCounters>,
    cancel: CancellationToken,
) -> Result<(), ServiceError> {
    let mut backoff = options.backoff.0;
    // The registration this worker holds: a reconnect proves it and keeps the slot.
    let mut identity: Option<Identity> = None;
    let mut refused_before = false;
    while !cancel.is_cancelled() {
        let end = match connect(&options).await {
            Ok(client) => session(client, &options, &counters, &mut identity, &cancel).await,
            // This worker's own settings (TLS, its token, a file it reads): no retry can fix them.
            Err(e @ (ServiceError::Tls(_) | ServiceError::Token(_) | ServiceError::Read { .. })) => return Err(e),
            Err(e) => {
                let url = &options.learner;
                let why = format!(
                    "no learner answers at {url}: {e}; start one (`rewardmux learner --config FILE`) or give \
                     this worker its address with --learner URL"
                );
                Ok(SessionEnd::Lost { why, joined: false })
            }
        };
        counters.connected.store(false, Ordering::Relaxed);
        match end? {
            SessionEnd::Finished => return Ok(()),
            // One bad batch may be a passing thing (a value at the edge of the bound); two in a row are not.
            SessionEnd::Refused(why) if refused_before => return Err(ServiceError::Refused(why)),
            SessionEnd::Refused(why) => {
                refused_before = true;
                tracing::error!(
                    "the learner refused a batch of this worker ({why}): retrying once with a fresh session; a \
                     second refusal in a row stops it"
                );
            }
            SessionEnd::Lost { why, joined } => {
                // A session that acted was a good one: the next failure is a new one, not a repeat.
                if joined {
                    backoff = options.backoff.0;
                    refused_before = false;
                }
                // A worker that never registered has lost nothing: it is still waiting for its learner.
                let what = if identity.is_some() { "learner connection lost" } else { "no learner yet" };
                tracing::warn!("{what} ({why}); retrying in {backoff:?}");
                tokio::select! {
                    () = tokio::time::sleep(backoff) => {}
                    () = cancel.cancelled() => {}
                }
                backoff = (backoff * 2).min(options.backoff.1);
            }
        }
    }
    Ok(())
}

async fn session(
    mut client: Client,
    options: &WorkerOptions,
    counters: &Arc<WorkerCounters>,
    identity: &mut Option<Identity>,
    cancel: &CancellationToken,
) -> Result<SessionEnd, ServiceError> {
    let Joined { identity: held, batch, lockstep, acting, latest, weights } =
        match join(&mut client, options, counters, identity).await? {
            Join::Ready(joined) => *joined,
            Join::Over(end) => return Ok(end),
        };
    let session_over = cancel.child_token();
    let weights_task = tokio::spawn(follow_weights(weights, latest.clone(), session_over.clone()));

    // Acting on a dedicated thread (CPU-bound). A batch is sent only with a credit, and the learner
    // acknowledges a batch once its rate limiter has admitted it, each ack returning one credit: the
    // worker runs at most `BATCHES_IN_FLIGHT` batches ahead of the learner, whatever the HTTP/2 buffers.
    // In lockstep the acks carry the version to act the next batch with, and none is sent ahead.
    let (batch_tx, batch_rx) = tokio::sync::mpsc::channel::<v1::TransitionBatch>(BATCHES_IN_FLIGHT);
    let (credit_tx, credit_rx) = std::sync::mpsc::sync_channel::<u64>(BATCHES_IN_FLIGHT);
    for _ in 0..if lockstep { 0 } else { BATCHES_IN_FLIGHT } {
        credit_tx.try_send(0).expect("the credit channel holds BATCHES_IN_FLIGHT");
    }
    let acting_thread = {
        let (latest, session_over, counters) = (latest.clone(), session_over.clone(), counters.clone());
        let environments = options.environments.clone();
        tokio::task::spawn_blocking(move || {
            let mut acted = Ok(());
            let (result, mut acting) = (&mut acted, Some(acting));
            environments.run_acting(&mut move || {
                let link =
                    Link { latest: &latest, batches: &batch_tx, credits: &credit_rx, session_over: &session_over };
                let batching = Batching { worker_id: held.worker_id, transitions: batch, lockstep };
                if let Some(acting) = acting.take() {
                    *result = act_loop(acting, batching, &link, &counters);
                }
            });
            acted
        })
    };
    let outcome = stream_batches(&mut client, &held, batch_rx, &credit_tx, counters, &session_over).await;
    // When the learner ends the run, the transition stream may close before the final weights message
    // (`finished`) is read: give the weights stream a moment to deliver it, so the worker stops instead
    // of reconnecting.
    let mut weights_task = weights_task;
    let weights_joined = match tokio::time::timeout(Duration::from_secs(2), &mut weights_task).await {
        Ok(joined) => joined,
        Err(_) => {
            session_over.cancel();
            weights_task.await
        }
    };
    session_over.cancel();
    let acted = acting_thread.await;
    for failed in [weights_joined.as_ref().err(), acted.as_ref().err()].into_iter().flatten() {
        tracing::error!("a worker task failed: {failed}");
    }
    if let Ok(Err(e)) = acted {
        // The environment broke: this worker cannot go on, so it gives its slot back and stops.
        deregister(&mut client, &held).await;
        return Err(ServiceError::Env(e));
    }
    if latest.finished() {
        return Ok(SessionEnd::Finished);
    }
    if cancel.is_cancelled() {
        deregister(&mut client, &held).await;
        return Ok(SessionEnd::Lost { why: "stopped".into(), joined: true });
    }
    match outcome {
        // The learner found a batch invalid: what this worker makes may be refused again.
        Some(e) if e.code() == tonic::Code::InvalidArgument => Ok(SessionEnd::Refused(e.message().into())),
        Some(e) => Ok(SessionEnd::Lost { why: format!("{}: {}", e.code(), e.message()), joined: true }),
        None => Ok(SessionEnd::Lost { why: "stopped".into(), joined: true }),
    }
}

/// A worker that stops gives its slot back, so the learner need not wait out the idle time; a learner
/// that does not answer within a second keeps the slot until then.
async fn deregister(client: &mut Client, held: &Identity) {
    let worker_id = held.worker_id;
    let request = with_worker_secret(v1::DeregisterRequest { worker_id }, &held.secret);
    match tokio::time::timeout(Duration::from_secs(1), client.deregister(request)).await {
        Ok(Ok(_)) => tracing::info!("deregistered worker {worker_id}"),
        Ok(Err(e)) => tracing::warn!("deregistering worker {worker_id}: {}", e.message()),
        Err(_) => tracing::warn!("deregistering worker {worker_id}: the learner did not answer within 1 s"),
    }
}

/// Keeps the newest pushed version until the stream ends or the session is over; then ends the session.
async fn follow_weights(mut weights: Streaming<v1::Weights>, latest: Arc<SharedWeights>, over: CancellationToken) {
    loop {
        let next = tokio::select! {
            next = weights.next() => next,
            () = over.cancelled() => break,
        };
        let Some(Ok(w)) = next else { break };
        let finished = w.finished;
        latest.set(LatestWeights { version: w.version, params: w.params, finished });
        if finished {
            break;
        }
    }
    over.cancel();
}

/// Streams the acting thread's batches, as the registration's id with its secret, and turns each ack
/// into a credit; returns why the stream ended (`None` when the session was over first).
async fn stream_batches(
    client: &mut Client,
    identity: &Identity,
    batches: tokio::sync::mpsc::Receiver<v1::TransitionBatch>,
    credits: &std::sync::mpsc::SyncSender<u64>,
    counters: &WorkerCounters,
    over: &CancellationToken,
) -> Option<Status> {
    let batches = tokio_stream::wrappers::ReceiverStream::new(batches);
    let outbound = as_worker(batches, identity.worker_id, &identity.secret);
    let mut acks = match client.stream_transitions(outbound).await {
        Ok(acks) => acks.into_inner(),
        Err(e) => return Some(e),
    };
    loop {
        let next = tokio::select! {
            next = acks.next() => next,
            () = over.cancelled() => return None,
        };
        match next {
            Some(Ok(ack)) => {
                counters.weights_version.store(ack.weights_version, Ordering::Relaxed);
                // Full only if the learner acknowledged more than was sent: nothing to return then.
                let _ = credits.try_send(ack.weights_version);
            }
            Some(Err(e)) => return Some(e),
            None => return Some(Status::unavailable("transition stream closed")),
        }
    }
}
