//! The progress line of `train`, `run` and `experiment`, in one form whichever process trains: the
//! 50-episode moving average of the training returns (the paper's window, which `status` and the ending
//! report too), then updates and environment steps per second. Before the window fills, the line says
//! how many episodes it still needs rather than showing a mean of a few episodes or NaN.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rewardmux_learn::metrics::CONVERGENCE_WINDOW;
use rewardmux_learn::run_dir::EpisodeRecord;
use rewardmux_learn::{RunSummary, Trainer};
use rewardmux_proto::v1;
use rewardmux_service::auth::load_token;
use rewardmux_service::transport::{Client, learner_client};
use rewardmux_worker::{TOKEN_ENV, runtime};

/// The bar of `train` and `run`: the budget's position, the line, elapsed and left.
pub const BAR_TEMPLATE: &str = "{bar:40} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}]";

/// A bar toward `total` in [`BAR_TEMPLATE`]'s form.
pub fn bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(ProgressStyle::with_template(BAR_TEMPLATE).expect("a valid template"));
    bar
}

/// What one progress line says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Episodes finished.
    pub episodes: u64,
    /// The mean of the last [`CONVERGENCE_WINDOW`] training returns; `None` before that many.
    pub window_mean: Option<f64>,
    /// Updates per second (this invocation's, or the learner's recent rate).
    pub updates_per_s: f64,
    /// Environment steps per second, counted as `updates_per_s` is.
    pub steps_per_s: f64,
}

impl Line {
    /// The line of an in-process run: its returns so far, and its counts since `seconds` ago.
    pub fn of_returns(returns: &[f64], updates: u64, steps: u64, seconds: f64) -> Self {
        let window_mean = returns
            .len()
            .checked_sub(CONVERGENCE_WINDOW)
            .map(|start| returns[start..].iter().sum::<f64>() / CONVERGENCE_WINDOW as f64);
        let per_second = |count: u64| if seconds > 0.0 { count as f64 / seconds } else { 0.0 };
        Self {
            episodes: returns.len() as u64,
            window_mean,
            updates_per_s: per_second(updates),
            steps_per_s: per_second(steps),
        }
    }

    /// The line of an in-process [`Trainer`] as `record` leaves it: its returns, and its updates and
    /// environment steps since `before` (its summary when this invocation began, `started`).
    pub fn of_trainer(trainer: &Trainer, record: &EpisodeRecord, before: &RunSummary, started: Instant) -> Self {
        let updates = trainer.agent().updates() - before.updates;
        let steps = record.env_steps - before.env_steps;
        Self::of_returns(trainer.returns(), updates, steps, started.elapsed().as_secs_f64())
    }

    /// The line of a learner process, from its status (whose window mean is NaN until it fills).
    pub fn of_status(status: &v1::LearnerStatus) -> Self {
        Self {
            episodes: status.episodes,
            window_mean: status.recent_mean_return.is_finite().then_some(status.recent_mean_return),
            updates_per_s: status.updates_per_s,
            steps_per_s: status.ingest_per_s,
        }
    }
}

impl std::fmt::Display for Line {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.window_mean {
            Some(mean) => write!(f, "avg{CONVERGENCE_WINDOW} {mean:.1}")?,
            None => {
                let missing = CONVERGENCE_WINDOW as u64 - self.episodes.min(CONVERGENCE_WINDOW as u64);
                let episodes = if missing == 1 { "episode" } else { "episodes" };
                write!(f, "avg{CONVERGENCE_WINDOW} in {missing} {episodes}")?
            }
        }
        write!(f, " | {:.0} updates/s | {:.0} steps/s", self.updates_per_s, self.steps_per_s)
    }
}

/// A learner process's status for a loop with no async runtime of its own (the supervision of a run's
/// processes, [`crate::local_run::train_processes`]): asked for at most once a second, and nothing while the learner does not answer
/// (not yet listening, or gone), so that the progress line never holds up the supervision.
pub(crate) struct StatusPoll {
    runtime: tokio::runtime::Runtime,
    url: String,
    token: Option<String>,
    client: Option<Client>,
    last: Option<Instant>,
}

impl StatusPoll {
    const INTERVAL: Duration = Duration::from_secs(1);
    const ANSWER_WITHIN: Duration = Duration::from_millis(500);

    /// A poll of the learner at `url`, with the token this process's environment gives (as the
    /// learner took it from there).
    pub(crate) fn new(url: &str) -> crate::Result<Self> {
        let token = load_token(None, TOKEN_ENV)?;
        Ok(Self { runtime: runtime()?, url: url.to_owned(), token, client: None, last: None })
    }

    /// The learner's status, when a second has passed since the last ask and it answers in time.
    pub(crate) fn status(&mut self) -> Option<v1::LearnerStatus> {
        if self.last.is_some_and(|last| last.elapsed() < Self::INTERVAL) {
            return None;
        }
        self.last = Some(Instant::now());
        let Self { runtime, url, token, client, .. } = self;
        runtime.block_on(async {
            let asked = async {
                let status = connected(client, url, token.as_deref()).await?.get_status(v1::StatusRequest {}).await;
                status.map(tonic::Response::into_inner).ok()
            };
            tokio::time::timeout(Self::ANSWER_WITHIN, asked).await.ok().flatten()
        })
    }

    /// A token fired by Ctrl-C or SIGTERM from now on (the handler runs on this poll's runtime).
    pub(crate) fn cancel_on_signals(&self) -> tokio_util::sync::CancellationToken {
        let _inside = self.runtime.enter();
        rewardmux_worker::cancel_on_signals()
    }

    /// Asks the learner to shut down gracefully (its final checkpoint, then exit); whether it
    /// acknowledged within two seconds (a learner gone, not yet listening, or refusing says no).
    pub(crate) fn shutdown(&mut self) -> bool {
        let Self { runtime, url, token, client, .. } = self;
        runtime.block_on(async {
            let asked =
                async { connected(client, url, token.as_deref()).await?.shutdown(v1::ShutdownRequest {}).await.ok() };
            tokio::time::timeout(Duration::from_secs(2), asked).await.ok().flatten().is_some()
        })
    }
}

/// The client of `url`, connected now if it was not (none while the learner does not answer).
async fn connected<'c>(client: &'c mut Option<Client>, url: &str, token: Option<&str>) -> Option<&'c mut Client> {
    if client.is_none() {
        *client = learner_client(url, token, None).await.ok();
    }
    client.as_mut()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn before_the_window_fills_the_line_counts_down_instead_of_showing_a_mean() {
        let line = Line::of_returns(&[10.0; 12], 300, 600, 2.0);
        assert_eq!(line.to_string(), "avg50 in 38 episodes | 150 updates/s | 300 steps/s");
        let status = v1::LearnerStatus { episodes: 49, recent_mean_return: f64::NAN, ..Default::default() };
        assert_eq!(Line::of_status(&status).to_string(), "avg50 in 1 episode | 0 updates/s | 0 steps/s");
    }

    #[test]
    fn a_full_window_gives_the_mean_of_the_last_fifty_returns_as_status_does() {
        let returns: Vec<f64> = (1..=60).map(f64::from).collect();
        let line = Line::of_returns(&returns, 0, 0, 0.0);
        // Returns 11..=60: mean 35.5.
        assert_eq!(line.window_mean, Some(35.5));
        let status = v1::LearnerStatus {
            episodes: 60,
            recent_mean_return: 35.5,
            updates_per_s: 0.0,
            ingest_per_s: 0.0,
            ..Default::default()
        };
        assert_eq!(Line::of_status(&status), line);
        assert_eq!(line.to_string(), "avg50 35.5 | 0 updates/s | 0 steps/s");
    }
}
