//! Every `v1` message the learner sends, built from its state: status, registration, weights.

use rewardmux_proto::v1;

use crate::returns::ReturnTracker;
use crate::state::{Shared, State, WorkerRegistry};

/// The status RPC's message from the state (rates as last computed), the moving averages of its
/// returns and the rate limiter's description.
pub fn learner_status(state: &State, returns: &ReturnTracker, rate_limiter: String) -> v1::LearnerStatus {
    let peak = returns.best();
    let learner = &state.learner;
    v1::LearnerStatus {
        env_steps: state.progress.env_steps,
        updates: learner.updates,
        episodes: state.progress.episodes,
        recent_mean_return: returns.recent_mean(),
        best_mean_return: peak.map_or(f64::NAN, |p| p.value),
        convergence_episode: peak.map_or(-1, |p| p.episode as i64),
        replay_len: learner.replay_len,
        replay_capacity: learner.replay_capacity,
        ingest_per_s: state.rates.ingest_per_s,
        updates_per_s: state.rates.updates_per_s,
        rate_limiter,
        selection_fraction: learner.selection_fraction.clone(),
        td_loss: learner.metrics.td_loss,
        actor_loss: learner.metrics.actor_loss,
        selector_loss: learner.metrics.selector_loss,
        weights_version: state.counters.weights_version,
        workers: worker_infos(&state.workers),
        rejected_batches: state.counters.rejected_batches,
        skipped_updates: learner.skipped_updates,
        evicted_registrations: state.workers.evicted(),
    }
}

/// One row per registered worker.
pub fn worker_infos(registry: &WorkerRegistry) -> Vec<v1::WorkerInfo> {
    registry
        .iter()
        .map(|(&id, w)| v1::WorkerInfo {
            worker_id: id,
            name: w.name.clone(),
            connected: w.connected(),
            last_seen_unix_ms: w.last_seen_unix_ms,
            env_steps: w.env_steps,
            policy_lag: w.policy_lag,
            num_envs: w.num_envs,
        })
        .collect()
}

/// The registration reply for session `session` of `worker_id`: its seed, the run config, and what the
/// learner's replay expects of its transitions.
pub fn registration(
    shared: &Shared,
    worker_id: u32,
    session: u32,
    weights_version: u64,
    secret: String,
) -> v1::RegisterResponse {
    v1::RegisterResponse {
        worker_id,
        session,
        seed: session_seed(worker_seed(shared.seed, worker_id), session),
        run_config_toml: shared.acting_toml.clone(),
        weights_version,
        obs_dim: shared.shape.obs_dim as u32,
        action_dim: shared.shape.action_space.flat_dim() as u32,
        num_signals: shared.shape.num_signals as u32,
        max_batch_transitions: shared.shape.max_transitions as u32,
        worker_secret: secret,
        max_abs_value: shared.shape.max_abs_value,
    }
}

/// A published policy version.
pub fn weights(version: u64, params: Vec<f32>, finished: bool) -> v1::Weights {
    v1::Weights { version, params, finished }
}

/// The seed of worker `worker_id`'s environments and exploration: apart from every other worker's and
/// from the learner's own streams. The first worker's is the run's own, as the in-process trainer's
/// actor has it, so a lockstep run with one worker acts as `train` does.
pub fn worker_seed(run_seed: u64, worker_id: u32) -> u64 {
    run_seed.wrapping_add(1_000_003 * u64::from(worker_id.saturating_sub(1)))
}

/// The seed of a worker's `session`th registration: its own seed at first; each later session gets a
/// seed of its own, so a worker that reconnects does not act out its first session's episodes again.
pub fn session_seed(worker_seed: u64, session: u32) -> u64 {
    if session <= 1 {
        return worker_seed;
    }
    // SplitMix64's finaliser: nearby inputs give unrelated seeds.
    let mut z = worker_seed ^ u64::from(session).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{LearnerFigures, Rates, ServiceCounters};
    use rewardmux_learn::Progress;

    #[test]
    fn status_reports_the_moving_average_its_peak_and_every_worker() {
        // 60 episodes: 50 of 1.0 then 10 of 2.0; the 50-episode average peaks at the last episode.
        let returns: Vec<f64> = (0..60).map(|k| if k < 50 { 1.0 } else { 2.0 }).collect();
        let mut workers = WorkerRegistry::default();
        workers.register(3, "w".into(), 4, "secret".into(), None, 99).unwrap();
        workers.stream_opened(3);
        let state = State {
            progress: Progress { env_steps: 1234, episodes: 60, returns },
            counters: ServiceCounters {
                rejected_batches: 2,
                next_worker_id: 3,
                weights_version: 17,
                update_credit: 0.0,
            },
            learner: LearnerFigures { updates: 900, replay_len: 1000, replay_capacity: 5000, ..Default::default() },
            workers,
            rates: Rates::starting(0, 0),
        };
        let mut tracker = ReturnTracker::default();
        tracker.advance(&state.progress.returns);
        let s = learner_status(&state, &tracker, "limiter".into());
        assert_eq!((s.env_steps, s.updates, s.episodes, s.weights_version), (1234, 900, 60, 17));
        assert!((s.recent_mean_return - 1.2).abs() < 1e-12 && s.best_mean_return == s.recent_mean_return);
        assert_eq!(s.convergence_episode, 60);
        assert_eq!((s.replay_len, s.replay_capacity, s.rejected_batches), (1000, 5000, 2));
        assert_eq!(s.workers.len(), 1);
        assert_eq!((s.workers[0].worker_id, s.workers[0].num_envs, s.workers[0].last_seen_unix_ms), (3, 4, 99));
        let empty = State { progress: Progress::default(), ..state };
        let s = learner_status(&empty, &ReturnTracker::default(), String::new());
        assert!(s.recent_mean_return.is_nan() && s.convergence_episode == -1, "no full window yet");
    }

    #[test]
    fn worker_seeds_differ_per_worker() {
        assert_ne!(worker_seed(0, 1), worker_seed(0, 2));
        assert_eq!((worker_seed(5, 1), worker_seed(5, 2)), (5, 5 + 1_000_003), "the first is the run's own");
        assert_eq!(session_seed(7, 1), 7, "a first session acts with the worker's seed");
        let later: std::collections::BTreeSet<u64> = (2..50).map(|s| session_seed(7, s)).collect();
        assert_eq!(later.len(), 48);
        assert!(!later.contains(&7) && !later.contains(&worker_seed(7, 2)));
    }
}
