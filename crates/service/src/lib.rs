//! The rewardmux services: a learner that holds replay and trains, and rollout workers that step
//! environments and stream transitions to it over gRPC (`proto/rewardmux/v1`).
#![deny(missing_docs)]

pub mod auth;
pub mod convert;
pub mod learner;
pub mod metrics;
pub mod rate_limiter;
pub mod worker;

/// Errors of the services.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A transition batch does not fit the run.
    #[error("invalid batch: {0}")]
    InvalidBatch(String),
    /// A batch or stream named a worker id that is not registered (e.g. from before a learner restart).
    #[error("unknown worker id {0}")]
    UnknownWorker(u32),
    /// The learner is shutting down.
    #[error("the learner is shutting down")]
    Stopping,
    /// Something failed inside the learner (checkpoint I/O, libtorch).
    #[error("{0}")]
    Internal(String),
    /// The server could not start or stopped with an error.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The run cannot start (config, environment, resume folder).
    #[error("setup: {0}")]
    Setup(String),
}

/// Server reflection for `rewardmux.v1` and `grpc.health.v1`, so stock clients (grpcurl, grpcio) can
/// discover both services.
pub(crate) fn reflection_service() -> Result<
    tonic_reflection::server::v1::ServerReflectionServer<impl tonic_reflection::server::v1::ServerReflection>,
    ServiceError,
> {
    tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(rewardmux_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServiceError::Setup(e.to_string()))
}

impl From<rewardmux_learn::LearnError> for ServiceError {
    fn from(e: rewardmux_learn::LearnError) -> Self {
        ServiceError::Internal(e.to_string())
    }
}
