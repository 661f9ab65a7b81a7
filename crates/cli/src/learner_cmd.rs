//! `rewardmux learner`: its flags and how they become the learner's options.

use std::net::SocketAddr;
use std::path::PathBuf;

use rewardmux_learner::{LearnerOptions, defaults};
use rewardmux_service::auth::load_token;
use rewardmux_service::transport::DEFAULT_PORT;
use rewardmux_worker::TOKEN_ENV;

use crate::{config_cmd, service_cmd};

/// Where `rewardmux learner` reads the operator token from without --admin-token-file.
const ADMIN_TOKEN_ENV: &str = "REWARDMUX_ADMIN_TOKEN";

/// The flags of `rewardmux learner`.
#[derive(clap::Args)]
pub struct LearnerFlags {
    /// Run config (TOML).
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    overrides: config_cmd::Overrides,
    /// Address to listen on (port 0 picks a free port; the first stdout line names it).
    #[arg(long, default_value_t = SocketAddr::from(([127, 0, 0, 1], DEFAULT_PORT)))]
    listen: SocketAddr,
    /// Run folder for metrics and checkpoints (a fresh run), as for run, train and experiment
    /// (`--run-dir`, its earlier name, still works).
    #[arg(long = "out", alias = "run-dir", default_value = "runs/learner", conflicts_with = "resume")]
    run_dir: PathBuf,
    /// Continue the run in this folder from its latest checkpoint.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// With --out: continue from its latest checkpoint when it has one, else start there (for
    /// supervisors such as Kubernetes that restart the same command).
    #[arg(long, conflicts_with = "resume")]
    auto_resume: bool,
    /// Serve Prometheus metrics over HTTP at /metrics on this address (off unless given).
    #[arg(long)]
    metrics_listen: Option<SocketAddr>,
    /// File holding the bearer token clients must send (else $REWARDMUX_TOKEN, else none).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Updates between periodic checkpoints (0: only on shutdown and request).
    #[arg(long, default_value_t = defaults::CHECKPOINT_EVERY)]
    checkpoint_every: u64,
    /// Checkpoints kept on disk, newest first (0: all).
    #[arg(long, default_value_t = defaults::KEEP_CHECKPOINTS)]
    keep_checkpoints: usize,
    /// Serve TLS with this PEM certificate chain (needs --tls-key).
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// The PEM private key of --tls-cert.
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// File holding an operator token: when given, Shutdown and Checkpoint need it, and the worker
    /// token (--token-file) no longer suffices for them (else $REWARDMUX_ADMIN_TOKEN, else none).
    #[arg(long)]
    admin_token_file: Option<PathBuf>,
    /// Serve a non-loopback --listen without an operator token, though any worker may then call
    /// Shutdown and Checkpoint (refused otherwise).
    #[arg(long)]
    any_worker_may_stop_the_run: bool,
    /// Most registered workers held at once; past it a registration is refused.
    #[arg(long, default_value_t = defaults::MAX_WORKERS)]
    max_workers: usize,
    /// Most registered workers held at once that registered from one address (a proxy or ingress in
    /// front of the learner makes every worker one address: raise it to --max-workers there).
    #[arg(long, default_value_t = defaults::MAX_WORKERS_PER_PEER)]
    max_workers_per_peer: usize,
    /// Most connections open at once; one past it is closed as it is accepted. A connection that has
    /// not sent its HTTP/2 preface 10 s after connecting is closed, so idle ones cannot hold the slots.
    #[arg(long, default_value_t = defaults::MAX_CONNECTIONS, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_connections: u32,
    /// Most connections open at once from one IP address, so that one address (idle or not) cannot
    /// hold every slot; behind a proxy every worker is one address: raise it to --max-connections there.
    #[arg(long, default_value_t = defaults::MAX_CONNECTIONS_PER_PEER, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    max_connections_per_peer: u32,
    /// Seconds the learner thread may show no sign of life before health turns NOT_SERVING (probes
    /// then restart a stuck learner).
    #[arg(long, default_value_t = defaults::STALL_SECONDS)]
    stall_seconds: u64,
    /// Seconds a registered worker is kept after it last registered or sent transitions; an open
    /// stream alone does not keep it. A killed worker's slot is free after it: at 120 s, a worker
    /// crash-looping on one host every 2 s stays under the per-peer cap.
    #[arg(long, default_value_t = defaults::WORKER_IDLE_SECONDS)]
    worker_idle_seconds: u64,
}

/// `rewardmux learner`: reads the config, resolves `--resume`/`--auto-resume`, serves.
pub fn learner(flags: LearnerFlags) -> anyhow::Result<()> {
    let config = config_cmd::load(Some(&flags.config), &flags.overrides)?;
    let (run_dir, resume) = match flags.resume {
        Some(dir) => (dir, true),
        None => {
            let checkpoints = flags.run_dir.join(rewardmux_learn::run_dir::CHECKPOINTS_DIR);
            let checkpointed = rewardmux_learn::run_dir::has_checkpoint(&checkpoints);
            (flags.run_dir, flags.auto_resume && checkpointed)
        }
    };
    let options = LearnerOptions {
        resume,
        token: load_token(flags.token_file.as_deref(), TOKEN_ENV)?,
        admin_token: load_token(flags.admin_token_file.as_deref(), ADMIN_TOKEN_ENV)?,
        any_worker_may_stop_the_run: flags.any_worker_may_stop_the_run,
        tls: flags.tls_cert.zip(flags.tls_key),
        checkpoint_every: flags.checkpoint_every,
        keep_checkpoints: flags.keep_checkpoints,
        max_workers: flags.max_workers,
        max_workers_per_peer: flags.max_workers_per_peer,
        max_connections: flags.max_connections as usize,
        max_connections_per_peer: flags.max_connections_per_peer as usize,
        stall_limit: std::time::Duration::from_secs(flags.stall_seconds),
        worker_idle: std::time::Duration::from_secs(flags.worker_idle_seconds),
        ..LearnerOptions::new(config, run_dir)
    };
    service_cmd::learner(options, flags.listen, flags.metrics_listen)
}
