//! Builds a learner from its options: the only place that reads the run config. It restores a run if
//! asked, starts the learner thread with explicit values, and binds the gRPC server.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::{Arc, Mutex};

use crate::validate::BatchShape;
use rewardmux_learn::run_dir::{
    CHECKPOINTS_DIR, CONFIG_FILE, RunWriter, has_checkpoint, load_newest_checkpoint, open_checkpoint,
};
use rewardmux_learn::table::Pace;
use rewardmux_learn::{Learner, Progress};
use rewardmux_proto::v1::learner_server::LearnerServer;
use rewardmux_service::ServiceError;
use rewardmux_service::auth::{RequireToken, Vouched};
use rewardmux_service::connections::admitted_incoming;
use rewardmux_service::transport::{
    CONNECTION_WINDOW_BYTES, MAX_MESSAGE_BYTES, STREAM_WINDOW_BYTES, reflection_services, server_builder,
};
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;

use crate::metrics::LearnerMetrics;
use crate::rpc::LearnerService;
use crate::state::{LearnerFigures, Rates, ServiceCounters, Shared, State, WorkerRegistry};
use crate::thread::{LearnerThread, Schedule, ServiceFile};
use crate::{LearnerError, LearnerOptions, status};

/// How long a TLS handshake may take before the connection is closed.
pub const TLS_HANDSHAKE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// How long a stopped learner waits for its clients to close their streams before it closes them.
pub const SHUTDOWN_DRAIN: std::time::Duration = std::time::Duration::from_secs(5);

/// A learner bound and ready: its address, and a future that serves until shutdown.
pub struct RunningLearner {
    /// The address it listens on (useful with port 0).
    pub addr: SocketAddr,
    /// Its Prometheus metrics, for `rewardmux_service::metrics::serve_metrics`.
    pub metrics: LearnerMetrics,
    /// Serves until the cancellation token fires, the budget is reached, or a `Shutdown` RPC.
    pub serve: Pin<Box<dyn std::future::Future<Output = Result<(), ServiceError>> + Send>>,
    thread: std::thread::JoinHandle<()>,
    shared: Arc<Shared>,
    /// Held until the learner thread has written its last file.
    run_lock: rewardmux_learn::run_dir::RunLock,
}

impl RunningLearner {
    /// Serves to the end and waits for the learner thread (and its final checkpoint).
    pub async fn run(self) -> Result<(), LearnerError> {
        let served = self.serve.await;
        let thread = self.thread;
        match tokio::task::spawn_blocking(move || thread.join()).await {
            Ok(Ok(())) => {}
            Ok(Err(_)) => tracing::error!("the learner thread panicked"),
            Err(e) => tracing::error!("waiting for the learner thread failed: {e}"),
        }
        drop(self.run_lock);
        if self.shared.failed.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(LearnerError::Failed);
        }
        Ok(served?)
    }
}

/// Restores `learner` (its progress and its table's counters included) and the counters from the run
/// folder's latest checkpoint (and cuts its row files back to it), or checks that the folder holds no
/// run yet; returns a copy of the progress for the status and the counters.
fn restore_or_start(
    options: &LearnerOptions,
    learner: &mut Learner,
) -> Result<(Progress, ServiceCounters), LearnerError> {
    let checkpoints = options.run_dir.join(CHECKPOINTS_DIR);
    if !options.resume {
        if has_checkpoint(&checkpoints) {
            return Err(rewardmux_learn::LearnError::RunExists(options.run_dir.clone()).into());
        }
        return Ok(Default::default());
    }
    check_resumed_config(options)?;
    let (file, _, note) = load_newest_checkpoint(&checkpoints, |folder| {
        learner.load(folder)?;
        Ok(serde_json::from_slice::<ServiceFile>(&std::fs::read(folder.join("service.json"))?)?)
    })?;
    if let Some(note) = note {
        tracing::warn!("{note}");
    }
    if let Some(why) = &file.written_after_failure {
        tracing::warn!("resuming from the checkpoint a failed learner thread wrote ({why}): its last complete update");
    }
    // A checkpoint from before the table kept the lockstep credit has it among the counters.
    let mut table = file.limiter;
    if file.counters.update_credit != 0.0 {
        table.credit = file.counters.update_credit;
    }
    learner.table().restore(table);
    RunWriter::truncate(&options.run_dir, file.progress.episodes, learner.agent().updates())
        .map_err(rewardmux_learn::LearnError::from)?;
    learner.restore_progress(file.progress.clone());
    Ok((file.progress, file.counters))
}

/// Refuses to resume a run with a config that differs from the one it was trained with, but for the
/// budget (continuing a run further, or stopping it sooner, changes nothing else).
fn check_resumed_config(options: &LearnerOptions) -> Result<(), LearnerError> {
    let saved = rewardmux_learn::config_file::check_resumable(&options.run_dir, &options.config)?;
    if saved.train.budget != options.config.train.budget {
        tracing::info!(from = ?saved.train.budget, to = ?options.config.train.budget, "resuming with another budget");
    }
    Ok(())
}

/// The progress and update count a finished (or stopped) run's latest checkpoint holds.
pub fn final_progress(run_dir: &Path) -> Result<(Progress, u64), LearnerError> {
    let (folder, _) = open_checkpoint(&run_dir.join(CHECKPOINTS_DIR))?;
    let path = folder.join("service.json");
    let text = std::fs::read(&path).map_err(ServiceError::read(path))?;
    let file: ServiceFile = serde_json::from_slice(&text).map_err(rewardmux_learn::LearnError::from)?;
    Ok((file.progress, file.updates))
}

fn write_file(path: PathBuf, text: &str) -> Result<(), LearnerError> {
    // Rewritten on every start: in place, a kill mid-write would leave a config no resume can read.
    rewardmux_learn::run_dir::write_atomically(&path, text.as_bytes())
        .map_err(|source| LearnerError::Write { path, source })
}

/// A learner others can reach must not let every holder of the worker token stop or checkpoint the
/// run: on an address that is not loopback it needs an operator token, unless the caller said in words
/// that any worker may ([`LearnerOptions::any_worker_may_stop_the_run`]).
fn check_exposure(options: &LearnerOptions, listen: SocketAddr) -> Result<(), LearnerError> {
    if listen.ip().is_loopback() || options.admin_token.is_some() || options.any_worker_may_stop_the_run {
        return Ok(());
    }
    Err(ServiceError::Exposed(format!(
        "{listen} without an operator token: any worker could call Shutdown and Checkpoint. Give \
         --admin-token-file (or $REWARDMUX_ADMIN_TOKEN), listen on 127.0.0.1, or pass \
         --any-worker-may-stop-the-run"
    ))
    .into())
}

/// Binds `listen`, restores the run if asked, starts the learner thread and returns the server future.
pub async fn start_learner(
    options: LearnerOptions,
    listen: SocketAddr,
    cancel: CancellationToken,
) -> Result<RunningLearner, LearnerError> {
    let mut options = options;
    check_exposure(&options, listen)?;
    options.config = rewardmux_learn::normalize(options.config).map_err(ServiceError::from)?;
    let config = &options.config;
    config.validate().map_err(ServiceError::from)?;
    let environment = config.environment_shape().map_err(ServiceError::from)?;
    let shape = BatchShape {
        obs_dim: environment.obs_dim,
        action_space: environment.action_space.clone(),
        num_signals: environment.signal_names.len(),
        max_transitions: options.max_batch_transitions,
        max_abs_value: config.train.max_abs_value as f32,
    };
    let train = &config.train;
    let pace = Pace::of(train);
    let mut learner = Learner::new(config, shape.obs_dim, &shape.action_space, shape.num_signals, pace)?;
    std::fs::create_dir_all(&options.run_dir)
        .map_err(|source| LearnerError::Write { path: options.run_dir.clone(), source })?;
    // Before anything of the folder is read or cut back: a second learner on it must change nothing.
    let run_lock = rewardmux_learn::run_dir::lock(&options.run_dir)?;
    let (progress, mut counters) = restore_or_start(&options, &mut learner)?;
    let mut params = Vec::new();
    learner.agent().policy_weights(&mut params);
    counters.weights_version += 1;
    let (publish, weights) = watch::channel(Arc::new(status::weights(counters.weights_version, params, false)));
    let writer = RunWriter::open(&options.run_dir, &environment.signal_names, options.resume)
        .map_err(rewardmux_learn::LearnError::from)?;
    let config_toml = toml::to_string(config)?;
    write_file(options.run_dir.join(CONFIG_FILE), &config_toml)?;
    let (command_tx, command_rx) = std::sync::mpsc::channel();
    let shared = Arc::new(Shared {
        acting_toml: config.for_workers(&learner.agent().acting()),
        seed: train.seed,
        shape,
        limiter: learner.table().limiter().clone(),
        commands: Mutex::new(command_tx),
        weights,
        state: Mutex::new(starting_state(&options, &learner, progress, counters)),
        insert_timeout: options.insert_timeout,
        cancel: cancel.clone(),
        environment,
        num_envs: train.num_envs as u32,
        admin_token: options.admin_token.clone(),
        failed: Default::default(),
        failure: Default::default(),
        status_cache: Default::default(),
        status_watchers: Arc::new(tokio::sync::Semaphore::new(crate::snapshot::MAX_STATUS_WATCHERS)),
        heartbeat: crate::state::unix_ms().into(),
        stall_limit: options.stall_limit,
    });
    let schedule = schedule_of(&options);
    let checkpoints = options.run_dir.join(CHECKPOINTS_DIR);
    let thread = LearnerThread {
        learner,
        shared: shared.clone(),
        commands: command_rx,
        publish,
        checkpoints,
        writer,
        schedule,
        last_checkpoint: None,
        checkpoint_due: false,
    };
    let thread =
        rewardmux_learn::threads::spawn_torch_thread("learner", move || thread.run()).map_err(LearnerError::Thread)?;
    let connections =
        Connections { listen, max: options.max_connections, max_per_peer: options.max_connections_per_peer };
    let (addr, serve) =
        serve_grpc(shared.clone(), connections, options.token.clone(), options.tls.as_ref(), cancel).await?;
    Ok(RunningLearner { addr, metrics: LearnerMetrics::new(shared.clone()), serve, thread, shared, run_lock })
}

/// The state a run starts with: its restored progress and counters, the learner's figures, no workers.
fn starting_state(options: &LearnerOptions, learner: &Learner, progress: Progress, counters: ServiceCounters) -> State {
    let figures = LearnerFigures {
        updates: learner.agent().updates(),
        replay_len: learner.replay().len() as u64,
        replay_capacity: learner.replay().capacity() as u64,
        ..Default::default()
    };
    let idle_ms = options.worker_idle.as_millis() as u64;
    State {
        rates: Rates::starting(progress.env_steps, figures.updates),
        progress,
        counters,
        learner: figures,
        workers: WorkerRegistry::new(options.max_workers, options.max_workers_per_peer, idle_ms),
    }
}

/// The learner thread's schedule, from the run's `[train]` and the service's options.
fn schedule_of(options: &LearnerOptions) -> Schedule {
    let train = &options.config.train;
    Schedule {
        budget: train.budget,
        logs: rewardmux_learn::learner::UpdateLogs::of(train),
        publish_every: options.publish_every,
        checkpoint_every: options.checkpoint_every,
        keep_checkpoints: options.keep_checkpoints,
    }
}

/// Health follows the learner thread: NOT_SERVING for good once it failed, and for as long as it has
/// shown no sign of life for `stall_limit` (a thread stuck in a write or a lock would otherwise look
/// healthy to every probe); SERVING again when it beats again.
async fn follow_health(shared: Arc<Shared>, reporter: tonic_health::server::HealthReporter, cancel: CancellationToken) {
    let set = |status| {
        let reporter = reporter.clone();
        async move {
            // The service's own name and the empty one a Kubernetes gRPC probe asks about.
            reporter
                .set_service_status(<LearnerServer<LearnerService> as tonic::server::NamedService>::NAME, status)
                .await;
            reporter.set_service_status("", status).await;
        }
    };
    let mut ticker = tokio::time::interval(std::time::Duration::from_millis(250));
    let mut stalled = false;
    loop {
        tokio::select! {
            () = shared.failure.notified() => return set(tonic_health::ServingStatus::NotServing).await,
            () = cancel.cancelled() => return,
            _ = ticker.tick() => {}
        }
        let silent_ms =
            crate::state::unix_ms().saturating_sub(shared.heartbeat.load(std::sync::atomic::Ordering::Relaxed));
        let now_stalled = silent_ms > shared.stall_limit.as_millis() as u64;
        if now_stalled != stalled {
            stalled = now_stalled;
            if stalled {
                tracing::error!("the learner thread has shown no sign of life for {silent_ms} ms: NOT_SERVING");
                set(tonic_health::ServingStatus::NotServing).await;
            } else {
                tracing::warn!("the learner thread is alive again: SERVING");
                set(tonic_health::ServingStatus::Serving).await;
            }
        }
    }
}

type ServeFuture = Pin<Box<dyn std::future::Future<Output = Result<(), ServiceError>> + Send>>;

/// Where the learner serves, and how many connections it admits at once.
struct Connections {
    listen: SocketAddr,
    max: usize,
    max_per_peer: usize,
}

/// Binds `listen` and returns the address and the server future: health, the learner service and
/// reflection, the last two behind the token.
async fn serve_grpc(
    shared: Arc<Shared>,
    Connections { listen, max: max_connections, max_per_peer }: Connections,
    token: Option<String>,
    tls: Option<&(PathBuf, PathBuf)>,
    cancel: CancellationToken,
) -> Result<(SocketAddr, ServeFuture), ServiceError> {
    let listener = tokio::net::TcpListener::bind(listen).await.map_err(ServiceError::bind(listen))?;
    let addr = listener.local_addr().map_err(ServiceError::bind(listen))?;
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<LearnerServer<LearnerService>>().await;
    tokio::spawn(follow_health(shared.clone(), health_reporter, cancel.clone()));
    let vouched = Vouched::default();
    let auth = RequireToken::new(token).also_accepting(shared.admin_token.clone()).vouching(vouched.clone());
    let served = [<LearnerServer<LearnerService> as tonic::server::NamedService>::NAME];
    let (reflection, reflection_v1alpha) = reflection_services(&served)?;
    let decoding_limit = shared.shape.max_wire_bytes().min(MAX_MESSAGE_BYTES);
    let service = LearnerServer::new(LearnerService::new(shared))
        .max_decoding_message_size(decoding_limit)
        .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let mut builder = server_builder();
    if let Some((cert, key)) = tls {
        let read = |p: &Path| std::fs::read(p).map_err(ServiceError::read(p));
        let identity = tonic::transport::Identity::from_pem(read(cert)?, read(key)?);
        // A peer that opens a connection and never finishes its handshake holds nothing for long.
        let tls = tonic::transport::ServerTlsConfig::new().identity(identity).timeout(TLS_HANDSHAKE_TIMEOUT);
        builder = builder.tls_config(tls)?;
    }
    let router = builder
        .initial_stream_window_size(STREAM_WINDOW_BYTES)
        .initial_connection_window_size(CONNECTION_WINDOW_BYTES)
        .add_service(health)
        .add_service(InterceptedService::new(service, auth.clone()))
        .add_service(InterceptedService::new(reflection, auth.clone()))
        .add_service(InterceptedService::new(reflection_v1alpha, auth));
    let serve = async move {
        let stopped = cancel.clone();
        let serving = router.serve_with_incoming_shutdown(
            admitted_incoming(listener, max_connections, max_per_peer, Some(vouched)),
            async move { stopped.cancelled().await },
        );
        // A graceful shutdown waits for every open stream, and a client that never closes one (a
        // reflection stream, say) kept a stopped learner alive for good: it gets SHUTDOWN_DRAIN.
        let drain_over = async {
            cancel.cancelled().await;
            tokio::time::sleep(SHUTDOWN_DRAIN).await;
        };
        tokio::select! {
            served = serving => served.map_err(ServiceError::from),
            () = drain_over => {
                tracing::warn!("streams still open {SHUTDOWN_DRAIN:?} after the learner stopped: closing them");
                Ok(())
            }
        }
    };
    Ok((addr, Box::pin(serve)))
}
