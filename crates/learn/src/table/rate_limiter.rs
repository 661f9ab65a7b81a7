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
//!
//! A lockstep limiter ([`RateLimiter::lockstep`]) is not waited on: the steps pay for the samples
//! ([`RateLimiter::pay`]), `samples_per_insert` per step from `min_size` on, the fraction carried, so a
//! run is a function of its seed. Its counters are kept all the same, for status and checkpoints.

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
    /// Lockstep: the fraction of a sample the steps so far have paid for (0 otherwise).
    #[serde(default)]
    pub credit: f64,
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
    /// The tickets of the inserts waiting, in arrival order: only the first may go, so a worker whose
    /// batches arrive fast cannot take every admission from one that waits (woken together, the
    /// waiters used to race for the lock, and the same stream could win every time).
    queue: std::collections::BTreeSet<u64>,
    next_ticket: u64,
}

/// The limiter; shared between the learner thread (samples) and the ingest handlers (inserts).
#[derive(Debug)]
pub struct RateLimiter {
    /// Paid by steps ([`RateLimiter::pay`]) instead of waited on.
    lockstep: bool,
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
            lockstep: false,
            samples_per_insert,
            min_size,
            min_diff: centre - error_buffer,
            max_diff: centre + error_buffer,
            inner: Mutex::new(Inner {
                state: RateLimiterState::default(),
                waits: WaitStats::default(),
                cancelled: false,
                largest_insert: 0,
                queue: std::collections::BTreeSet::new(),
                next_ticket: 0,
            }),
            changed: Condvar::new(),
            changed_async: tokio::sync::Notify::new(),
        })
    }

    /// A lockstep limiter: `samples_per_insert` samples per step from `min_size` inserts on, paid by
    /// [`RateLimiter::pay`]; nothing waits on it.
    pub fn lockstep(samples_per_insert: f64, min_size: u64) -> Result<Self, RateLimitError> {
        // The window is never used; any valid one makes the checks the same as a waited-on limiter's.
        let limiter = Self::new(samples_per_insert, min_size, 0.5)?;
        Ok(Self { lockstep: true, ..limiter })
    }

    /// Whether the steps pay for the samples ([`RateLimiter::lockstep`]).
    pub fn is_lockstep(&self) -> bool {
        self.lockstep
    }

    /// Lockstep: counts `steps` inserts and returns the samples they pay for, counted too:
    /// `samples_per_insert` per step while the table is `ready` (none before, nor does credit build up
    /// then), the fraction carried in the credit.
    pub fn pay(&self, steps: u64, ready: bool) -> u64 {
        debug_assert!(self.lockstep, "a waited-on limiter admits samples in await_and_finalize_sample");
        let mut inner = self.inner.lock().expect("rate limiter lock");
        let state = &mut inner.state;
        state.inserts += steps;
        if !ready {
            return 0;
        }
        state.credit += self.samples_per_insert * steps as f64;
        let mut due = 0;
        while state.credit >= 1.0 {
            state.credit -= 1.0;
            due += 1;
        }
        state.samples += due;
        due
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

    /// Waits (asynchronously) until `n` transitions may be inserted and every insert that came before
    /// has gone (or given up), then counts them as inserted.
    pub async fn await_and_finalize_insert(&self, n: u64, timeout: Duration) -> Result<(), RateLimitError> {
        let started = tokio::time::Instant::now();
        let deadline = started + timeout;
        let mut waited = false;
        let place = InQueue::join(self);
        loop {
            let notified = self.changed_async.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            {
                let mut inner = self.inner.lock().expect("rate limiter lock");
                if inner.cancelled {
                    return Err(RateLimitError::Cancelled);
                }
                if inner.queue.first() == Some(&place.ticket) && self.insert_allowed(&inner.state) {
                    inner.queue.remove(&place.ticket);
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

    /// Wakes the waiting inserts when `ticket` left the queue without being admitted (a timeout, a
    /// cancelled stream), so the next in line is not left waiting for it.
    fn leave_queue(&self, ticket: u64) {
        let left = self.inner.lock().expect("rate limiter lock").queue.remove(&ticket);
        if left {
            self.notify_all();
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
        if self.lockstep {
            return format!(
                "lockstep: inserts {} samples {} ({} samples per insert from {} inserts on, credit {:.3})",
                s.inserts, s.samples, self.samples_per_insert, self.min_size, s.credit
            );
        }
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

/// An insert's place in the limiter's queue, given up when it is dropped: admitted, timed out, or its
/// future dropped with its stream.
struct InQueue<'a> {
    limiter: &'a RateLimiter,
    ticket: u64,
}

impl<'a> InQueue<'a> {
    fn join(limiter: &'a RateLimiter) -> Self {
        let mut inner = limiter.inner.lock().expect("rate limiter lock");
        let ticket = inner.next_ticket;
        inner.next_ticket += 1;
        inner.queue.insert(ticket);
        Self { limiter, ticket }
    }
}

impl Drop for InQueue<'_> {
    fn drop(&mut self) {
        self.limiter.leave_queue(self.ticket);
    }
}

#[cfg(test)]
mod tests;
