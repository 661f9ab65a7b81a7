//! Status from a snapshot. Before, every GetStatus, every WatchStatus tick (down to 50 ms, any number of
//! streams) and every metrics scrape recomputed the moving average over all the run's returns and
//! cloned every worker's entry under the lock the learner thread needs. Now one status is built at most
//! once a second, or sooner when a client could have seen something change (a registration, a stream
//! opened or closed, a refused batch), and every reader shares it; the moving averages advance by the
//! episodes since the last build; and at most [`MAX_STATUS_WATCHERS`] WatchStatus streams are served.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rewardmux_proto::v1;

use crate::state::{Built, Shared, State, unix_ms};
use crate::status::learner_status;

/// How old a shared status may be when nothing a client could see has changed.
pub const STATUS_MAX_AGE: Duration = Duration::from_secs(1);

/// WatchStatus streams served at once; one more is refused (RESOURCE_EXHAUSTED).
pub const MAX_STATUS_WATCHERS: usize = 16;

/// The status now: the shared one while it is fresh, else a new one (rates refreshed when a second has
/// passed, idle workers forgotten).
pub fn current_status(shared: &Shared) -> Arc<v1::LearnerStatus> {
    let mut cache = shared.status_cache.lock().expect("status cache lock");
    let mut state = shared.lock();
    let changes = |s: &State| (s.workers.changes(), s.counters.rejected_batches);
    if let Some(built) = &cache.built
        && built.at.elapsed() < STATUS_MAX_AGE
        && built.changes == changes(&state)
    {
        return built.status.clone();
    }
    state.workers.forget_idle(unix_ms());
    let (steps, updates) = (state.progress.env_steps, state.learner.updates);
    state.rates.advance(steps, updates);
    cache.returns.advance(&state.progress.returns);
    let status = Arc::new(learner_status(&state, &cache.returns, shared.limiter.describe()));
    cache.built = Some(Built { at: Instant::now(), changes: changes(&state), status: status.clone() });
    status
}
