//! The learner service: registration, the transition stream with rate-limited backpressure, the
//! weights push, status, checkpoints and shutdown, over gRPC (`proto/rewardmux/v1`).
//!
//! One path of a transition, in Acme's words: a worker's adder fills a wire batch → [`rpc`] validates
//! it and waits for the replay table's rate limiter ([`state::Shared::ingest`]) → the [`thread`] that
//! owns libtorch and the table (`rewardmux_learn::table`) inserts it and takes the updates the table allows → new weights go out
//! through a `watch` channel to every worker's weights stream. [`builder::start_learner`] reads the
//! config once and hands each part explicit values; [`status`] builds every `v1` message the learner
//! sends; [`metrics`] reads the same state for Prometheus. One cancellation token stops the server,
//! the learner thread and the waits.
#![deny(missing_docs)]

pub mod accounting;
pub mod builder;
pub mod metrics;
pub mod options;
pub mod registry;
pub mod returns;
pub mod rpc;
pub mod snapshot;
pub mod state;
pub mod status;
pub mod thread;
pub mod validate;

pub use builder::{RunningLearner, final_progress, start_learner};
pub use options::{LearnerOptions, defaults};

use std::path::PathBuf;

/// What can stop a learner from starting or running.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// Transport, configuration, environment or reading inputs.
    #[error(transparent)]
    Service(#[from] rewardmux_service::ServiceError),
    /// The learning core (libtorch, checkpoints, run files).
    #[error(transparent)]
    Learn(#[from] rewardmux_learn::LearnError),
    /// The run config cannot be written out as TOML.
    #[error("writing the run config: {0}")]
    ConfigToml(#[from] toml::ser::Error),
    /// The run config could not be read, or a resume was given another config than the run's.
    #[error(transparent)]
    ConfigFile(#[from] rewardmux_learn::config_file::ConfigFileError),
    /// A file of the run folder could not be written.
    #[error("writing {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The rate limiter's settings cannot work.
    #[error(transparent)]
    RateLimiter(#[from] rewardmux_learn::table::rate_limiter::RateLimitError),
    /// The learner thread could not be started.
    #[error("starting the learner thread: {0}")]
    Thread(std::io::Error),
    /// The learner thread panicked; a final checkpoint was attempted (see the log).
    #[error("the learner thread failed; resume from the last checkpoint (--auto-resume)")]
    Failed,
}
