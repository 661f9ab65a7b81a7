//! One run of an experiment over an external environment: its own learner process and one worker
//! process (the config's `[env.external] worker`), in lockstep so that the grid repeats as a grid over
//! a built-in environment does, resumed from its checkpoint like every run (`--auto-resume`), and
//! complete once its `summary.json` has the runner's record.

use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::config::PlannedRun;
use indicatif::ProgressBar;
use rewardmux_learn::RunSummary;
use rewardmux_learn::run_dir::{has_checkpoint, write_atomically};

use super::Settings;
use crate::folder::Progress;
use crate::progress::{Line, StatusPoll};
use crate::supervise::{let_workers_exit, spawn_learner, spawn_worker, worker_command, workers_gone};
use crate::{ExperimentError, Result};

/// Trains `run` to its budget with a learner and a worker process on loopback; with
/// `settings.learner_listen`, the learner serves there and its workers are started apart (a Kubernetes
/// pod's second container).
pub(super) fn train_external_run(run: &PlannedRun, dir: &Path, settings: &Settings, bar: &ProgressBar) -> Result<()> {
    let mut config = run.config.clone();
    // Decided: always lockstep, so that every number of the report is a function of its seed.
    config.train.lockstep = true;
    std::fs::create_dir_all(dir)?;
    let config_file = dir.join("config-in.toml");
    std::fs::write(&config_file, toml::to_string(&config)?)?;
    let progress_file = dir.join(crate::folder::PROGRESS_FILE);
    let mut progress: Progress =
        std::fs::read(&progress_file).ok().and_then(|bytes| serde_json::from_slice(&bytes).ok()).unwrap_or_default();
    if has_checkpoint(&dir.join("checkpoints")) {
        progress.resumes += 1;
    }
    let exe = &settings.exe;
    let start = Instant::now();
    let loopback = SocketAddr::from(([127, 0, 0, 1], 0));
    let listen = settings.learner_listen.unwrap_or(loopback);
    let (mut learner, url) = spawn_learner(exe, &config_file, dir, listen, &["--auto-resume"])?;
    let mut workers = match settings.learner_listen {
        Some(_) => {
            bar.set_message(format!("learner at {url}, waiting for its workers"));
            Vec::new()
        }
        None => {
            bar.set_message("learner and worker");
            vec![spawn_worker(&worker_command(&config, exe)?, &url, 0, dir)?]
        }
    };
    let budget = config.train.budget;
    bar.set_length(budget.total());
    let mut poll = StatusPoll::new(&url)?;
    let status = loop {
        if let Some(status) = learner.0.try_wait()? {
            break status;
        }
        if let Some(why) = workers_gone(&mut workers, dir) {
            return Err(ExperimentError::WorkersGone(why));
        }
        if let Some(status) = poll.status() {
            bar.set_position(budget.used(status.episodes, status.env_steps));
            bar.set_message(Line::of_status(&status).to_string());
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let_workers_exit(&mut workers)?;
    progress.wall_seconds += start.elapsed().as_secs_f64();
    write_atomically(&progress_file, &serde_json::to_vec(&progress)?)?;
    if !status.success() {
        return Err(ExperimentError::LearnerFailed { status, dir: dir.into() });
    }
    let (done, updates) = rewardmux_learner::final_progress(dir)?;
    if !config.train.budget.spent(done.episodes, done.env_steps) {
        return Err(ExperimentError::BeforeBudget);
    }
    // The learner's own summary (a worker counts the transitions it dropped as non-finite, so 0 here),
    // completed with the runner's record.
    let mut summary = RunSummary::of(&config, &done, updates, 0);
    summary.experiment = Some(progress.record(&settings.provenance));
    Ok(summary.write(dir)?)
}
