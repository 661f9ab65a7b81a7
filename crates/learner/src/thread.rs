//! The learner thread: owns libtorch; inserts admitted batches into replay, takes the updates the rate
//! limiter allows, publishes weights, writes the run folder's rows and checkpoints.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};
use std::time::Duration;

use rewardmux_actor::config::Budget;
use rewardmux_learn::run_dir::{RunWriter, prune_checkpoints, write_checkpoint};
use rewardmux_learn::table::rate_limiter::{RateLimitError, RateLimiterState};
use rewardmux_learn::{LearnError, Learner, Progress};
use rewardmux_proto::v1;
use rewardmux_service::convert::transitions;
use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use crate::state::{Command, ServiceCounters, Shared};
use crate::status;

/// How long a failed learner keeps answering (health NOT_SERVING) before it stops.
const FAILURE_GRACE: Duration = Duration::from_secs(2);

/// What a checkpoint saves besides the learner: `service.json`.
#[derive(Debug, Serialize, Deserialize)]
pub struct ServiceFile {
    /// Steps, episodes, returns.
    pub progress: Progress,
    /// The service's counters.
    pub counters: ServiceCounters,
    /// The replay table's counts and lockstep credit.
    pub limiter: RateLimiterState,
    /// Updates done (also in the agent's tensors; here for readers without libtorch).
    pub updates: u64,
    /// Why the learner thread had failed when it wrote this checkpoint, if it had: a resume says so.
    /// (Not a folder name of its own: names sort by age, and a suffix would sort a failure checkpoint
    /// after a later one of the same update count.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub written_after_failure: Option<String>,
}

/// The schedule the thread keeps, read from the config and options once by the builder.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    /// When the run stops.
    pub budget: Budget,
    /// Updates between two rows of `updates.jsonl` and of `selection.csv`.
    pub logs: rewardmux_learn::learner::UpdateLogs,
    /// Updates between two published policy versions.
    pub publish_every: u64,
    /// Updates between periodic checkpoints (0: none).
    pub checkpoint_every: u64,
    /// Checkpoints kept (0: all).
    pub keep_checkpoints: usize,
}

/// The thread's parts.
pub struct LearnerThread {
    /// Replay, agent, sampler.
    pub learner: Learner,
    /// State shared with the handlers.
    pub shared: Arc<Shared>,
    /// Commands from the handlers.
    pub commands: Receiver<Command>,
    /// Where new weights go out.
    pub publish: watch::Sender<Arc<v1::Weights>>,
    /// The checkpoints folder.
    pub checkpoints: PathBuf,
    /// `episodes.csv` and `updates.jsonl`.
    pub writer: RunWriter,
    /// The schedule.
    pub schedule: Schedule,
    /// The newest checkpoint written and its update count: a Checkpoint request with no update since
    /// is answered with it instead of another full write of replay.
    pub last_checkpoint: Option<(PathBuf, u64)>,
    /// Lockstep: a periodic checkpoint fell due within a batch's updates, and is written at its end.
    pub checkpoint_due: bool,
}

impl LearnerThread {
    /// Runs until the budget is spent or the cancellation token fires; then a final checkpoint, the
    /// final weights (`finished`), and everything stops.
    ///
    /// A panic or an error in the thread is caught: health turns NOT_SERVING, a final checkpoint of the last
    /// complete update is attempted (an update changes the parameters only in its last, all-or-nothing
    /// Adam step), and after a short grace, in which probes and workers see the failure, everything
    /// stops and the learner exits non-zero. The workers are not told the run is finished: they retry
    /// until a restarted learner (`--auto-resume`) takes them back.
    pub fn run(mut self) {
        let served = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.serve()));
        // An error (a full disk under episodes.csv) is a failure as a panic is: the run is not finished,
        // and saying so would stop the workers and leave a run that looks complete.
        let failure = match served {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(format!("the learner thread stopped: {e}")),
            Err(panic) => {
                let why = panic
                    .downcast_ref::<&str>()
                    .copied()
                    .or_else(|| panic.downcast_ref::<String>().map(String::as_str));
                Some(format!("the learner thread panicked ({})", why.unwrap_or("?")))
            }
        };
        if let Some(why) = &failure {
            tracing::error!("{why}: a final checkpoint, then exit");
            self.shared.failed.store(true, std::sync::atomic::Ordering::SeqCst);
            self.shared.failure.notify_one();
        }
        // Budget reached, shutdown or failure: a final checkpoint, then tell the workers and stop.
        if let Err(e) = self.checkpoint_noting(failure.clone()) {
            tracing::error!("final checkpoint failed: {e}");
        }
        if failure.is_some() {
            std::thread::sleep(FAILURE_GRACE);
        } else {
            self.publish_weights(true);
        }
        self.shared.limiter.cancel();
        self.shared.cancel.cancel();
    }

    /// Whether the run is over: its budget spent, or the learner asked to stop.
    fn over(&self) -> bool {
        let progress = self.learner.progress();
        self.schedule.budget.spent(progress.episodes, progress.env_steps) || self.shared.cancel.is_cancelled()
    }

    fn serve(&mut self) -> Result<(), LearnError> {
        loop {
            self.shared.heartbeat.store(crate::state::unix_ms(), std::sync::atomic::Ordering::Relaxed);
            // Checked before every command: in lockstep the batch that spends the budget is answered
            // with weights, and the worker's next batch could otherwise be trained on before the learner
            // stops, one batch past the trainer's run (seen as a different final policy under load).
            loop {
                if self.over() {
                    return Ok(());
                }
                match self.commands.try_recv() {
                    Ok(command) => self.handle(command)?,
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return Ok(()),
                }
            }
            let table = self.learner.table();
            if !table.is_lockstep() && table.ready() {
                match table.await_sample(Duration::from_millis(5)) {
                    Ok(()) => {
                        self.update()?;
                        continue;
                    }
                    Err(RateLimitError::Cancelled) => return Ok(()),
                    Err(_) => {}
                }
            }
            match self.commands.recv_timeout(Duration::from_millis(5)) {
                Ok(command) => self.handle(command)?,
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Ok(()),
            }
        }
    }

    fn handle(&mut self, command: Command) -> Result<(), LearnError> {
        match command {
            Command::Insert(batch, ends, reply) => {
                self.insert(&batch, &ends)?;
                if let Some(reply) = reply {
                    // The stream may be gone; the batch is in either way.
                    let _ = reply.send(self.publish_weights(false));
                }
            }
            Command::Checkpoint(reply) => {
                // A caller that gave up is not written for; a burst of requests between two updates
                // costs one write (before, each queued a full replay write, carried out even for callers
                // long gone).
                if reply.is_closed() {
                    return Ok(());
                }
                let updates = self.learner.agent().updates();
                let result = match &self.last_checkpoint {
                    Some((path, at)) if *at == updates && path.exists() => Ok((path.clone(), updates)),
                    _ => self.checkpoint(),
                };
                let _ = reply.send(result);
            }
        }
        Ok(())
    }

    /// Puts a batch's transitions into replay and its finished episodes into `episodes.csv`.
    /// In lockstep it also takes the updates the batch pays for, before its episodes are counted, in the
    /// trainer's order (steps, updates, episode rows).
    fn insert(&mut self, batch: &v1::TransitionBatch, ends: &[rewardmux_actor::EpisodeEnd]) -> Result<(), LearnError> {
        self.learner.insert(&transitions(batch));
        // Concurrent, none are due here: updates wait on the table's limiter in `serve`.
        let due = self.learner.count_steps(u64::from(batch.len));
        for _ in 0..due {
            self.update()?;
        }
        for record in self.learner.finish_episodes(ends, batch.worker_id) {
            self.writer.episode(&record, self.shared.environment.signal_names.len())?;
        }
        // The learner owns the progress; the status reads the copy brought up to date here, once.
        let mut state = self.shared.lock();
        self.learner.progress().update_copy(&mut state.progress);
        state.workers.inserted(batch.worker_id, u64::from(batch.len));
        state.learner.replay_len = self.learner.replay().len() as u64;
        drop(state);
        // In lockstep a checkpoint holds whole batches: one written among a batch's updates would hold
        // the batch's steps and credit but not its remaining updates or its episodes, and a run resumed
        // from it would part from the run that was not stopped.
        if std::mem::take(&mut self.checkpoint_due)
            && let Err(e) = self.checkpoint()
        {
            tracing::error!("periodic checkpoint failed: {e}");
        }
        Ok(())
    }

    fn update(&mut self) -> Result<(), LearnError> {
        if rewardmux_learn::failpoint::failpoint("learner-update") {
            panic!("failpoint learner-update");
        }
        if rewardmux_learn::failpoint::failpoint("learner-stall") {
            // Stuck as in a write to a hung disk: alive, but never back.
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        let env_steps = self.learner.progress().env_steps;
        let outcome = self.learner.update_recorded(self.schedule.logs, env_steps, Some(&mut self.writer))?;
        let updates = self.learner.agent().updates();
        {
            let mut state = self.shared.lock();
            state.learner.updates = updates;
            state.learner.skipped_updates = self.learner.agent().skipped_updates();
            state.learner.selection_fraction = self.learner.selection_fractions();
            if let Some(metrics) = outcome.metrics {
                state.learner.metrics = metrics;
            }
        }
        if !self.learner.table().is_lockstep() && updates.is_multiple_of(self.schedule.publish_every.max(1)) {
            self.publish_weights(false);
        }
        let periodic = self.schedule.checkpoint_every > 0 && updates.is_multiple_of(self.schedule.checkpoint_every);
        if periodic && self.learner.table().is_lockstep() {
            self.checkpoint_due = true;
        } else if periodic && let Err(e) = self.checkpoint() {
            tracing::error!("periodic checkpoint failed: {e}");
        }
        Ok(())
    }

    fn publish_weights(&mut self, finished: bool) -> u64 {
        let mut params = Vec::new();
        self.learner.agent().policy_weights(&mut params);
        if params.iter().any(|p| !p.is_finite()) {
            // Unreachable while the Adam step refuses non-finite values; a last guard all the same.
            tracing::error!("the policy holds a non-finite parameter: not published");
            params = self.shared.weights.borrow().params.clone();
        }
        let version = {
            let mut state = self.shared.lock();
            state.counters.weights_version += 1;
            state.counters.weights_version
        };
        self.publish.send_replace(Arc::new(status::weights(version, params, finished)));
        version
    }

    /// Writes a checkpoint of the learner, the progress, the counters and the rate limiter, with the run
    /// folder's rows flushed first so that they hold at least what it holds.
    fn checkpoint(&mut self) -> Result<(PathBuf, u64), LearnError> {
        self.checkpoint_noting(None)
    }

    /// [`Self::checkpoint`], noting in `service.json` the failure it was written after, if any.
    fn checkpoint_noting(&mut self, failure: Option<String>) -> Result<(PathBuf, u64), LearnError> {
        let updates = self.learner.agent().updates();
        let file = {
            let state = self.shared.lock();
            ServiceFile {
                progress: self.learner.progress().clone(),
                counters: state.counters.clone(),
                limiter: self.learner.table().state(),
                updates,
                written_after_failure: failure,
            }
        };
        self.writer.flush()?;
        let path = write_checkpoint(&self.checkpoints, updates, |dir| {
            self.learner.save(dir)?;
            std::fs::write(dir.join("service.json"), serde_json::to_vec(&file)?)?;
            Ok(())
        })?;
        if self.schedule.keep_checkpoints > 0 {
            prune_checkpoints(&self.checkpoints, self.schedule.keep_checkpoints)?;
        }
        self.last_checkpoint = Some((path.clone(), updates));
        Ok((path, updates))
    }
}
