//! The replay table: the transitions updates sample and the rate limiter that paces those updates
//! (Reverb's table with its limiter), one type that the [`crate::Learner`] owns in one process and in
//! the learner service alike. Its pace is one of two:
//!
//! - **lockstep**: the steps pay for the updates, `replay_ratio` per environment step once replay holds
//!   `learning_starts` transitions, the fraction carried ([`Table::pay`]). A run is then a function of
//!   its seed: the in-process trainer, and a learner service in lockstep, which so train the same run.
//! - **concurrent**: Reverb's samples-per-insert limiter, shared with the service's ingest handlers
//!   ([`Table::limiter`]): a batch waits there before it reaches the table, an update in
//!   [`Table::await_sample`].
//!
//! Either way the limiter counts every insert and sample, so status and checkpoints say the same.

pub mod rate_limiter;

use std::sync::Arc;
use std::time::Duration;

use rand::Rng;
use rewardmux_actor::Transitions;
use rewardmux_actor::config::TrainConfig;

use crate::replay::{ReplayBuffer, StageSpec, StagedBatch};
use rate_limiter::{RateLimitError, RateLimiter, RateLimiterState};

/// Transitions the workers may run ahead of (or behind) the configured replay ratio in concurrent
/// pace: one default worker batch, so the ratio holds within a batch whatever the relative speeds.
pub const RATE_LIMITER_SLACK: f64 = 256.0;

/// How updates follow inserts (see the module's words).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// The steps pay for the updates.
    Lockstep,
    /// Inserts and updates wait on each other within [`RATE_LIMITER_SLACK`].
    Concurrent,
}

impl Pace {
    /// The pace `[train] lockstep` asks a learner service for.
    pub fn of(train: &TrainConfig) -> Self {
        if train.lockstep { Self::Lockstep } else { Self::Concurrent }
    }
}

/// Replay and its rate limiter.
#[derive(Debug)]
pub struct Table {
    replay: ReplayBuffer,
    learning_starts: usize,
    limiter: Arc<RateLimiter>,
}

impl Table {
    /// An empty table around `replay`, paced by `pace` at `train`'s replay ratio from its
    /// `learning_starts` on. Fails on a ratio the concurrent limiter's window cannot hold.
    pub fn new(replay: ReplayBuffer, train: &TrainConfig, pace: Pace) -> Result<Self, RateLimitError> {
        let (ratio, starts) = (train.replay_ratio, train.learning_starts());
        let limiter = match pace {
            Pace::Lockstep => RateLimiter::lockstep(ratio, starts as u64)?,
            Pace::Concurrent => RateLimiter::new(ratio, starts as u64, ratio * RATE_LIMITER_SLACK)?,
        };
        Ok(Self { replay, learning_starts: starts, limiter: Arc::new(limiter) })
    }

    /// The transitions.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// Replaces the transitions (a checkpoint's).
    pub fn restore_replay(&mut self, replay: ReplayBuffer) {
        self.replay = replay;
    }

    /// The limiter, for the ingest handlers to wait on and for status.
    pub fn limiter(&self) -> &Arc<RateLimiter> {
        &self.limiter
    }

    /// Whether the steps pay for the updates.
    pub fn is_lockstep(&self) -> bool {
        self.limiter.is_lockstep()
    }

    /// Whether replay holds enough transitions to learn (`learning_starts`).
    pub fn ready(&self) -> bool {
        self.replay.len() >= self.learning_starts
    }

    /// Stores transitions (in concurrent pace, admitted by the limiter before).
    pub fn insert(&mut self, transitions: &Transitions<'_>) {
        self.replay.add(transitions);
    }

    /// Lockstep: the updates `steps` more environment steps pay for (0 in concurrent pace, whose updates
    /// wait in [`Table::await_sample`]). Steps, not stored transitions: a step whose transition was
    /// dropped as non-finite pays all the same, as it always has.
    pub fn pay(&mut self, steps: usize) -> usize {
        if !self.is_lockstep() {
            return 0;
        }
        self.limiter.pay(steps as u64, self.ready()) as usize
    }

    /// Concurrent: waits up to `timeout` until the limiter admits one update, counted. Lockstep:
    /// refused at once (its updates are paid by steps).
    pub fn await_sample(&self, timeout: Duration) -> Result<(), RateLimitError> {
        if self.is_lockstep() {
            return Err(RateLimitError::Invalid("a lockstep table's updates are paid by its steps".into()));
        }
        self.limiter.await_and_finalize_sample(timeout)
    }

    /// Draws `batch` indices uniformly into `indices` and stages those transitions as `spec` asks.
    pub fn sample(
        &self,
        rng: &mut impl Rng,
        batch: usize,
        spec: &StageSpec,
        indices: &mut Vec<usize>,
        out: &mut StagedBatch,
    ) {
        self.replay.sample_indices(rng, batch, indices);
        self.replay.stage(indices, spec, out);
    }

    /// The limiter's counters and credit, for a checkpoint.
    pub fn state(&self) -> RateLimiterState {
        self.limiter.state()
    }

    /// Restores what [`Table::state`] gave.
    pub fn restore(&self, state: RateLimiterState) {
        self.limiter.restore(state);
    }
}
