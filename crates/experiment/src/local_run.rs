//! One run's learner and workers as processes on loopback, followed to the learner's exit: `rewardmux
//! run` and an experiment's runs over an external environment both train this way ([`train_processes`]
//! is their one loop). The learner stops at the budget, or when asked (Ctrl-C / SIGTERM for `rewardmux
//! run`) gracefully, its final checkpoint first; a new `rewardmux run` that fails before anything was
//! trained leaves only its worker logs behind.

use std::collections::BTreeSet;
use std::ffi::OsString;
use std::net::SocketAddr;
use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use rewardmux_actor::RunConfig;

use crate::progress::{Line, StatusPoll};
use crate::supervise::{ChildGuard, let_workers_exit, spawn_learner, spawn_worker, worker_command, workers_gone};
use crate::{ExperimentError, Result};

/// The file a run's learner process reads its config from: the config as resolved, written into the
/// run folder at each start.
pub const CONFIG_IN_FILE: &str = "config-in.toml";

/// One run to train with local processes.
pub struct LocalRun<'a> {
    /// The run's config as resolved (file, `--set`, `--seed`).
    pub config: &'a RunConfig,
    /// Worker processes to start (0: they are started apart, as a Kubernetes pod's second container).
    pub workers: usize,
    /// The run folder.
    pub out: &'a Path,
    /// Where the learner listens (port 0: a free one).
    pub listen: SocketAddr,
    /// Continue the run in `out` from its newest checkpoint (or start there without one).
    pub resume: bool,
    /// Ctrl-C and SIGTERM ask the learner to stop at its final checkpoint. Only for a process that trains
    /// this one run: a signal handler, once installed, stays for the life of the process, and would
    /// swallow the signals meant for a grid's in-process runs.
    pub stop_on_signals: bool,
}

/// How a local run ended.
pub enum Ended {
    /// At its budget: this invocation's wall time, and the updates made before it (a resume's).
    Budget {
        /// Seconds from the workers' start to the learner's exit.
        seconds: f64,
        /// Updates the run had when this invocation started.
        updates_before: u64,
    },
    /// Stopped by Ctrl-C or SIGTERM, at its final checkpoint.
    Interrupted,
}

/// Trains `run` (`rewardmux run`), calling `announce` with the line that says where the learner is; a
/// new run that fails untrained leaves only its worker logs.
pub fn train(run: &LocalRun<'_>, announce: impl FnOnce(&str)) -> Result<Ended> {
    // Drawn from the first status on, after the announcement.
    let bar = crate::progress::bar(run.config.train.budget.total());
    let outcome = if run.resume {
        train_processes(run, &bar, announce)
    } else {
        let before = entries(run.out)?;
        match train_processes(run, &bar, announce) {
            Err(error) if untrained(run.out) => {
                remove_what_the_run_wrote(run.out, &before)?;
                Err(ExperimentError::Untrained { out: run.out.to_owned(), source: Box::new(error) })
            }
            outcome => outcome,
        }
    };
    bar.finish_and_clear();
    outcome
}

/// The one loop of a run trained by processes: its config written for the learner, the learner and
/// `run.workers` workers started, their progress shown on `bar` until the learner exits (at the budget,
/// or asked to stop), then the workers given time to exit. `announce` gets the learner's line.
pub fn train_processes(run: &LocalRun<'_>, bar: &ProgressBar, announce: impl FnOnce(&str)) -> Result<Ended> {
    let out = run.out;
    let config_file = out.join(CONFIG_IN_FILE);
    std::fs::write(&config_file, toml::to_string(run.config)?)?;
    let exe = std::env::current_exe()?;
    let launch = worker_command(run.config, &exe)?;
    let updates_before =
        if run.resume { rewardmux_learner::final_progress(out).map_or(0, |(_, updates)| updates) } else { 0 };
    // Resuming, the learner continues from the newest checkpoint (or starts there if it has none yet).
    let extra: &[&str] = if run.resume { &["--auto-resume"] } else { &[] };
    let (mut learner, url) = spawn_learner(&exe, &config_file, out, run.listen, extra)?;
    announce(&format!("learner at {url} (watch it: rewardmux status --watch --learner {url})"));
    let mut workers: Vec<ChildGuard> =
        (0..run.workers).map(|i| spawn_worker(&launch, &url, i, out)).collect::<Result<_>>()?;
    let start = Instant::now();
    let followed = follow(run, &url, &mut learner, &mut workers, bar);
    let_workers_exit(&mut workers)?;
    let (status, interrupted) = followed?;
    if !status.success() {
        return Err(ExperimentError::LearnerFailed { status, dir: out.to_owned() });
    }
    if interrupted {
        return Ok(Ended::Interrupted);
    }
    Ok(Ended::Budget { seconds: start.elapsed().as_secs_f64(), updates_before })
}

/// How long a learner asked to stop may take over its final checkpoint before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(120);

/// Why the learner was asked to stop: a signal, or every worker gone (the error, once it has exited).
enum Stop {
    Signal,
    WorkersGone(String),
}

/// Shows the learner's progress toward the budget until it exits; a signal (with
/// `run.stop_on_signals`) asks it to shut down gracefully, and so does every worker failing, which is
/// then the error. The request is repeated until the learner acknowledges it, and a learner that has
/// not exited [`STOP_GRACE`] after it is killed. Returns how it exited and whether it was asked to stop.
fn follow(
    run: &LocalRun<'_>,
    url: &str,
    learner: &mut ChildGuard,
    workers: &mut [ChildGuard],
    bar: &ProgressBar,
) -> Result<(ExitStatus, bool)> {
    let budget = run.config.train.budget;
    bar.set_length(budget.total());
    let mut poll = StatusPoll::new(url)?;
    let signalled = run.stop_on_signals.then(|| poll.cancel_on_signals());
    let mut stopping: Option<(Stop, Instant, bool)> = None;
    loop {
        if let Some(status) = learner.0.try_wait()? {
            return match stopping {
                Some((Stop::WorkersGone(why), ..)) => Err(ExperimentError::WorkersGone(why)),
                stopping => Ok((status, stopping.is_some())),
            };
        }
        if stopping.is_none() {
            if signalled.as_ref().is_some_and(|s| s.is_cancelled()) {
                bar.set_message("stopping: final checkpoint…");
                stopping = Some((Stop::Signal, Instant::now(), false));
            } else if let Some(why) = workers_gone(workers, run.out) {
                stopping = Some((Stop::WorkersGone(why), Instant::now(), false));
            } else if let Some(status) = poll.status() {
                bar.set_position(budget.used(status.episodes, status.env_steps));
                bar.set_message(Line::of_status(&status).to_string());
            }
        }
        if let Some((why, since, acknowledged)) = &mut stopping {
            // Asked until it answers: a learner still starting, or slow to answer, is asked again.
            if !*acknowledged {
                *acknowledged = poll.shutdown();
            }
            if since.elapsed() > STOP_GRACE {
                let _ = learner.0.kill();
                learner.0.wait()?;
                let why = match why {
                    Stop::Signal => "asked by a signal".to_owned(),
                    Stop::WorkersGone(why) => why.clone(),
                };
                let (seconds, dir) = (STOP_GRACE.as_secs(), run.out.to_owned());
                return Err(ExperimentError::LearnerStuck { why, seconds, dir });
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Whether nothing of the run in `out` was trained: no checkpoint with a transition in it, and no
/// episode or update row (a learner that died before its first checkpoint may have written rows).
fn untrained(out: &Path) -> bool {
    let rows = |name: &str| std::fs::read_to_string(out.join(name)).map_or(0, |text| text.lines().count());
    let checkpointed = rewardmux_learner::final_progress(out).is_ok_and(|(progress, _)| progress.env_steps > 0);
    !checkpointed && rows("episodes.csv") <= 1 && rows("updates.jsonl") == 0
}

/// The names in `dir`.
fn entries(dir: &Path) -> Result<BTreeSet<OsString>> {
    Ok(std::fs::read_dir(dir)?.map(|e| e.map(|e| e.file_name())).collect::<std::io::Result<_>>()?)
}

/// Removes what the run wrote into `out` (every entry not in `before`) but its `worker-K.log` files.
fn remove_what_the_run_wrote(out: &Path, before: &BTreeSet<OsString>) -> Result<()> {
    for name in entries(out)?.difference(before) {
        let text = name.to_string_lossy();
        if text.starts_with("worker-") && text.ends_with(".log") {
            continue;
        }
        let path = out.join(name);
        if path.is_dir() { std::fs::remove_dir_all(&path)? } else { std::fs::remove_file(&path)? }
    }
    Ok(())
}
