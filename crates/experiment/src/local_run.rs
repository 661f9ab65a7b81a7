//! `rewardmux run`: one run's learner and workers as processes on loopback, followed to the run's end.
//! The learner stops at the budget, or on Ctrl-C / SIGTERM gracefully (its final checkpoint first); a
//! new run that fails before anything was trained leaves only its worker logs behind.

use std::collections::BTreeSet;
use std::ffi::OsString;
use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};

use rewardmux_actor::RunConfig;
use rewardmux_actor::config::Budget;
use rewardmux_proto::v1;
use rewardmux_service::auth::load_token;
use rewardmux_service::transport::learner_client;
use rewardmux_worker::{TOKEN_ENV, cancel_on_signals, runtime};
use tokio_stream::StreamExt;

use crate::progress::Line;
use crate::supervise::{ChildGuard, let_workers_exit, spawn_learner, spawn_worker, worker_command, workers_gone};
use crate::{ExperimentError, Result};

/// One run to train with local processes.
pub struct LocalRun<'a> {
    /// The run's config as resolved (file, `--set`, `--seed`).
    pub config: &'a RunConfig,
    /// Worker processes.
    pub workers: usize,
    /// The run folder.
    pub out: &'a Path,
    /// Where the learner listens (port 0: a free one).
    pub listen: SocketAddr,
    /// Continue the run in `out` from its newest checkpoint (or start there without one).
    pub resume: bool,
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

/// Trains `run`, calling `announce` with the line that says where the learner is.
pub fn train(run: &LocalRun<'_>, announce: impl FnOnce(&str)) -> Result<Ended> {
    if run.resume {
        return train_processes(run, announce);
    }
    let before = entries(run.out)?;
    match train_processes(run, announce) {
        Err(error) if untrained(run.out) => {
            remove_what_the_run_wrote(run.out, &before)?;
            Err(ExperimentError::Untrained { out: run.out.to_owned(), source: Box::new(error) })
        }
        outcome => outcome,
    }
}

/// The learner and its workers of [`train`], from a folder made ready for them.
fn train_processes(run: &LocalRun<'_>, announce: impl FnOnce(&str)) -> Result<Ended> {
    let out = run.out;
    // The config as resolved, for the learner process to read.
    let config_file = out.join("run-config.toml");
    std::fs::write(&config_file, toml::to_string(run.config)?)?;
    let exe = std::env::current_exe()?;
    let launch = worker_command(run.config, &exe)?;
    let updates_before =
        if run.resume { rewardmux_learner::final_progress(out).map_or(0, |(_, updates)| updates) } else { 0 };
    // Resuming, the learner continues from the newest checkpoint (or starts there if it has none yet).
    let extra: &[&str] = if run.resume { &["--auto-resume"] } else { &[] };
    let (mut learner, url) = spawn_learner(&exe, &config_file, out, run.listen, extra)?;
    announce(&format!("learner at {url} (watch it: rewardmux status --watch --learner {url})"));
    let mut children: Vec<ChildGuard> =
        (0..run.workers).map(|i| spawn_worker(&launch, &url, i, out)).collect::<Result<_>>()?;
    let start = Instant::now();
    let followed = follow_progress(&url, run.config.train.budget, &mut children, out);
    // Asked to stop (or at its budget), the learner writes its final checkpoint and exits.
    let status = learner.0.wait()?;
    let interrupted = followed?;
    let_workers_exit(&mut children)?;
    if !status.success() {
        return Err(ExperimentError::LearnerFailed { status, dir: out.to_owned() });
    }
    if interrupted {
        return Ok(Ended::Interrupted);
    }
    Ok(Ended::Budget { seconds: start.elapsed().as_secs_f64(), updates_before })
}

/// Shows the learner's progress toward `budget` until the run ends; Ctrl-C asks it to shut down
/// gracefully (final checkpoint) instead, and so does every worker failing. True when interrupted.
fn follow_progress(url: &str, budget: Budget, children: &mut [ChildGuard], out: &Path) -> Result<bool> {
    runtime()?.block_on(async {
        let cancel = cancel_on_signals();
        // The learner took $REWARDMUX_TOKEN from this process's environment: this client sends it too.
        let token = load_token(None, TOKEN_ENV)?;
        let mut client = learner_client(url, token.as_deref(), None).await?;
        let bar = crate::progress::bar(budget.total());
        let mut stream = client.watch_status(v1::WatchStatusRequest { interval_ms: 500 }).await?.into_inner();
        let mut workers_checked = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                next = stream.next() => match next {
                    Some(Ok(s)) => {
                        bar.set_position(budget.used(s.episodes, s.env_steps));
                        bar.set_message(Line::of_status(&s).to_string());
                    }
                    _ => break,
                },
                () = cancel.cancelled() => {
                    bar.set_message("stopping: final checkpoint…");
                    // The learner may already be gone; the wait after this tells how it ended.
                    let _ = client.shutdown(v1::ShutdownRequest {}).await;
                    bar.finish_and_clear();
                    return Ok(true);
                }
                _ = workers_checked.tick() => {
                    if let Some(why) = workers_gone(children, out) {
                        bar.finish_and_clear();
                        let _ = client.shutdown(v1::ShutdownRequest {}).await;
                        return Err(ExperimentError::WorkersGone(why));
                    }
                }
            }
        }
        bar.finish_and_clear();
        Ok(false)
    })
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
