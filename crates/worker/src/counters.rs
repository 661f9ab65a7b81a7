//! What a worker counts as it acts (steps, episodes, the weights it holds, non-finite values skipped),
//! which its own status server and metrics read. A leaf: the session writes them and the acting thread
//! too, so neither holds them for the other.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use rewardmux_proto::v1;

/// Counters a worker serves on its own status endpoint.
#[derive(Debug, Default)]
pub struct WorkerCounters {
    pub(crate) worker_id: AtomicU64,
    pub(crate) connected: AtomicBool,
    pub(crate) env_steps: AtomicU64,
    pub(crate) episodes: AtomicU64,
    pub(crate) weights_version: AtomicU64,
    pub(crate) skipped_nonfinite: AtomicU64,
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
