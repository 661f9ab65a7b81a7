//! What the async handlers and the learner thread share: the worker registry, the run's progress and
//! counters (checkpointed), the learner thread's latest figures, and the admission path of a batch.

use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::accounting::close_episodes;
pub use crate::registry::{WorkerEntry, WorkerRegistry};
use crate::returns::ReturnTracker;
use crate::validate::{BatchShape, validate_batch};
use rewardmux_actor::EpisodeEnd;
use rewardmux_learn::table::rate_limiter::{RateLimitError, RateLimiter};
use rewardmux_learn::{Progress, UpdateMetrics};
use rewardmux_proto::v1;
use rewardmux_service::ServiceError;
use serde::{Deserialize, Serialize};
use tokio::sync::{oneshot, watch};
use tokio_util::sync::CancellationToken;
use tonic::Status;

/// What the handlers ask of the learner thread.
pub enum Command {
    /// Insert an admitted batch and the episodes it closes as the learner counted them. In lockstep,
    /// the learner trains on it and publishes, then replies with the version it published.
    Insert(Box<v1::TransitionBatch>, Vec<EpisodeEnd>, Option<oneshot::Sender<u64>>),
    /// Write a checkpoint now; the reply is its folder and update count.
    Checkpoint(oneshot::Sender<Result<(std::path::PathBuf, u64), rewardmux_learn::LearnError>>),
}

/// Counters of the service itself, checkpointed with the run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ServiceCounters {
    /// Batches refused (malformed, unknown worker).
    pub rejected_batches: u64,
    /// The last worker id handed out (ids stay unique across restarts).
    pub next_worker_id: u32,
    /// The newest published policy version.
    pub weights_version: u64,
    /// Where a checkpoint written before the replay table kept its own lockstep credit had it (read,
    /// never written: the table's counters in `service.json` hold it now).
    #[serde(default, skip_serializing)]
    pub update_credit: f64,
}

/// The learner thread's latest figures.
#[derive(Debug, Default)]
pub struct LearnerFigures {
    /// Updates done.
    pub updates: u64,
    /// Updates refused because a loss, gradient or step was not finite.
    pub skipped_updates: u64,
    /// Transitions in replay.
    pub replay_len: u64,
    /// Replay capacity.
    pub replay_capacity: u64,
    /// Losses of the latest reported update.
    pub metrics: UpdateMetrics,
    /// Share of trained transitions for which the selector chose each signal, over the run.
    pub selection_fraction: Vec<f64>,
}

/// Ingest and update rates, recomputed at most once a second when status is read.
#[derive(Debug)]
pub struct Rates {
    /// When they were computed.
    pub at: Instant,
    /// Environment steps then.
    pub env_steps: u64,
    /// Updates then.
    pub updates: u64,
    /// Transitions per second since the previous computation.
    pub ingest_per_s: f64,
    /// Updates per second since the previous computation.
    pub updates_per_s: f64,
}

impl Rates {
    /// Zero rates from `env_steps` and `updates` now.
    pub fn starting(env_steps: u64, updates: u64) -> Self {
        Self { at: Instant::now(), env_steps, updates, ingest_per_s: 0.0, updates_per_s: 0.0 }
    }

    /// Recomputes the rates when a second has passed since the last time.
    pub fn advance(&mut self, env_steps: u64, updates: u64) {
        let now = Instant::now();
        let elapsed = now.duration_since(self.at).as_secs_f64();
        if elapsed >= 1.0 {
            *self = Rates {
                at: now,
                env_steps,
                updates,
                ingest_per_s: env_steps.saturating_sub(self.env_steps) as f64 / elapsed,
                updates_per_s: updates.saturating_sub(self.updates) as f64 / elapsed,
            };
        }
    }
}

/// Everything behind the state lock.
#[derive(Debug)]
pub struct State {
    /// Steps, episodes and returns: a copy of the learner's own ([`rewardmux_learn::Learner::progress`]),
    /// brought up to date by the learner thread after each insert, for the status.
    pub progress: Progress,
    /// The service's own counters.
    pub counters: ServiceCounters,
    /// The learner thread's figures.
    pub learner: LearnerFigures,
    /// Registered workers.
    pub workers: WorkerRegistry,
    /// Rates for status.
    pub rates: Rates,
}

/// Shared by the handlers, the learner thread and the metrics collector.
pub struct Shared {
    /// The acting part of the run config as TOML, sent to every worker ([`RunConfig::acting_toml`]).
    ///
    /// [`RunConfig::acting_toml`]: rewardmux_actor::RunConfig::acting_toml
    pub acting_toml: String,
    /// Seed of the run; each worker's seed is derived from it and its id.
    pub seed: u64,
    /// What a batch must look like.
    pub shape: BatchShape,
    /// The replay table's rate limiter (the learner thread owns the table; a batch waits here first).
    pub limiter: Arc<RateLimiter>,
    /// Commands to the learner thread.
    pub commands: Mutex<Sender<Command>>,
    /// The newest published weights.
    pub weights: watch::Receiver<Arc<v1::Weights>>,
    /// The state behind the lock.
    pub state: Mutex<State>,
    /// How long a batch may wait for admission.
    pub insert_timeout: Duration,
    /// Stops everything.
    pub cancel: CancellationToken,
    /// The run's environment (its signal names in the selector's output order), which a registering
    /// worker's must match.
    pub environment: rewardmux_actor::config::EnvironmentShape,
    /// Environment copies of a worker that asks for the run's default (`train.num_envs`).
    pub num_envs: u32,
    /// The operator token Shutdown and Checkpoint require, when one is set.
    pub admin_token: Option<String>,
    /// Set when the learner thread panicked: the learner exits non-zero.
    pub failed: std::sync::atomic::AtomicBool,
    /// Fired when the learner thread panicked, so health turns NOT_SERVING.
    pub failure: tokio::sync::Notify,
    /// The status every reader shares while it is fresh ([`crate::snapshot`]).
    pub status_cache: Mutex<StatusCache>,
    /// Permits of the WatchStatus streams served now.
    pub status_watchers: Arc<tokio::sync::Semaphore>,
    /// When the learner thread last went round its loop (Unix ms): health follows it.
    pub heartbeat: std::sync::atomic::AtomicU64,
    /// How long the learner thread may show no sign of life before health turns NOT_SERVING.
    pub stall_limit: Duration,
}

/// The shared status and what it was built from.
#[derive(Debug, Default)]
pub struct StatusCache {
    pub(crate) built: Option<Built>,
    pub(crate) returns: ReturnTracker,
}

/// A status as built, with when and from which registry and refusal counts.
#[derive(Debug)]
pub(crate) struct Built {
    pub(crate) at: Instant,
    pub(crate) changes: (u64, u64),
    pub(crate) status: Arc<v1::LearnerStatus>,
}

/// Milliseconds since the Unix epoch.
pub fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

impl Shared {
    /// The state, locked.
    pub fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().expect("state lock")
    }

    /// Hands `command` to the learner thread.
    pub fn send(&self, command: Command) -> Result<(), ServiceError> {
        self.commands.lock().expect("commands lock").send(command).map_err(|_| ServiceError::Stopping)
    }

    /// Validates a batch of the stream that proved to be worker `stream_worker` completely and counts
    /// the episodes it closes (the worker's copies advanced past it), counting a refusal; returns its
    /// number of transitions and those episodes.
    pub fn check(
        &self,
        batch: &v1::TransitionBatch,
        stream_worker: u32,
    ) -> Result<(usize, Vec<EpisodeEnd>), ServiceError> {
        let mut guard = self.lock();
        let state = &mut *guard;
        let checked = if batch.worker_id != stream_worker {
            Err(ServiceError::NotThisWorker(batch.worker_id))
        } else {
            match state.workers.episodes_mut(batch.worker_id) {
                None => Err(ServiceError::UnknownWorker(batch.worker_id)),
                Some(episodes) => validate_batch(batch, &self.shape, state.counters.weights_version).and_then(|n| {
                    let ends = close_episodes(batch, episodes).map_err(ServiceError::InvalidBatch)?;
                    Ok((n, ends))
                }),
            }
        };
        if checked.is_err() {
            state.counters.rejected_batches += 1;
        }
        checked
    }

    /// Validates, waits for admission, and hands one batch of worker `stream_worker`'s stream to the
    /// learner thread.
    pub async fn ingest(&self, batch: v1::TransitionBatch, stream_worker: u32) -> Result<v1::BatchAck, Status> {
        let (n, ends) = self.check(&batch, stream_worker)?;
        // Lockstep: each batch is trained on before it is acknowledged, not waited on.
        if self.limiter.is_lockstep() {
            return self.ingest_in_lockstep(batch, ends, n).await;
        }
        match self.limiter.await_and_finalize_insert(n as u64, self.insert_timeout).await {
            Ok(()) => {}
            Err(RateLimitError::Cancelled) => return Err(ServiceError::Stopping.into()),
            Err(e) => return Err(Status::deadline_exceeded(e.to_string())),
        }
        let version = self.weights.borrow().version;
        let oldest = batch.weights_version.iter().copied().min().unwrap_or(version);
        self.lock().workers.saw_batch(batch.worker_id, n, oldest, version, unix_ms());
        if n > 0 || !ends.is_empty() {
            self.send(Command::Insert(Box::new(batch), ends, None))?;
        }
        Ok(v1::BatchAck { accepted: n as u64, weights_version: version })
    }

    /// The acknowledgement comes once the learner thread has trained on the batch and published: its
    /// version is the policy the worker must act its next batch with.
    async fn ingest_in_lockstep(
        &self,
        batch: v1::TransitionBatch,
        ends: Vec<EpisodeEnd>,
        n: usize,
    ) -> Result<v1::BatchAck, Status> {
        let oldest = batch.weights_version.iter().copied().min().unwrap_or(0);
        let version = self.weights.borrow().version;
        self.lock().workers.saw_batch(batch.worker_id, n, oldest.min(version), version, unix_ms());
        let (reply, published) = oneshot::channel();
        self.send(Command::Insert(Box::new(batch), ends, Some(reply)))?;
        let version = published.await.map_err(|_| ServiceError::Stopping)?;
        Ok(v1::BatchAck { accepted: n as u64, weights_version: version })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_per_second_since_the_last_reading() {
        let mut rates = Rates::starting(100, 10);
        rates.advance(200, 20);
        assert_eq!((rates.ingest_per_s, rates.env_steps), (0.0, 100), "under a second: unchanged");
        rates.at -= Duration::from_secs(2);
        rates.advance(300, 30);
        assert!((rates.ingest_per_s - 100.0).abs() < 1.0 && (rates.updates_per_s - 10.0).abs() < 0.1, "{rates:?}");
        assert_eq!((rates.env_steps, rates.updates), (300, 30));
    }
}
