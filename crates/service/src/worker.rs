//! The rollout worker: registers with the learner, steps K environment copies with the latest pushed
//! policy, streams columnar batches of transitions (with φ computed here, where the state is), and
//! reconnects with exponential backoff when the learner goes away.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rewardmux_envs::{Env, SignalSet, VecEnv};
use rewardmux_learn::RunConfig;
use rewardmux_learn::policy::{Actor, Exploration, PolicyShape};
use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_client::LearnerClient;
use rewardmux_proto::v1::worker_server::{Worker as WorkerRpc, WorkerServer};
use tokio_stream::StreamExt;
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;
use tonic::{Request, Response, Status};

use crate::ServiceError;
use crate::auth::{AttachToken, RequireToken};
use crate::convert::push_transition;
use crate::learner::{CONNECTION_WINDOW_BYTES, MAX_MESSAGE_BYTES, STREAM_WINDOW_BYTES};

/// Runtime settings of a worker.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// The learner's URL, e.g. `http://127.0.0.1:50051`.
    pub learner: String,
    /// Name shown in the learner's status.
    pub name: String,
    /// Environment copies stepped together.
    pub num_envs: usize,
    /// Transitions per batch sent.
    pub batch_transitions: usize,
    /// Bearer token for the learner (and required by this worker's own status server).
    pub token: Option<String>,
    /// PEM certificate authority to verify a TLS (`https://`) learner with.
    pub tls_ca: Option<std::path::PathBuf>,
    /// First and largest wait between reconnection attempts.
    pub backoff: (Duration, Duration),
}

impl WorkerOptions {
    /// Defaults for a worker of `learner`.
    pub fn new(learner: &str) -> Self {
        Self {
            learner: learner.to_owned(),
            name: format!("worker-{}", std::process::id()),
            num_envs: 4,
            batch_transitions: 256,
            token: None,
            tls_ca: None,
            backoff: (Duration::from_millis(100), Duration::from_secs(5)),
        }
    }
}

/// The port of a worker's own status and health server in the Kubernetes manifests (`--listen`).
pub const DEFAULT_STATUS_PORT: u16 = 50052;

/// Counters a worker serves on its own status endpoint.
#[derive(Debug, Default)]
pub struct WorkerCounters {
    worker_id: AtomicU64,
    connected: AtomicBool,
    env_steps: AtomicU64,
    episodes: AtomicU64,
    weights_version: AtomicU64,
    skipped_nonfinite: AtomicU64,
}

/// A learner client that attaches the bearer token.
pub type Client = LearnerClient<InterceptedService<Channel, AttachToken>>;

/// A learner client over one connection to `url`: the learner's flow-control windows and message
/// limit, TLS verified against `tls_ca` when given, and the bearer token on every request.
pub async fn learner_client(
    url: &str,
    token: Option<&str>,
    tls_ca: Option<&std::path::Path>,
) -> Result<Client, ServiceError> {
    let mut endpoint = tonic::transport::Endpoint::from_shared(url.to_owned())
        .map_err(|e| ServiceError::Setup(format!("learner URL {url:?}: {e}")))?
        .connect_timeout(Duration::from_secs(5))
        .initial_stream_window_size(STREAM_WINDOW_BYTES)
        .initial_connection_window_size(CONNECTION_WINDOW_BYTES);
    if let Some(ca) = tls_ca {
        let pem = std::fs::read(ca).map_err(|e| ServiceError::Setup(format!("reading {}: {e}", ca.display())))?;
        let tls = tonic::transport::ClientTlsConfig::new().ca_certificate(tonic::transport::Certificate::from_pem(pem));
        endpoint = endpoint.tls_config(tls)?;
    }
    let channel = endpoint.connect().await?;
    Ok(LearnerClient::with_interceptor(channel, AttachToken::new(token)?)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES))
}

async fn connect(options: &WorkerOptions) -> Result<Client, ServiceError> {
    learner_client(&options.learner, options.token.as_deref(), options.tls_ca.as_deref()).await
}

/// How one session with the learner ended.
enum SessionEnd {
    /// The run reached its budget.
    Finished,
    /// The connection broke or the learner restarted: register again.
    Lost(String),
}

/// Runs until the learner says the run is finished or `cancel` fires, reconnecting as needed.
pub async fn run_worker(
    options: WorkerOptions,
    counters: Arc<WorkerCounters>,
    cancel: CancellationToken,
) -> Result<(), ServiceError> {
    let mut backoff = options.backoff.0;
    while !cancel.is_cancelled() {
        let end = match connect(&options).await {
            Ok(client) => session(client, &options, &counters, &cancel).await,
            Err(e) => Ok(SessionEnd::Lost(e.to_string())),
        };
        counters.connected.store(false, Ordering::Relaxed);
        match end? {
            SessionEnd::Finished => return Ok(()),
            SessionEnd::Lost(why) => {
                tracing::warn!("learner connection lost ({why}); retrying in {backoff:?}");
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

/// The latest policy version pushed by the learner.
#[derive(Default)]
struct LatestWeights {
    version: u64,
    params: Vec<f32>,
    finished: bool,
}

async fn session(
    mut client: Client,
    options: &WorkerOptions,
    counters: &Arc<WorkerCounters>,
    cancel: &CancellationToken,
) -> Result<SessionEnd, ServiceError> {
    let lost = |e: Status| Ok(SessionEnd::Lost(format!("{}: {}", e.code(), e.message())));
    let registration = match client
        .register(v1::RegisterRequest { name: options.name.clone(), num_envs: options.num_envs as u32 })
        .await
    {
        Ok(r) => r.into_inner(),
        Err(e) if e.code() == tonic::Code::Unauthenticated => return Err(ServiceError::Setup(e.message().into())),
        Err(e) => return lost(e),
    };
    let config = RunConfig::from_toml(&registration.run_config_toml)
        .map_err(|e| ServiceError::Setup(format!("the learner's config: {e}")))?;
    let defs = config.signals.definitions().map_err(|e| ServiceError::Setup(e.to_string()))?;
    let signals = SignalSet::compile(&config.env.id, &defs).map_err(|e| ServiceError::Setup(e.to_string()))?;
    let envs = VecEnv::new(&config.env, signals, options.num_envs, registration.seed)
        .map_err(|e| ServiceError::Setup(e.to_string()))?;
    let action_space = envs.first().action_space().clone();
    let shape = PolicyShape::of(&config.agent, envs.obs_dim(), &action_space);
    let exploration = Exploration::of(&config.agent, options.num_envs, action_space.flat_dim());
    counters.worker_id.store(u64::from(registration.worker_id), Ordering::Relaxed);
    counters.connected.store(true, Ordering::Relaxed);

    let mut weights_stream =
        match client.watch_weights(v1::WatchWeightsRequest { worker_id: registration.worker_id }).await {
            Ok(s) => s.into_inner(),
            Err(e) => return lost(e),
        };
    let first = match weights_stream.next().await {
        Some(Ok(w)) => w,
        Some(Err(e)) => return lost(e),
        None => return Ok(SessionEnd::Lost("weights stream closed".into())),
    };
    if first.finished {
        return Ok(SessionEnd::Finished);
    }
    if first.params.len() != shape.num_params() {
        return Err(ServiceError::Setup(format!(
            "the learner's policy has {} parameters, this worker expects {}",
            first.params.len(),
            shape.num_params()
        )));
    }
    let latest = Arc::new(Mutex::new(LatestWeights { version: first.version, params: first.params, finished: false }));
    let session_over = cancel.child_token();

    // Weights: keep the newest version; the stream ends when the learner stops.
    let weights_task = {
        let (latest, session_over) = (latest.clone(), session_over.clone());
        tokio::spawn(async move {
            loop {
                let next = tokio::select! {
                    next = weights_stream.next() => next,
                    () = session_over.cancelled() => break,
                };
                match next {
                    Some(Ok(w)) => {
                        let mut l = latest.lock().expect("weights lock");
                        *l = LatestWeights { version: w.version, params: w.params, finished: w.finished };
                        if w.finished {
                            break;
                        }
                    }
                    _ => break,
                }
            }
            session_over.cancel();
        })
    };

    // Acting on a dedicated thread (CPU-bound). A batch is sent only with a credit, and the learner
    // acknowledges a batch once its rate limiter has admitted it, each ack returning one credit: the
    // worker runs at most `BATCHES_IN_FLIGHT` batches ahead of the learner, whatever the HTTP/2 buffers.
    let (batch_tx, batch_rx) = tokio::sync::mpsc::channel::<v1::TransitionBatch>(BATCHES_IN_FLIGHT);
    let (credit_tx, credit_rx) = std::sync::mpsc::sync_channel::<()>(BATCHES_IN_FLIGHT);
    for _ in 0..BATCHES_IN_FLIGHT {
        let _ = credit_tx.try_send(());
    }
    let acting = {
        let (latest, session_over, counters) = (latest.clone(), session_over.clone(), counters.clone());
        let worker_id = registration.worker_id;
        let batch_transitions = options.batch_transitions.min(registration.max_batch_transitions as usize).max(1);
        let params = latest.lock().expect("weights lock").params.clone();
        let actor = Actor::new(shape, params, exploration);
        let seed = registration.seed;
        tokio::task::spawn_blocking(move || {
            let link = Link { latest: &latest, batches: &batch_tx, credits: &credit_rx, session_over: &session_over };
            act_loop(envs, actor, seed, worker_id, batch_transitions, &link, &counters)
        })
    };

    let outcome = match client.stream_transitions(tokio_stream::wrappers::ReceiverStream::new(batch_rx)).await {
        Ok(acks) => {
            let mut acks = acks.into_inner();
            loop {
                let next = tokio::select! {
                    next = acks.next() => next,
                    () = session_over.cancelled() => break None,
                };
                match next {
                    Some(Ok(ack)) => {
                        counters.weights_version.store(ack.weights_version, Ordering::Relaxed);
                        let _ = credit_tx.try_send(());
                    }
                    Some(Err(e)) => break Some(format!("{}: {}", e.code(), e.message())),
                    None => break Some("transition stream closed".into()),
                }
            }
        }
        Err(e) => Some(format!("{}: {}", e.code(), e.message())),
    };
    // When the learner ends the run, the transition stream may close before the final weights message
    // (`finished`) is read: give the weights stream a moment to deliver it, so the worker stops instead
    // of reconnecting.
    let mut weights_task = weights_task;
    if tokio::time::timeout(Duration::from_secs(2), &mut weights_task).await.is_err() {
        session_over.cancel();
        let _ = weights_task.await;
    }
    session_over.cancel();
    let _ = acting.await;
    if latest.lock().expect("weights lock").finished {
        return Ok(SessionEnd::Finished);
    }
    Ok(SessionEnd::Lost(outcome.unwrap_or_else(|| "stopped".into())))
}

/// Batches a worker may have sent and not yet seen acknowledged.
const BATCHES_IN_FLIGHT: usize = 2;

/// What the acting thread shares with the session's async tasks.
struct Link<'a> {
    latest: &'a Mutex<LatestWeights>,
    batches: &'a tokio::sync::mpsc::Sender<v1::TransitionBatch>,
    credits: &'a std::sync::mpsc::Receiver<()>,
    session_over: &'a CancellationToken,
}

impl Link<'_> {
    /// Waits for a credit, then hands `batch` to the stream; false when the session is over.
    fn send(&self, batch: v1::TransitionBatch) -> bool {
        loop {
            if self.session_over.is_cancelled() {
                return false;
            }
            match self.credits.recv_timeout(Duration::from_millis(50)) {
                Ok(()) => return self.batches.blocking_send(batch).is_ok(),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return false,
            }
        }
    }
}

fn act_loop(
    mut envs: VecEnv,
    mut actor: Actor,
    seed: u64,
    worker_id: u32,
    batch_transitions: usize,
    link: &Link<'_>,
    counters: &WorkerCounters,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xac70);
    let (d, n, k) = (envs.obs_dim(), envs.signals().len(), envs.len());
    let a_dim = envs.first().action_space().flat_dim();
    let mut actions = vec![0.0f32; k * a_dim];
    let mut version = 0;
    let mut batch = v1::TransitionBatch { worker_id, ..Default::default() };
    while !link.session_over.is_cancelled() {
        {
            let l = link.latest.lock().expect("weights lock");
            if l.version != version {
                actor.params_mut().clone_from(&l.params);
                version = l.version;
            }
        }
        actor.act(envs.obs(), &mut actions, &mut rng);
        let step = envs.step(&actions);
        for j in 0..k {
            // A transition whose potential is not finite is never sent; it is counted in the status.
            if !step.phi_finite[j] {
                counters.skipped_nonfinite.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            push_transition(
                &mut batch,
                &step.obs[j * d..(j + 1) * d],
                &actions[j * a_dim..(j + 1) * a_dim],
                step.reward[j],
                &step.next_obs[j * d..(j + 1) * d],
                step.terminated[j],
                step.truncated[j],
                &step.phi[j * n..(j + 1) * n],
                &step.next_phi[j * n..(j + 1) * n],
                version,
            );
        }
        for &(j, env_return, length) in &step.finished {
            batch.episodes.push(v1::EpisodeSummary { env_return, length, weights_version: version });
            counters.episodes.fetch_add(1, Ordering::Relaxed);
            actor.end_episode(j);
        }
        counters.env_steps.fetch_add(k as u64, Ordering::Relaxed);
        if batch.len as usize >= batch_transitions {
            let full = std::mem::replace(&mut batch, v1::TransitionBatch { worker_id, ..Default::default() });
            if !link.send(full) {
                return;
            }
        }
    }
}

/// The worker's own status service.
#[derive(Debug, Clone)]
pub struct WorkerStatusService {
    counters: Arc<WorkerCounters>,
}

#[tonic::async_trait]
impl WorkerRpc for WorkerStatusService {
    async fn get_status(&self, _: Request<v1::StatusRequest>) -> Result<Response<v1::WorkerStatus>, Status> {
        Ok(Response::new(self.counters.snapshot()))
    }
}

impl WorkerCounters {
    /// The counters now, as the status RPC reports them.
    pub fn snapshot(&self) -> v1::WorkerStatus {
        v1::WorkerStatus {
            worker_id: self.worker_id.load(Ordering::Relaxed) as u32,
            connected: self.connected.load(Ordering::Relaxed),
            env_steps: self.env_steps.load(Ordering::Relaxed),
            episodes: self.episodes.load(Ordering::Relaxed),
            weights_version: self.weights_version.load(Ordering::Relaxed),
            skipped_nonfinite: self.skipped_nonfinite.load(Ordering::Relaxed),
        }
    }
}

/// A worker's Prometheus metrics (`rewardmux_worker_*`), read from its counters at scrape time.
#[derive(Debug, Clone)]
pub struct WorkerMetrics(pub Arc<WorkerCounters>);

impl prometheus_client::collector::Collector for WorkerMetrics {
    fn encode(&self, mut encoder: prometheus_client::encoding::DescriptorEncoder<'_>) -> std::fmt::Result {
        let s = self.0.snapshot();
        let mut f = crate::metrics::Families::new(&mut encoder, "rewardmux_worker_");
        f.counter("env_steps", "Environment steps taken by this worker", s.env_steps)?;
        f.counter("episodes", "Episodes finished by this worker", s.episodes)?;
        f.counter(
            "skipped_nonfinite",
            "Transitions not sent because a shaping potential was not finite",
            s.skipped_nonfinite,
        )?;
        f.gauge("connected", "1 while registered with the learner", f64::from(u8::from(s.connected)))?;
        f.gauge("weights_version", "Version of the policy weights the worker acts with", s.weights_version as f64)
    }
}

/// Serves the worker's status and health on `listen` until `cancel` fires; returns the bound address
/// and the server future.
pub async fn serve_worker_status(
    listen: SocketAddr,
    counters: Arc<WorkerCounters>,
    token: Option<String>,
    cancel: CancellationToken,
) -> Result<(SocketAddr, impl std::future::Future<Output = Result<(), ServiceError>>), ServiceError> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|e| ServiceError::Setup(format!("binding {listen}: {e}")))?;
    let addr = listener.local_addr().map_err(|e| ServiceError::Setup(e.to_string()))?;
    let (reporter, health) = tonic_health::server::health_reporter();
    reporter.set_serving::<WorkerServer<WorkerStatusService>>().await;
    let auth = RequireToken::new(token);
    let service = InterceptedService::new(WorkerServer::new(WorkerStatusService { counters }), auth.clone());
    let reflection = InterceptedService::new(crate::reflection_service()?, auth);
    let serve = async move {
        tonic::transport::Server::builder()
            .add_service(health)
            .add_service(service)
            .add_service(reflection)
            .serve_with_incoming_shutdown(tokio_stream::wrappers::TcpListenerStream::new(listener), async move {
                cancel.cancelled().await
            })
            .await
            .map_err(ServiceError::from)
    };
    Ok((addr, serve))
}
