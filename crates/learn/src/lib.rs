//! The learning core of rewardmux: networks, replay, the value learners on libtorch (DQN, DDPG, TD3, SAC;
//! one module each in [`agent`], registered in one list), and the
//! reward-adaptation strategies (`none`, `sum`, the paper's `select`, Fu et al.'s `asr`, and the
//! `random` control; one module each in [`strategy`]), with a transport-free trainer. No network code: the gRPC learner drives the same [`Agent`] and
//! [`ReplayBuffer`].
//!
//! Main types: `rewardmux_actor::RunConfig` (what to train), [`Trainer`] (the single-process loop), [`Agent`] (networks
//! and one update), [`ReplayBuffer`], the strategies in [`strategy`].
//!
//! ```no_run
//! use rewardmux_actor::RunConfig;
//! use rewardmux_learn::{Trainer, threads};
//!
//! threads::init_torch_threads(Default::default());
//! let config = RunConfig::from_toml(r#"
//!     signals = "paper-cartpole"
//!     [env]
//!     id = "CartPole-v1"
//!     [agent]
//!     kind = "dqn"
//!     [strategy]
//!     kind = "select"
//!     [train]
//!     budget = { episodes = 200 }
//! "#).unwrap();
//! let summary = Trainer::new(config).unwrap().run(|_| {}).unwrap();
//! println!("{:?}", summary.convergence);
//! ```
#![deny(missing_docs)]

pub mod agent;
pub mod arithmetic;
mod checkpoint;
pub mod config_file;
pub mod evaluation;
pub mod folder_run;
// In the actor crate, so that the lean worker (no libtorch) has the same test hook.
pub use rewardmux_actor::failpoint;
pub(crate) mod kernel;
pub mod learner;
pub mod matmul;
pub mod metrics;
mod mlp;
pub mod params;
pub mod replay;
mod rng_position;
pub mod run_dir;
pub mod strategy;
mod summary;
pub mod table;
mod td;
pub mod tensorboard;
pub mod threads;
mod trainer;
mod update_terms;

pub use agent::{Agent, normalize};
pub use folder_run::{Checkpointing, FolderRun};
pub use learner::{Learner, Progress, UpdateOutcome};
pub use params::NetworkInit;
pub use replay::{ReplayBuffer, Transition, TransitionShape};
pub use summary::{ExperimentRecord, Provenance, RunSummary};
pub use td::TdLoss;
pub use trainer::Trainer;
pub use update_terms::{SelectionExtras, UpdateMetrics};

/// Everything that can go wrong in the learning core.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The run configuration is invalid.
    #[error(transparent)]
    Config(#[from] rewardmux_actor::ConfigError),
    /// An environment or signal could not be made.
    #[error(transparent)]
    Env(#[from] rewardmux_envs::EnvError),
    /// libtorch failed (reading or writing tensors).
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// A file could not be read or written.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// A state file does not parse.
    #[error("state file: {0}")]
    Json(#[from] serde_json::Error),
    /// A row file of a run folder does not parse.
    #[error("run file: {0}")]
    RunFile(String),
    /// A run folder's config does not allow resuming it with the one given.
    #[error(transparent)]
    Resume(Box<config_file::ConfigFileError>),
    /// A run folder has no trained policy to play.
    #[error("{} holds no checkpoint and no {}: nothing to evaluate", .0.display(), run_dir::NETWORKS_FILE)]
    NoPolicy(std::path::PathBuf),
    /// The replay table's rate limiter cannot work with these settings.
    #[error(transparent)]
    RateLimiter(#[from] table::rate_limiter::RateLimitError),
    /// A checkpoint is incomplete or does not fit this run.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The run folder already holds a run that was not asked to resume.
    #[error("{dir} already holds a run: continue it with --resume {dir} or choose another --out", dir = .0.display())]
    RunExists(std::path::PathBuf),
    /// Another process trains into this run folder now.
    #[error("{} is in use by process {holder}: another run trains into it; wait for it or choose another folder", dir.display())]
    RunInUse {
        /// The run folder.
        dir: std::path::PathBuf,
        /// The pid its lock file names.
        holder: String,
    },
    /// A checkpoint file is missing, truncated or corrupted.
    #[error("checkpoint file {}: {reason}", path.display())]
    CorruptCheckpoint {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}
