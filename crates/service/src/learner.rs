//! The learner service: registration, the transition stream (with rate-limited backpressure), the
//! weights push, status, checkpoints and shutdown.
//!
//! libtorch runs on one dedicated thread that owns the [`Learner`]; async handlers validate batches,
//! wait for the rate limiter to admit them, and hand them to that thread over a channel. New policy
//! versions go out through a `watch` channel to every worker's weights stream. One cancellation token
//! stops the server, the learner thread and the waits.

use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rewardmux_envs::{Env, SignalSet, make};
use rewardmux_learn::learner::{has_checkpoint, latest_checkpoint, prune_checkpoints, write_checkpoint};
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, moving_average, peak};
use rewardmux_learn::replay::TransitionColumns;
use rewardmux_learn::{Learner, RunConfig, UpdateMetrics};
use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_server::{Learner as LearnerRpc, LearnerServer};
use serde::{Deserialize, Serialize};
use tokio::sync::{oneshot, watch};
use tokio_stream::wrappers::{TcpListenerStream, WatchStream};
use tokio_stream::{Stream, StreamExt};
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status, Streaming};

use crate::ServiceError;
use crate::auth::RequireToken;
use crate::convert::{BatchShape, validate_batch};
use crate::rate_limiter::{RateLimitError, RateLimiter, RateLimiterState};

/// Largest gRPC message the learner accepts (a batch of 4096 Reacher transitions is ~0.5 MB).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// The learner's gRPC port unless told otherwise (the CLI's default, the Kubernetes manifests').
pub const DEFAULT_PORT: u16 = 50051;
/// Where clients look for a learner unless told otherwise.
pub const DEFAULT_URL: &str = "http://127.0.0.1:50051";

/// HTTP/2 flow-control windows of the learner's connections. The 64 KiB default needs several round
/// trips per large batch; flow control toward the rate limiter is the workers' credits, not these.
pub const STREAM_WINDOW_BYTES: u32 = 4 << 20;
/// Connection-wide window (all streams of one worker).
pub const CONNECTION_WINDOW_BYTES: u32 = 16 << 20;

/// Transitions the workers may run ahead of (or behind) the configured replay ratio: one default
/// worker batch, so the ratio holds within a batch whatever the relative speeds.
pub const RATE_LIMITER_SLACK: f64 = 256.0;

/// Runtime settings of the learner (the hyperparameters are in the run config).
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// The run.
    pub config: RunConfig,
    /// Run folder: `episodes.csv`, `updates.jsonl`, `checkpoints/`.
    pub run_dir: PathBuf,
    /// Continue from `run_dir/checkpoints/latest`.
    pub resume: bool,
    /// Bearer token required on every RPC but health.
    pub token: Option<String>,
    /// Serve TLS with this PEM certificate chain and private key.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// Updates between periodic checkpoints (0: only on shutdown and on request).
    pub checkpoint_every: u64,
    /// Checkpoints kept on disk, newest first (0: all).
    pub keep_checkpoints: usize,
    /// Updates between two published policy versions.
    pub publish_every: u64,
    /// Most transitions per batch.
    pub max_batch_transitions: usize,
    /// How long a batch may wait for the rate limiter before its stream is told to retry.
    pub insert_timeout: Duration,
}

impl LearnerOptions {
    /// Options with the defaults for `config` writing to `run_dir`.
    pub fn new(config: RunConfig, run_dir: PathBuf) -> Self {
        Self {
            config,
            run_dir,
            resume: false,
            token: None,
            tls: None,
            checkpoint_every: 5000,
            keep_checkpoints: 3,
            publish_every: 10,
            max_batch_transitions: 4096,
            insert_timeout: Duration::from_secs(30),
        }
    }
}

enum Command {
    Insert(Box<v1::TransitionBatch>),
    Checkpoint(oneshot::Sender<Result<(PathBuf, u64), String>>),
}

#[derive(Debug, Clone, Default)]
struct WorkerEntry {
    name: String,
    num_envs: u32,
    connected: bool,
    last_seen_unix_ms: u64,
    env_steps: u64,
    policy_lag: u64,
}

/// Counters shown in status and saved in checkpoints.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Counters {
    env_steps: u64,
    episodes: u64,
    returns: Vec<f64>,
    rejected_batches: u64,
    next_worker_id: u32,
    weights_version: u64,
}

#[derive(Debug, Default)]
struct LearnerSide {
    updates: u64,
    replay_len: u64,
    replay_capacity: u64,
    metrics: UpdateMetrics,
    selection_counts: Vec<u64>,
}

#[derive(Debug)]
struct Rates {
    at: Instant,
    env_steps: u64,
    updates: u64,
    ingest_per_s: f64,
    updates_per_s: f64,
}

struct State {
    counters: Counters,
    learner: LearnerSide,
    workers: BTreeMap<u32, WorkerEntry>,
    rates: Rates,
    episodes_csv: std::io::BufWriter<std::fs::File>,
}

struct Shared {
    config: RunConfig,
    config_toml: String,
    shape: BatchShape,
    limiter: Arc<RateLimiter>,
    commands: Mutex<Sender<Command>>,
    weights: watch::Receiver<Arc<v1::Weights>>,
    state: Mutex<State>,
    insert_timeout: Duration,
    cancel: CancellationToken,
}

fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

impl Shared {
    fn send(&self, command: Command) -> Result<(), ServiceError> {
        self.commands.lock().expect("commands lock").send(command).map_err(|_| ServiceError::Stopping)
    }

    fn status(&self) -> v1::LearnerStatus {
        let mut state = self.state.lock().expect("state lock");
        let now = Instant::now();
        let elapsed = now.duration_since(state.rates.at).as_secs_f64();
        if elapsed >= 1.0 {
            let (steps, updates) = (state.counters.env_steps, state.learner.updates);
            state.rates = Rates {
                at: now,
                env_steps: steps,
                updates,
                ingest_per_s: (steps - state.rates.env_steps) as f64 / elapsed,
                updates_per_s: (updates - state.rates.updates) as f64 / elapsed,
            };
        }
        let returns = &state.counters.returns;
        let ma = moving_average(returns, CONVERGENCE_WINDOW);
        let peak = peak(&ma, CONVERGENCE_WINDOW);
        let total: u64 = state.learner.selection_counts.iter().sum();
        v1::LearnerStatus {
            env_steps: state.counters.env_steps,
            updates: state.learner.updates,
            episodes: state.counters.episodes,
            recent_mean_return: ma.last().copied().unwrap_or(f64::NAN),
            best_mean_return: peak.map_or(f64::NAN, |p| p.value),
            convergence_episode: peak.map_or(-1, |p| p.episode as i64),
            replay_len: state.learner.replay_len,
            replay_capacity: state.learner.replay_capacity,
            ingest_per_s: state.rates.ingest_per_s,
            updates_per_s: state.rates.updates_per_s,
            rate_limiter: self.limiter.describe(),
            selection_fraction: state
                .learner
                .selection_counts
                .iter()
                .map(|&c| if total > 0 { c as f64 / total as f64 } else { 0.0 })
                .collect(),
            td_loss: state.learner.metrics.td_loss,
            actor_loss: state.learner.metrics.actor_loss,
            selector_loss: state.learner.metrics.selector_loss,
            weights_version: state.counters.weights_version,
            workers: state
                .workers
                .iter()
                .map(|(&id, w)| v1::WorkerInfo {
                    worker_id: id,
                    name: w.name.clone(),
                    connected: w.connected,
                    last_seen_unix_ms: w.last_seen_unix_ms,
                    env_steps: w.env_steps,
                    policy_lag: w.policy_lag,
                    num_envs: w.num_envs,
                })
                .collect(),
            rejected_batches: state.counters.rejected_batches,
        }
    }

    /// Validates, waits for admission, and hands one batch to the learner thread.
    async fn ingest(&self, batch: v1::TransitionBatch) -> Result<v1::BatchAck, Status> {
        let known = self.state.lock().expect("state lock").workers.contains_key(&batch.worker_id);
        let checked =
            if known { validate_batch(&batch, &self.shape) } else { Err(ServiceError::UnknownWorker(batch.worker_id)) };
        let n = match checked {
            Ok(n) => n,
            Err(e) => {
                self.state.lock().expect("state lock").counters.rejected_batches += 1;
                return Err(e.into());
            }
        };
        match self.limiter.await_and_finalize_insert(n as u64, self.insert_timeout).await {
            Ok(()) => {}
            Err(RateLimitError::Cancelled) => return Err(ServiceError::Stopping.into()),
            Err(e) => return Err(Status::deadline_exceeded(e.to_string())),
        }
        let version = self.weights.borrow().version;
        {
            let mut state = self.state.lock().expect("state lock");
            let state = &mut *state;
            state.counters.env_steps += n as u64;
            let oldest = batch.weights_version.iter().copied().min().unwrap_or(version);
            if let Some(w) = state.workers.get_mut(&batch.worker_id) {
                w.env_steps += n as u64;
                w.last_seen_unix_ms = unix_ms();
                w.connected = true;
                w.policy_lag = version.saturating_sub(oldest);
            }
            for e in &batch.episodes {
                state.counters.episodes += 1;
                state.counters.returns.push(e.env_return);
                let _ = writeln!(
                    state.episodes_csv,
                    "{},{},{},{},{},{}",
                    state.counters.episodes,
                    state.counters.env_steps,
                    e.env_return,
                    e.length,
                    batch.worker_id,
                    e.weights_version
                );
            }
        }
        if n > 0 {
            self.send(Command::Insert(Box::new(batch)))?;
        }
        Ok(v1::BatchAck { accepted: n as u64, weights_version: version })
    }
}

/// The gRPC face of the learner.
#[derive(Clone)]
pub struct LearnerService {
    shared: Arc<Shared>,
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

#[tonic::async_trait]
impl LearnerRpc for LearnerService {
    async fn register(&self, request: Request<v1::RegisterRequest>) -> Result<Response<v1::RegisterResponse>, Status> {
        let request = request.into_inner();
        let shared = &self.shared;
        let mut state = shared.state.lock().expect("state lock");
        state.counters.next_worker_id += 1;
        let worker_id = state.counters.next_worker_id;
        state.workers.insert(
            worker_id,
            WorkerEntry {
                name: request.name,
                num_envs: request.num_envs,
                connected: true,
                last_seen_unix_ms: unix_ms(),
                ..Default::default()
            },
        );
        Ok(Response::new(v1::RegisterResponse {
            worker_id,
            seed: shared.config.train.seed.wrapping_add(1_000_003 * u64::from(worker_id)),
            run_config_toml: shared.config_toml.clone(),
            weights_version: state.counters.weights_version,
            obs_dim: shared.shape.obs_dim as u32,
            action_dim: shared.shape.action_space.flat_dim() as u32,
            num_signals: shared.shape.num_signals as u32,
            max_batch_transitions: shared.shape.max_transitions as u32,
        }))
    }

    type StreamTransitionsStream = BoxStream<v1::BatchAck>;

    async fn stream_transitions(
        &self,
        request: Request<Streaming<v1::TransitionBatch>>,
    ) -> Result<Response<Self::StreamTransitionsStream>, Status> {
        let mut inbound = request.into_inner();
        let shared = self.shared.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(async move {
            let mut worker = None;
            loop {
                let next = tokio::select! {
                    next = inbound.next() => next,
                    () = shared.cancel.cancelled() => None,
                };
                let Some(message) = next else { break };
                let reply = match message {
                    Ok(batch) => {
                        worker = Some(batch.worker_id);
                        shared.ingest(batch).await
                    }
                    Err(status) => Err(status),
                };
                let failed = reply.is_err();
                // A failed send means the client left.
                if tx.send(reply).await.is_err() || failed {
                    break;
                }
            }
            if let Some(id) = worker
                && let Some(w) = shared.state.lock().expect("state lock").workers.get_mut(&id)
            {
                w.connected = false;
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    type WatchWeightsStream = BoxStream<v1::Weights>;

    async fn watch_weights(
        &self,
        request: Request<v1::WatchWeightsRequest>,
    ) -> Result<Response<Self::WatchWeightsStream>, Status> {
        let id = request.into_inner().worker_id;
        if !self.shared.state.lock().expect("state lock").workers.contains_key(&id) {
            return Err(ServiceError::UnknownWorker(id).into());
        }
        // Ends when the learner thread drops the sender, after publishing the final version.
        let stream = WatchStream::new(self.shared.weights.clone()).map(|w| Ok(v1::Weights::clone(&w)));
        Ok(Response::new(Box::pin(stream)))
    }

    async fn get_status(&self, _: Request<v1::StatusRequest>) -> Result<Response<v1::LearnerStatus>, Status> {
        Ok(Response::new(self.shared.status()))
    }

    type WatchStatusStream = BoxStream<v1::LearnerStatus>;

    async fn watch_status(
        &self,
        request: Request<v1::WatchStatusRequest>,
    ) -> Result<Response<Self::WatchStatusStream>, Status> {
        let interval = Duration::from_millis(u64::from(request.into_inner().interval_ms.max(50)));
        let shared = self.shared.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        tokio::spawn(async move {
            let mut ticker = tokio::time::interval(interval);
            loop {
                tokio::select! {
                    _ = ticker.tick() => {}
                    () = shared.cancel.cancelled() => break,
                }
                if tx.send(Ok(shared.status())).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn checkpoint(&self, _: Request<v1::CheckpointRequest>) -> Result<Response<v1::CheckpointResponse>, Status> {
        let (tx, rx) = oneshot::channel();
        self.shared.send(Command::Checkpoint(tx))?;
        let (path, updates) =
            rx.await.map_err(|_| ServiceError::Stopping)?.map_err(|e| Status::internal(format!("checkpoint: {e}")))?;
        Ok(Response::new(v1::CheckpointResponse { path: path.display().to_string(), updates }))
    }

    async fn shutdown(&self, _: Request<v1::ShutdownRequest>) -> Result<Response<v1::ShutdownResponse>, Status> {
        // The learner thread writes the final checkpoint when it sees the cancellation.
        self.shared.cancel.cancel();
        self.shared.limiter.cancel();
        Ok(Response::new(v1::ShutdownResponse {}))
    }
}

/// What a checkpoint saves besides the learner.
#[derive(Serialize, Deserialize)]
struct ServiceFile {
    counters: Counters,
    limiter: RateLimiterState,
}

/// The learner thread: owns libtorch, inserts admitted batches, updates as the limiter allows,
/// publishes weights and writes checkpoints.
struct LearnerThread {
    learner: Learner,
    shared: Arc<Shared>,
    commands: Receiver<Command>,
    publish: watch::Sender<Arc<v1::Weights>>,
    checkpoints: PathBuf,
    options: LearnerOptions,
    updates_jsonl: std::io::BufWriter<std::fs::File>,
}

impl LearnerThread {
    fn run(mut self) {
        loop {
            loop {
                match self.commands.try_recv() {
                    Ok(command) => self.handle(command),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return,
                }
            }
            let spent = {
                let counters = &self.shared.state.lock().expect("state lock").counters;
                self.options.config.train.budget.spent(counters.episodes, counters.env_steps)
            };
            if spent || self.shared.cancel.is_cancelled() {
                break;
            }
            if self.learner.ready() {
                match self.shared.limiter.await_and_finalize_sample(Duration::from_millis(5)) {
                    Ok(()) => {
                        self.update();
                        continue;
                    }
                    Err(RateLimitError::Cancelled) => break,
                    Err(_) => {}
                }
            }
            match self.commands.recv_timeout(Duration::from_millis(5)) {
                Ok(command) => self.handle(command),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return,
            }
        }
        // Budget reached or shutdown: a final checkpoint, then tell the workers and stop everything.
        if let Err(e) = self.checkpoint() {
            tracing::error!("final checkpoint failed: {e}");
        }
        self.publish_weights(true);
        self.shared.limiter.cancel();
        self.shared.cancel.cancel();
    }

    fn handle(&mut self, command: Command) {
        match command {
            Command::Insert(batch) => self.insert(&batch),
            Command::Checkpoint(reply) => {
                let _ = reply.send(self.checkpoint().map_err(|e| e.to_string()));
            }
        }
    }

    fn insert(&mut self, b: &v1::TransitionBatch) {
        let columns = TransitionColumns {
            obs: &b.obs,
            action: &b.action,
            reward: &b.reward,
            next_obs: &b.next_obs,
            terminated: &b.terminated,
            phi: &b.phi,
            next_phi: &b.next_phi,
        };
        let shape = self.learner.replay().shape();
        for t in 0..b.len as usize {
            self.learner.insert(&columns.row(t, shape));
        }
        let mut state = self.shared.state.lock().expect("state lock");
        state.learner.replay_len = self.learner.replay().len() as u64;
    }

    fn update(&mut self) {
        let interval = self.options.config.train.metrics_interval.max(1);
        let want_metrics = (self.learner.agent().updates() + 1).is_multiple_of(interval);
        let outcome = self.learner.update(want_metrics);
        let updates = self.learner.agent().updates();
        let counts = self.learner.agent_mut().take_selection_counts();
        {
            let mut state = self.shared.state.lock().expect("state lock");
            state.learner.updates = updates;
            if state.learner.selection_counts.len() != counts.len() {
                state.learner.selection_counts = vec![0; counts.len()];
            }
            for (total, c) in state.learner.selection_counts.iter_mut().zip(&counts) {
                *total += c;
            }
            if let Some(metrics) = outcome.metrics {
                state.learner.metrics = metrics;
                let env_steps = state.counters.env_steps;
                let row = rewardmux_learn::metrics::UpdateRecord { update: updates, env_steps, metrics };
                if let Ok(line) = serde_json::to_string(&row) {
                    let _ = writeln!(self.updates_jsonl, "{line}");
                }
            }
        }
        if updates.is_multiple_of(self.options.publish_every.max(1)) {
            self.publish_weights(false);
        }
        if self.options.checkpoint_every > 0
            && updates.is_multiple_of(self.options.checkpoint_every)
            && let Err(e) = self.checkpoint()
        {
            tracing::error!("periodic checkpoint failed: {e}");
        }
    }

    fn publish_weights(&mut self, finished: bool) {
        let mut params = Vec::new();
        self.learner.agent().policy_weights(&mut params);
        let version = {
            let mut state = self.shared.state.lock().expect("state lock");
            state.counters.weights_version += 1;
            state.counters.weights_version
        };
        self.publish.send_replace(Arc::new(v1::Weights { version, params, finished }));
    }

    fn checkpoint(&mut self) -> Result<(PathBuf, u64), ServiceError> {
        let updates = self.learner.agent().updates();
        let file = {
            let mut state = self.shared.state.lock().expect("state lock");
            state.episodes_csv.flush().map_err(|e| ServiceError::Internal(e.to_string()))?;
            ServiceFile { counters: state.counters.clone(), limiter: self.shared.limiter.state() }
        };
        self.updates_jsonl.flush().map_err(|e| ServiceError::Internal(e.to_string()))?;
        let path = write_checkpoint(&self.checkpoints, updates, |dir| {
            self.learner.save(dir)?;
            std::fs::write(dir.join("service.json"), serde_json::to_vec(&file)?)?;
            Ok(())
        })?;
        if self.options.keep_checkpoints > 0 {
            prune_checkpoints(&self.checkpoints, self.options.keep_checkpoints)?;
        }
        Ok((path, updates))
    }
}

fn open_append(path: &Path, header: Option<&str>) -> Result<std::io::BufWriter<std::fs::File>, ServiceError> {
    let fresh = !path.exists();
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| ServiceError::Setup(format!("opening {}: {e}", path.display())))?;
    let mut writer = std::io::BufWriter::new(file);
    if let (true, Some(h)) = (fresh, header) {
        writeln!(writer, "{h}").map_err(|e| ServiceError::Setup(e.to_string()))?;
    }
    Ok(writer)
}

/// The learner's Prometheus metrics (`rewardmux_*`), read from its status at scrape time.
#[derive(Clone)]
pub struct LearnerMetrics {
    shared: Arc<Shared>,
    signal_names: Vec<String>,
}

impl std::fmt::Debug for LearnerMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnerMetrics").field("signal_names", &self.signal_names).finish()
    }
}

impl prometheus_client::collector::Collector for LearnerMetrics {
    fn encode(&self, mut encoder: prometheus_client::encoding::DescriptorEncoder<'_>) -> std::fmt::Result {
        let s = self.shared.status();
        let waits = self.shared.limiter.wait_stats();
        let mut f = crate::metrics::Families::new(&mut encoder, "rewardmux_");
        f.counter("env_steps", "Transitions ingested into replay (environment steps of all workers)", s.env_steps)?;
        f.counter("updates", "Gradient updates", s.updates)?;
        f.counter("episodes", "Episodes the workers finished", s.episodes)?;
        f.counter(
            "rejected_batches",
            "Transition batches refused (malformed, unknown or stale worker)",
            s.rejected_batches,
        )?;
        f.gauge("replay_size", "Transitions in replay", s.replay_len as f64)?;
        f.gauge("replay_capacity", "Replay capacity in transitions", s.replay_capacity as f64)?;
        let fill = if s.replay_capacity > 0 { s.replay_len as f64 / s.replay_capacity as f64 } else { 0.0 };
        f.gauge("replay_fill_ratio", "Replay size over capacity", fill)?;
        f.gauge("weights_version", "Version of the newest published policy weights", s.weights_version as f64)?;
        let connected = s.workers.iter().filter(|w| w.connected).count();
        f.gauge("workers_connected", "Workers registered and streaming", connected as f64)?;
        f.labelled_gauge(
            "policy_lag_versions",
            "Weights versions the oldest policy behind a worker's latest batch is behind the newest",
            "worker",
            s.workers
                .iter()
                .filter(|w| w.connected)
                .map(|w| (format!("{}/{}", w.worker_id, w.name), w.policy_lag as f64)),
        )?;
        f.counter(
            "rate_limiter_insert_waits",
            "Transition batches that waited for the rate limiter",
            waits.insert_waits,
        )?;
        f.seconds_counter(
            "rate_limiter_insert_wait",
            "Time transition batches waited for the rate limiter",
            waits.insert_wait_seconds,
        )?;
        f.counter("rate_limiter_sample_waits", "Updates that waited for the rate limiter", waits.sample_waits)?;
        f.seconds_counter(
            "rate_limiter_sample_wait",
            "Time updates waited for the rate limiter",
            waits.sample_wait_seconds,
        )?;
        f.labelled_gauge(
            "selection_fraction",
            "Share of trained transitions for which the selector chose each signal (select strategy)",
            "signal",
            self.signal_names.iter().cloned().zip(s.selection_fraction.iter().copied()),
        )?;
        f.gauge("mean_return", "50-episode moving average of the environment's own return", s.recent_mean_return)?;
        f.gauge("td_loss", "TD loss of the latest reported update", s.td_loss)
    }
}

/// A learner bound and ready: its address, and a future that serves until shutdown.
pub struct RunningLearner {
    /// The address it listens on (useful with port 0).
    pub addr: SocketAddr,
    /// Its Prometheus metrics, for [`crate::metrics::serve_metrics`].
    pub metrics: LearnerMetrics,
    /// Serves until the cancellation token fires, the budget is reached, or a `Shutdown` RPC.
    pub serve: Pin<Box<dyn std::future::Future<Output = Result<(), ServiceError>> + Send>>,
    thread: std::thread::JoinHandle<()>,
}

impl RunningLearner {
    /// Serves to the end and waits for the learner thread (and its final checkpoint).
    pub async fn run(self) -> Result<(), ServiceError> {
        let served = self.serve.await;
        let thread = self.thread;
        tokio::task::spawn_blocking(move || thread.join()).await.ok();
        served
    }
}

/// Binds `listen`, restores the run if asked, starts the learner thread and returns the server future.
pub async fn start_learner(
    options: LearnerOptions,
    listen: SocketAddr,
    cancel: CancellationToken,
) -> Result<RunningLearner, ServiceError> {
    let config = options.config.clone();
    config.validate().map_err(|e| ServiceError::Setup(e.to_string()))?;
    let defs = config.signals.definitions().map_err(|e| ServiceError::Setup(e.to_string()))?;
    let signals = SignalSet::compile(&config.env.id, &defs).map_err(|e| ServiceError::Setup(e.to_string()))?;
    let env = make(&config.env).map_err(|e| ServiceError::Setup(e.to_string()))?;
    let obs_dim = env.observation_space().flat_dim();
    let action_space = env.action_space().clone();
    let mut learner = Learner::new(&config, obs_dim, &action_space, signals.len());
    let train = &config.train;
    let limiter = Arc::new(
        RateLimiter::new(train.replay_ratio, train.learning_starts as u64, train.replay_ratio * RATE_LIMITER_SLACK)
            .map_err(|e| ServiceError::Setup(e.to_string()))?,
    );
    std::fs::create_dir_all(&options.run_dir).map_err(|e| ServiceError::Setup(e.to_string()))?;
    let checkpoints = options.run_dir.join("checkpoints");
    if !options.resume && has_checkpoint(&checkpoints) {
        return Err(ServiceError::Setup(format!(
            "{} already holds a run: continue it with --resume {0} or choose another --run-dir",
            options.run_dir.display()
        )));
    }
    let mut counters = Counters::default();
    if options.resume {
        let folder = latest_checkpoint(&checkpoints).map_err(|e| ServiceError::Setup(e.to_string()))?;
        learner.load(&folder).map_err(|e| ServiceError::Setup(format!("resuming from {}: {e}", folder.display())))?;
        let file: ServiceFile = serde_json::from_slice(
            &std::fs::read(folder.join("service.json")).map_err(|e| ServiceError::Setup(e.to_string()))?,
        )
        .map_err(|e| ServiceError::Setup(e.to_string()))?;
        limiter.restore(file.limiter);
        counters = file.counters;
    }
    let mut params = Vec::new();
    learner.agent().policy_weights(&mut params);
    counters.weights_version += 1;
    let (publish, weights) =
        watch::channel(Arc::new(v1::Weights { version: counters.weights_version, params, finished: false }));
    let (command_tx, command_rx) = std::sync::mpsc::channel();
    let episodes_csv = open_append(
        &options.run_dir.join("episodes.csv"),
        Some("episode,env_steps,env_return,length,worker,weights_version"),
    )?;
    let updates_jsonl = open_append(&options.run_dir.join("updates.jsonl"), None)?;
    let config_toml = toml::to_string(&config).map_err(|e| ServiceError::Setup(e.to_string()))?;
    std::fs::write(options.run_dir.join("config.toml"), &config_toml)
        .map_err(|e| ServiceError::Setup(e.to_string()))?;
    let shared = Arc::new(Shared {
        shape: BatchShape {
            obs_dim,
            action_space,
            num_signals: signals.len(),
            max_transitions: options.max_batch_transitions,
        },
        config,
        config_toml,
        limiter,
        commands: Mutex::new(command_tx),
        weights,
        state: Mutex::new(State {
            learner: LearnerSide {
                updates: learner.agent().updates(),
                replay_len: learner.replay().len() as u64,
                replay_capacity: learner.replay().capacity() as u64,
                ..Default::default()
            },
            rates: Rates {
                at: Instant::now(),
                env_steps: counters.env_steps,
                updates: learner.agent().updates(),
                ingest_per_s: 0.0,
                updates_per_s: 0.0,
            },
            counters,
            workers: BTreeMap::new(),
            episodes_csv,
        }),
        insert_timeout: options.insert_timeout,
        cancel: cancel.clone(),
    });
    let thread = {
        let worker = LearnerThread {
            learner,
            shared: shared.clone(),
            commands: command_rx,
            publish,
            checkpoints,
            updates_jsonl,
            options: options.clone(),
        };
        std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || worker.run())
            .map_err(|e| ServiceError::Setup(e.to_string()))?
    };

    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|e| ServiceError::Setup(format!("binding {listen}: {e}")))?;
    let addr = listener.local_addr().map_err(|e| ServiceError::Setup(e.to_string()))?;
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<LearnerServer<LearnerService>>().await;
    let reflection = crate::reflection_service()?;
    let auth = RequireToken::new(options.token.clone());
    let metrics = LearnerMetrics { shared: shared.clone(), signal_names: signals.names().map(str::to_owned).collect() };
    let service = LearnerServer::new(LearnerService { shared })
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = tonic::transport::Server::builder();
    if let Some((cert, key)) = &options.tls {
        let read =
            |p: &PathBuf| std::fs::read(p).map_err(|e| ServiceError::Setup(format!("reading {}: {e}", p.display())));
        let identity = tonic::transport::Identity::from_pem(read(cert)?, read(key)?);
        builder = builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))?;
    }
    let router = builder
        .initial_stream_window_size(STREAM_WINDOW_BYTES)
        .initial_connection_window_size(CONNECTION_WINDOW_BYTES)
        .add_service(health)
        .add_service(tonic::service::interceptor::InterceptedService::new(service, auth.clone()))
        .add_service(tonic::service::interceptor::InterceptedService::new(reflection, auth));
    let serve = async move {
        router
            .serve_with_incoming_shutdown(TcpListenerStream::new(listener), async move { cancel.cancelled().await })
            .await
            .map_err(ServiceError::from)
    };
    Ok(RunningLearner { addr, metrics, serve: Box::pin(serve), thread })
}
