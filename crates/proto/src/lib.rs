//! Generated gRPC code for the `rewardmux.v1` package (see `proto/rewardmux/v1/rewardmux.proto`).
//!
//! Only generated code lives here; conversions to domain types are in the service crate.
#![allow(missing_docs, clippy::all)]

/// The `rewardmux.v1` messages and the `Learner` / `Worker` services.
pub mod v1 {
    tonic::include_proto!("rewardmux.v1");
}

/// Encoded `FileDescriptorSet` of `rewardmux.v1`, for tonic-reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("rewardmux_descriptor");
