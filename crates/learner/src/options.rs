//! Runtime settings of a learner: where it writes, how it serves, how often it checkpoints. The
//! hyperparameters are in the run config.

use std::path::PathBuf;
use std::time::Duration;

use rewardmux_actor::RunConfig;

/// The defaults of the options `rewardmux learner` has flags for (its `--help` shows them).
pub mod defaults {
    /// [`super::LearnerOptions::checkpoint_every`].
    pub const CHECKPOINT_EVERY: u64 = 5000;
    /// [`super::LearnerOptions::keep_checkpoints`].
    pub const KEEP_CHECKPOINTS: usize = 3;
    /// [`super::LearnerOptions::max_workers`].
    pub const MAX_WORKERS: usize = 256;
    /// [`super::LearnerOptions::max_workers_per_peer`].
    pub const MAX_WORKERS_PER_PEER: usize = 64;
    /// [`super::LearnerOptions::max_connections`].
    pub const MAX_CONNECTIONS: u32 = 1024;
    /// [`super::LearnerOptions::max_connections_per_peer`].
    pub const MAX_CONNECTIONS_PER_PEER: u32 = 64;
    /// [`super::LearnerOptions::stall_limit`], in seconds.
    pub const STALL_SECONDS: u64 = 30;
    /// [`super::LearnerOptions::worker_idle`], in seconds.
    pub const WORKER_IDLE_SECONDS: u64 = 120;
}

/// Runtime settings of the learner (the hyperparameters are in the run config).
#[derive(Debug, Clone)]
pub struct LearnerOptions {
    /// The run.
    pub config: RunConfig,
    /// Run folder (`rewardmux_learn::run_dir`'s layout).
    pub run_dir: PathBuf,
    /// Continue from `run_dir/checkpoints/latest`.
    pub resume: bool,
    /// Bearer token required on every RPC but health.
    pub token: Option<String>,
    /// Operator token: when set, Shutdown and Checkpoint require it instead of `token`, so a worker
    /// (which holds `token`) cannot stop or checkpoint the run.
    pub admin_token: Option<String>,
    /// Serve a non-loopback address without `admin_token`, any worker being able to stop the run.
    pub any_worker_may_stop_the_run: bool,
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
    /// Most registered workers held at once; a registration past it is refused (RESOURCE_EXHAUSTED).
    pub max_workers: usize,
    /// How long the learner thread may show no sign of life (a checkpoint of a large replay takes
    /// seconds) before health turns NOT_SERVING.
    pub stall_limit: Duration,
    /// Most registered workers held at once that registered from one address.
    pub max_workers_per_peer: usize,
    /// Most connections open at once (see `rewardmux_service::connections`).
    pub max_connections: usize,
    /// Most connections open at once from one IP address.
    pub max_connections_per_peer: usize,
    /// How long a registered worker is kept after it last registered or sent transitions (an open
    /// stream does not keep it).
    pub worker_idle: Duration,
}

impl LearnerOptions {
    /// Options with the defaults for `config` writing to `run_dir`.
    pub fn new(config: RunConfig, run_dir: PathBuf) -> Self {
        Self {
            config,
            run_dir,
            resume: false,
            token: None,
            admin_token: None,
            any_worker_may_stop_the_run: false,
            tls: None,
            checkpoint_every: defaults::CHECKPOINT_EVERY,
            keep_checkpoints: defaults::KEEP_CHECKPOINTS,
            publish_every: 10,
            max_batch_transitions: 4096,
            insert_timeout: Duration::from_secs(30),
            max_workers: defaults::MAX_WORKERS,
            max_workers_per_peer: defaults::MAX_WORKERS_PER_PEER,
            max_connections: defaults::MAX_CONNECTIONS as usize,
            max_connections_per_peer: defaults::MAX_CONNECTIONS_PER_PEER as usize,
            stall_limit: Duration::from_secs(defaults::STALL_SECONDS),
            worker_idle: Duration::from_secs(defaults::WORKER_IDLE_SECONDS),
        }
    }
}
