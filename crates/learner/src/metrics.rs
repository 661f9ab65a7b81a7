//! The learner's Prometheus metrics (`rewardmux_*`), read at scrape time from the state the status RPC
//! reports, so the two never disagree.

use std::sync::Arc;

use rewardmux_service::metrics::Families;

use crate::snapshot::current_status;
use crate::state::Shared;

/// The learner's Prometheus metrics (`rewardmux_*`), read from its status at scrape time.
#[derive(Clone)]
pub struct LearnerMetrics {
    shared: Arc<Shared>,
}

impl LearnerMetrics {
    /// Metrics of the learner sharing `shared`.
    pub fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }
}

impl std::fmt::Debug for LearnerMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnerMetrics").field("signal_names", &self.shared.environment.signal_names).finish()
    }
}

impl prometheus_client::collector::Collector for LearnerMetrics {
    fn encode(&self, mut encoder: prometheus_client::encoding::DescriptorEncoder<'_>) -> std::fmt::Result {
        let s = current_status(&self.shared);
        let waits = self.shared.limiter.wait_stats();
        let mut f = Families::new(&mut encoder, "rewardmux_");
        f.counter("env_steps", "Transitions ingested into replay (environment steps of all workers)", s.env_steps)?;
        f.counter("updates", "Gradient updates", s.updates)?;
        f.counter("episodes", "Episodes the workers finished", s.episodes)?;
        f.counter(
            "rejected_batches",
            "Transition batches refused (malformed, unknown or stale worker)",
            s.rejected_batches,
        )?;
        f.counter(
            "evicted_registrations",
            "Registrations evicted at a cap because their transition stream had closed",
            s.evicted_registrations,
        )?;
        f.counter(
            "skipped_updates",
            "Updates that changed nothing because a loss, gradient or Adam step was not finite",
            s.skipped_updates,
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
            self.shared.environment.signal_names.iter().cloned().zip(s.selection_fraction.iter().copied()),
        )?;
        f.gauge("mean_return", "50-episode moving average of the environment's own return", s.recent_mean_return)?;
        f.gauge("td_loss", "TD loss of the latest reported update", s.td_loss)
    }
}
