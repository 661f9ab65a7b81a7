//! Status from a snapshot. Before, every GetStatus, every WatchStatus tick (down to 50 ms, any number of
//! streams) and every metrics scrape recomputed the moving average over all the run's returns and
//! cloned every worker's entry under the lock the learner thread needs. Now one status is built at most
//! once a second, or sooner when a client could have seen something change (a registration, a stream
//! opened or closed, a refused batch), and every reader shares it; the moving averages advance by the
//! episodes since the last build; and at most [`MAX_STATUS_WATCHERS`] WatchStatus streams are served.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence};
use rewardmux_proto::v1;

use crate::state::{Shared, unix_ms};
use crate::status::learner_status;

/// How old a shared status may be when nothing a client could see has changed.
pub const STATUS_MAX_AGE: Duration = Duration::from_secs(1);

/// WatchStatus streams served at once; one more is refused (RESOURCE_EXHAUSTED).
pub const MAX_STATUS_WATCHERS: usize = 16;

/// The 50-episode moving average of the returns and where it peaked, advanced episode by episode: the
/// numbers `metrics::moving_average` and `metrics::peak` give over the whole list, at a cost of the new
/// episodes only.
#[derive(Debug, Default)]
pub struct ReturnTracker {
    seen: usize,
    window: VecDeque<f64>,
    best: Option<Convergence>,
}

impl ReturnTracker {
    /// Takes in the returns past the ones already seen (all of them again if the list got shorter,
    /// as a resume's cut-back would make it).
    pub fn advance(&mut self, returns: &[f64]) {
        if returns.len() < self.seen {
            *self = Self::default();
        }
        for &r in &returns[self.seen..] {
            self.seen += 1;
            self.window.push_back(r);
            if self.window.len() > CONVERGENCE_WINDOW {
                self.window.pop_front();
            }
            if self.window.len() == CONVERGENCE_WINDOW {
                // Summed afresh: a running sum would drift from the one-pass figure over a long run.
                let mean = self.window.iter().sum::<f64>() / CONVERGENCE_WINDOW as f64;
                if self.best.is_none_or(|b| mean > b.value) {
                    self.best = Some(Convergence { episode: self.seen, value: mean });
                }
            }
        }
    }

    /// The latest window's mean; NaN before a full window.
    pub fn recent_mean(&self) -> f64 {
        if self.window.len() < CONVERGENCE_WINDOW {
            return f64::NAN;
        }
        self.window.iter().sum::<f64>() / CONVERGENCE_WINDOW as f64
    }

    /// The highest window mean and the first episode that reached it.
    pub fn best(&self) -> Option<Convergence> {
        self.best
    }
}

/// The shared status and what it was built from.
#[derive(Debug, Default)]
pub struct StatusCache {
    built: Option<Built>,
    returns: ReturnTracker,
}

#[derive(Debug)]
struct Built {
    at: Instant,
    changes: (u64, u64),
    status: Arc<v1::LearnerStatus>,
}

/// The status now: the shared one while it is fresh, else a new one (rates refreshed when a second has
/// passed, idle workers forgotten).
pub fn current_status(shared: &Shared) -> Arc<v1::LearnerStatus> {
    let mut cache = shared.status_cache.lock().expect("status cache lock");
    let mut state = shared.lock();
    let changes = |s: &crate::state::State| (s.workers.changes(), s.counters.rejected_batches);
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

#[cfg(test)]
mod tests {
    use super::*;
    use rewardmux_learn::metrics::{moving_average, peak};

    #[test]
    fn the_tracker_gives_the_whole_lists_moving_average_and_peak_in_pieces() {
        let returns: Vec<f64> = (0..400u64).map(|k| ((k * 7919) % 211) as f64 + 0.1 * k as f64).collect();
        let mut tracker = ReturnTracker::default();
        for end in [0, 10, 49, 50, 51, 137, 300, 400] {
            tracker.advance(&returns[..end]);
            let ma = moving_average(&returns[..end], CONVERGENCE_WINDOW);
            let recent = ma.last().copied().unwrap_or(f64::NAN);
            assert!(recent.is_nan() == tracker.recent_mean().is_nan(), "{end}");
            assert!(recent.is_nan() || (recent - tracker.recent_mean()).abs() < 1e-9, "{end}");
            let (want, got) = (peak(&ma, CONVERGENCE_WINDOW), tracker.best());
            assert_eq!(want.map(|p| p.episode), got.map(|p| p.episode), "{end}");
            assert!(want.zip(got).is_none_or(|(w, g)| (w.value - g.value).abs() < 1e-9), "{end}");
        }
        // A shorter list (a resume cut the run back) starts it over.
        tracker.advance(&returns[..60]);
        assert_eq!(tracker.best().map(|p| p.episode), peak(&moving_average(&returns[..60], 50), 50).map(|p| p.episode));
    }
}
