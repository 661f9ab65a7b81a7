//! A samples-per-insert rate limiter with DeepMind Reverb's semantics and names.
//!
//! One "insert" is a transition entering replay; one "sample" is a gradient update (one minibatch).
//! With `diff = inserts · samples_per_insert − samples`, the limiter keeps
//! `min_diff ≤ diff ≤ max_diff`, where `min_diff = samples_per_insert · min_size − error_buffer` and
//! `max_diff = samples_per_insert · min_size + error_buffer`: sampling waits while it would take diff
//! below `min_diff` (or fewer than `min_size` transitions were inserted), inserting waits while diff is
//! above `max_diff`. Inserts arrive in batches: a batch is admitted when diff is at most `max_diff`
//! before it, so diff may exceed `max_diff` by one batch, which sampling then works off.
//!
//! Why it cannot deadlock: before `min_size` inserts, diff < `samples_per_insert · min_size` ≤ `max_diff`,
//! so inserts pass; after, whenever inserts wait (diff > `max_diff`), diff − 1 ≥ `min_diff` holds as
//! long as the window `max_diff − min_diff = 2 · error_buffer` is at least 1, so samples pass. The
//! constructor rejects a smaller window. Workers coming and going only change who inserts.
//!
//! Names say what a call does: `can_*` never blocks; `await_and_finalize_*` waits until allowed, then
//! commits; `cancel` wakes every waiter, whose wait then fails.

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// Why a wait ended without committing.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RateLimitError {
    /// The deadline passed first.
    #[error("rate limiter: deadline exceeded")]
    DeadlineExceeded,
    /// [`RateLimiter::cancel`] was called.
    #[error("rate limiter: cancelled")]
    Cancelled,
    /// The parameters cannot work.
    #[error("rate limiter: {0}")]
    Invalid(String),
}

/// Counters that round-trip through a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RateLimiterState {
    /// Transitions admitted.
    pub inserts: u64,
    /// Updates admitted.
    pub samples: u64,
}

/// How often and how long calls waited, since this process started (not checkpointed: Prometheus
/// counters restart with the process).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WaitStats {
    /// Insert calls that had to wait.
    pub insert_waits: u64,
    /// Seconds insert calls spent waiting.
    pub insert_wait_seconds: f64,
    /// Sample calls that had to wait.
    pub sample_waits: u64,
    /// Seconds sample calls spent waiting.
    pub sample_wait_seconds: f64,
}

#[derive(Debug)]
struct Inner {
    state: RateLimiterState,
    waits: WaitStats,
    cancelled: bool,
    /// The largest batch admitted so far: diff stays within `max_diff` plus this many inserts' worth.
    largest_insert: u64,
}

/// The limiter; shared between the learner thread (samples) and the ingest handlers (inserts).
#[derive(Debug)]
pub struct RateLimiter {
    samples_per_insert: f64,
    min_size: u64,
    min_diff: f64,
    max_diff: f64,
    inner: Mutex<Inner>,
    changed: Condvar,
    changed_async: tokio::sync::Notify,
}

impl RateLimiter {
    /// A limiter keeping `samples_per_insert` updates per transition, sampling from `min_size`
    /// transitions on, with `error_buffer` slack each way.
    pub fn new(samples_per_insert: f64, min_size: u64, error_buffer: f64) -> Result<Self, RateLimitError> {
        if !(samples_per_insert > 0.0 && samples_per_insert.is_finite()) {
            return Err(RateLimitError::Invalid(format!("samples_per_insert {samples_per_insert} must be positive")));
        }
        if min_size == 0 {
            return Err(RateLimitError::Invalid("min_size must be at least 1".into()));
        }
        if error_buffer.is_nan() || 2.0 * error_buffer < 1.0 {
            return Err(RateLimitError::Invalid(format!(
                "error_buffer {error_buffer} leaves no room for one sample: inserts and samples could both wait forever"
            )));
        }
        let centre = samples_per_insert * min_size as f64;
        Ok(Self {
            samples_per_insert,
            min_size,
            min_diff: centre - error_buffer,
            max_diff: centre + error_buffer,
            inner: Mutex::new(Inner {
                state: RateLimiterState::default(),
                waits: WaitStats::default(),
                cancelled: false,
                largest_insert: 0,
            }),
            changed: Condvar::new(),
            changed_async: tokio::sync::Notify::new(),
        })
    }

    fn diff(&self, s: &RateLimiterState) -> f64 {
        s.inserts as f64 * self.samples_per_insert - s.samples as f64
    }

    fn insert_allowed(&self, s: &RateLimiterState) -> bool {
        self.diff(s) <= self.max_diff
    }

    fn sample_allowed(&self, s: &RateLimiterState) -> bool {
        s.inserts >= self.min_size && self.diff(s) - 1.0 >= self.min_diff
    }

    fn notify_all(&self) {
        self.changed.notify_all();
        self.changed_async.notify_waiters();
    }

    /// Whether a batch could be inserted now (never blocks, commits nothing).
    pub fn can_insert(&self) -> bool {
        self.insert_allowed(&self.inner.lock().expect("rate limiter lock").state)
    }

    /// Whether one sample could be taken now (never blocks, commits nothing).
    pub fn can_sample(&self) -> bool {
        self.sample_allowed(&self.inner.lock().expect("rate limiter lock").state)
    }

    /// Waits (asynchronously) until `n` transitions may be inserted, then counts them as inserted.
    pub async fn await_and_finalize_insert(&self, n: u64, timeout: Duration) -> Result<(), RateLimitError> {
        let started = tokio::time::Instant::now();
        let deadline = started + timeout;
        let mut waited = false;
        loop {
            let notified = self.changed_async.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            {
                let mut inner = self.inner.lock().expect("rate limiter lock");
                if inner.cancelled {
                    return Err(RateLimitError::Cancelled);
                }
                if self.insert_allowed(&inner.state) {
                    inner.state.inserts += n;
                    inner.largest_insert = inner.largest_insert.max(n);
                    if waited {
                        inner.waits.insert_waits += 1;
                        inner.waits.insert_wait_seconds += started.elapsed().as_secs_f64();
                    }
                    drop(inner);
                    self.notify_all();
                    return Ok(());
                }
            }
            waited = true;
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                return Err(RateLimitError::DeadlineExceeded);
            }
        }
    }

    /// Waits (blocking the calling thread) until one sample may be taken, then counts it.
    pub fn await_and_finalize_sample(&self, timeout: Duration) -> Result<(), RateLimitError> {
        let started = Instant::now();
        let deadline = started + timeout;
        let mut inner = self.inner.lock().expect("rate limiter lock");
        let mut waited = false;
        loop {
            if inner.cancelled {
                return Err(RateLimitError::Cancelled);
            }
            if self.sample_allowed(&inner.state) {
                inner.state.samples += 1;
                if waited {
                    inner.waits.sample_waits += 1;
                    inner.waits.sample_wait_seconds += started.elapsed().as_secs_f64();
                }
                drop(inner);
                self.notify_all();
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(RateLimitError::DeadlineExceeded);
            }
            waited = true;
            inner = self.changed.wait_timeout(inner, deadline - now).expect("rate limiter lock").0;
        }
    }

    /// Wakes every waiter; their waits and all later ones fail with `Cancelled`.
    pub fn cancel(&self) {
        self.inner.lock().expect("rate limiter lock").cancelled = true;
        self.notify_all();
    }

    /// The counters, for status and checkpoints.
    pub fn state(&self) -> RateLimiterState {
        self.inner.lock().expect("rate limiter lock").state
    }

    /// How often and how long inserts and samples waited.
    pub fn wait_stats(&self) -> WaitStats {
        self.inner.lock().expect("rate limiter lock").waits
    }

    /// Restores counters from a checkpoint.
    pub fn restore(&self, state: RateLimiterState) {
        self.inner.lock().expect("rate limiter lock").state = state;
        self.notify_all();
    }

    /// The most diff can reach: a batch is admitted whole while diff ≤ `max_diff`, so diff may pass it
    /// by the largest batch admitted so far.
    pub fn upper_bound(&self) -> f64 {
        let largest = self.inner.lock().expect("rate limiter lock").largest_insert;
        self.max_diff + self.samples_per_insert * largest as f64
    }

    /// One line for status: counters, diff, the window and the real upper bound.
    pub fn describe(&self) -> String {
        let s = self.state();
        format!(
            "inserts {} samples {} diff {:.0} in [{:.0}, {:.0}] (admitted while diff <= {:.0}, so at most {:.0} with \
             the largest batch so far; samples_per_insert {}, min_size {})",
            s.inserts,
            s.samples,
            self.diff(&s),
            self.min_diff,
            self.upper_bound(),
            self.max_diff,
            self.upper_bound(),
            self.samples_per_insert,
            self.min_size
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn rejects_parameters_that_would_deadlock() {
        assert!(RateLimiter::new(1.0, 64, 0.4).is_err());
        assert!(RateLimiter::new(0.0, 64, 1000.0).is_err());
        assert!(RateLimiter::new(1.0, 0, 1000.0).is_err());
        assert!(RateLimiter::new(1.0, 64, f64::NAN).is_err());
        assert!(RateLimiter::new(1.0, 64, 0.5).is_ok());
    }

    #[test]
    fn sampling_waits_for_min_size_then_keeps_the_ratio() {
        let limiter = RateLimiter::new(1.0, 4, 8.0).unwrap();
        assert!(!limiter.can_sample());
        assert_eq!(limiter.await_and_finalize_sample(Duration::from_millis(10)), Err(RateLimitError::DeadlineExceeded));
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(1))).unwrap();
        // diff = 4, min_diff = −4: 8 samples are allowed (diff may go to −4), the 9th waits.
        for _ in 0..8 {
            limiter.await_and_finalize_sample(Duration::from_millis(10)).unwrap();
        }
        assert!(!limiter.can_sample());
        assert_eq!(limiter.state(), RateLimiterState { inserts: 4, samples: 8 });
    }

    #[test]
    fn inserting_waits_for_sampling_and_cancel_wakes_everyone() {
        let limiter = Arc::new(RateLimiter::new(1.0, 1, 4.0).unwrap());
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        // max_diff = 5: inserts of 4 at diff 0 and 4 pass; diff 8 > 5 blocks.
        rt.block_on(async {
            limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
            limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
            assert!(!limiter.can_insert());
            assert_eq!(
                limiter.await_and_finalize_insert(4, Duration::from_millis(20)).await,
                Err(RateLimitError::DeadlineExceeded)
            );
        });
        // A sampler thread makes room; the waiting insert then goes through.
        let sampler = {
            let limiter = limiter.clone();
            std::thread::spawn(move || {
                for _ in 0..3 {
                    limiter.await_and_finalize_sample(Duration::from_secs(1)).unwrap();
                }
            })
        };
        rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(5))).unwrap();
        sampler.join().unwrap();
        let waiter = {
            let limiter = limiter.clone();
            std::thread::spawn(move || {
                // Drain what is allowed, then wait until cancelled.
                loop {
                    match limiter.await_and_finalize_sample(Duration::from_secs(30)) {
                        Ok(()) => continue,
                        Err(e) => return e,
                    }
                }
            })
        };
        std::thread::sleep(Duration::from_millis(50));
        limiter.cancel();
        assert_eq!(waiter.join().unwrap(), RateLimitError::Cancelled);
        assert_eq!(
            rt.block_on(limiter.await_and_finalize_insert(1, Duration::from_secs(1))),
            Err(RateLimitError::Cancelled)
        );
    }

    #[test]
    fn wait_stats_count_the_calls_that_waited_and_for_how_long() {
        let limiter = Arc::new(RateLimiter::new(1.0, 1, 4.0).unwrap());
        let rt = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        rt.block_on(async {
            limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
            limiter.await_and_finalize_insert(4, Duration::from_secs(1)).await.unwrap();
        });
        assert_eq!(limiter.wait_stats(), WaitStats::default(), "admitted at once: no waits");
        let sampler = {
            let limiter = limiter.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(200));
                for _ in 0..3 {
                    limiter.await_and_finalize_sample(Duration::from_secs(1)).unwrap();
                }
            })
        };
        rt.block_on(limiter.await_and_finalize_insert(4, Duration::from_secs(5))).unwrap();
        sampler.join().unwrap();
        let waits = limiter.wait_stats();
        assert_eq!((waits.insert_waits, waits.sample_waits), (1, 0));
        assert!(waits.insert_wait_seconds >= 0.15, "{waits:?}");
    }

    #[test]
    fn concurrent_inserters_and_a_sampler_stay_within_the_stated_bound() {
        let limiter = Arc::new(RateLimiter::new(1.0, 64, 64.0).unwrap());
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let sampler = {
            let (limiter, done) = (limiter.clone(), done.clone());
            std::thread::spawn(move || {
                let mut samples = 0u64;
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    if limiter.await_and_finalize_sample(Duration::from_millis(10)).is_ok() {
                        samples += 1;
                    }
                }
                samples
            })
        };
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        let worst = rt.block_on(async {
            let inserters = (0..4).map(|_| {
                let limiter = limiter.clone();
                tokio::spawn(async move {
                    let mut worst = f64::MIN;
                    for _ in 0..200 {
                        limiter.await_and_finalize_insert(50, Duration::from_secs(10)).await.unwrap();
                        let s = limiter.state();
                        worst = worst.max(s.inserts as f64 - s.samples as f64);
                    }
                    worst
                })
            });
            let mut worst = f64::MIN;
            for inserter in inserters.collect::<Vec<_>>() {
                worst = worst.max(inserter.await.unwrap());
            }
            worst
        });
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let samples = sampler.join().unwrap();
        // max_diff = 64 + 64 = 128; a batch of 50 admitted at 128 takes diff to 178 at most.
        assert_eq!(limiter.upper_bound(), 178.0);
        assert!(worst <= limiter.upper_bound(), "diff reached {worst}");
        assert!(worst > 128.0 - 50.0, "the inserters ran ahead as far as allowed: {worst}");
        assert!(samples >= 40_000 - 178, "the sampler kept up: {samples}");
        assert!(limiter.describe().contains("at most 178"), "{}", limiter.describe());
    }
}
