//! The acting thread of a worker session: the environment loop with the wire as its adder and the
//! pushed weights as its variable source, cutting batches and waiting for credits (and, in lockstep,
//! for the policy trained on the last batch).

use std::sync::atomic::Ordering;
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use rewardmux_actor::{EnvironmentLoop, VariableSource};
use rewardmux_envs::EnvError;
use rewardmux_proto::v1;
use rewardmux_service::convert::WireAdder;
use tokio_util::sync::CancellationToken;

use crate::counters::WorkerCounters;

/// The newest policy the learner pushed.
#[derive(Default)]
pub(crate) struct LatestWeights {
    pub(crate) version: u64,
    pub(crate) params: Vec<f32>,
    pub(crate) finished: bool,
}

/// The newest weights, shared by the weights task (which sets them) and the acting thread (which
/// reads them, and in lockstep waits for a version: woken when one arrives, not polling).
#[derive(Default)]
pub(crate) struct SharedWeights {
    pub(crate) newest: Mutex<LatestWeights>,
    arrived: Condvar,
}

impl SharedWeights {
    pub(crate) fn new(first: LatestWeights) -> Self {
        Self { newest: Mutex::new(first), arrived: Condvar::new() }
    }

    /// Replaces the newest weights and wakes a waiting acting thread.
    pub(crate) fn set(&self, weights: LatestWeights) {
        *self.newest.lock().expect("weights lock") = weights;
        self.arrived.notify_all();
    }

    pub(crate) fn finished(&self) -> bool {
        self.newest.lock().expect("weights lock").finished
    }

    /// Waits until weights of `version` or later (or the run's end) have arrived; false if the session
    /// ends first (checked at least every 50 ms: a cancellation does not notify).
    fn wait_for(&self, version: u64, over: &CancellationToken) -> bool {
        let mut newest = self.newest.lock().expect("weights lock");
        while newest.version < version && !newest.finished {
            if over.is_cancelled() {
                return false;
            }
            newest = self.arrived.wait_timeout(newest, Duration::from_millis(50)).expect("weights lock").0;
        }
        true
    }
}

/// The acting thread's variable source: the newest weights the stream delivered.
struct PushedWeights<'a>(&'a Mutex<LatestWeights>);

impl VariableSource for PushedWeights<'_> {
    fn refresh(&mut self, version: &mut u64, params: &mut Vec<f32>) -> bool {
        let latest = self.0.lock().expect("weights lock");
        let newer = latest.version != *version;
        if newer {
            params.clone_from(&latest.params);
            *version = latest.version;
        }
        newer
    }
}

/// Batches a worker may have sent and not yet seen acknowledged.
pub(crate) const BATCHES_IN_FLIGHT: usize = 2;

/// What the acting thread shares with the session's async tasks.
pub(crate) struct Link<'a> {
    pub(crate) latest: &'a SharedWeights,
    pub(crate) batches: &'a tokio::sync::mpsc::Sender<v1::TransitionBatch>,
    pub(crate) credits: &'a std::sync::mpsc::Receiver<u64>,
    pub(crate) session_over: &'a CancellationToken,
}

/// How the acting thread cuts its transitions into batches.
pub(crate) struct Batching {
    pub(crate) worker_id: u32,
    /// Transitions per batch.
    pub(crate) transitions: usize,
    pub(crate) lockstep: bool,
}

impl Link<'_> {
    /// Waits for a credit, then hands `batch` to the stream; false when the session is over.
    fn send(&self, batch: v1::TransitionBatch) -> bool {
        self.credit().is_some() && self.batches.blocking_send(batch).is_ok()
    }

    /// Lockstep: hands `batch` to the stream, waits for its ack, then for the policy it names; false
    /// when the session is over.
    fn send_in_lockstep(&self, batch: v1::TransitionBatch) -> bool {
        if self.batches.blocking_send(batch).is_err() {
            return false;
        }
        let Some(version) = self.credit() else { return false };
        self.latest.wait_for(version, self.session_over)
    }

    /// The next credit (the acknowledged batch's policy version), or `None` once the session is over.
    fn credit(&self) -> Option<u64> {
        loop {
            if self.session_over.is_cancelled() {
                return None;
            }
            match self.credits.recv_timeout(Duration::from_millis(50)) {
                Ok(version) => return Some(version),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return None,
            }
        }
    }
}

/// The worker's side of the one acting path: the environment loop with the wire as its adder and the
/// pushed weights as its variable source.
/// Returns when the session is over, or with the error of environments that failed.
pub(crate) fn act_loop(
    mut acting: EnvironmentLoop,
    batching: Batching,
    link: &Link<'_>,
    counters: &WorkerCounters,
) -> Result<(), EnvError> {
    let mut adder = WireAdder::new(batching.worker_id);
    let mut weights = PushedWeights(&link.latest.newest);
    while !link.session_over.is_cancelled() {
        acting.refresh(&mut weights);
        let episodes_before = adder.batch.episodes.len();
        let steps = acting.step(&mut adder)?;
        // As the learner counts them: an episode with a dropped transition is sent as incomplete, not counted.
        let complete = adder.batch.episodes[episodes_before..].iter().filter(|e| !e.incomplete).count();
        counters.episodes.fetch_add(complete as u64, Ordering::Relaxed);
        counters.env_steps.fetch_add(steps as u64, Ordering::Relaxed);
        counters.skipped_nonfinite.store(acting.skipped_nonfinite(), Ordering::Relaxed);
        if adder.batch.len as usize >= batching.transitions {
            let mut batch = adder.take();
            if rewardmux_actor::failpoint::failpoint("worker-invalid-batch") {
                // As a worker with a bug would send it: the learner refuses the whole batch.
                batch.reward[0] = f32::NAN;
            }
            let sent = if batching.lockstep { link.send_in_lockstep(batch) } else { link.send(batch) };
            if !sent {
                return Ok(());
            }
        }
    }
    Ok(())
}
