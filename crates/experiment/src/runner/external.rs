//! One run of an experiment over an external environment: its own learner process and one worker
//! process (the config's `[env.external] worker`), in lockstep so that the grid repeats as a grid over
//! a built-in environment does, trained by `rewardmux run`'s loop ([`train_processes`]), resumed from
//! its checkpoint like every run (`--auto-resume`), and complete once its `summary.json` has the
//! runner's record.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Instant;

use crate::config::PlannedRun;
use indicatif::ProgressBar;
use rewardmux_learn::RunSummary;
use rewardmux_learn::run_dir::{has_checkpoint, write_atomically};

use super::Settings;
use crate::folder::Progress;
use crate::local_run::{Ended, LocalRun, train_processes};
use crate::{ExperimentError, Result};

/// Trains `run` to its budget with a learner and a worker process on loopback; with
/// `settings.learner_listen`, the learner serves there and its workers are started apart (a Kubernetes
/// pod's second container).
pub(super) fn train_external_run(run: &PlannedRun, dir: &Path, settings: &Settings, bar: &ProgressBar) -> Result<()> {
    let mut config = run.config.clone();
    // Decided: always lockstep, so that every number of the report is a function of its seed.
    config.train.lockstep = true;
    std::fs::create_dir_all(dir)?;
    let progress_file = dir.join(crate::folder::PROGRESS_FILE);
    let mut progress: Progress =
        std::fs::read(&progress_file).ok().and_then(|bytes| serde_json::from_slice(&bytes).ok()).unwrap_or_default();
    if has_checkpoint(&dir.join("checkpoints")) {
        progress.resumes += 1;
    }
    let processes = LocalRun {
        config: &config,
        workers: if settings.learner_listen.is_some() { 0 } else { 1 },
        out: dir,
        listen: settings.learner_listen.unwrap_or(SocketAddr::from(([127, 0, 0, 1], 0))),
        resume: true,
        stop_on_signals: false,
    };
    let announce = |line: &str| match settings.learner_listen {
        Some(_) => bar.set_message(format!("{line}, waiting for its workers")),
        None => bar.set_message("learner and worker"),
    };
    let start = Instant::now();
    let ended = train_processes(&processes, bar, announce);
    progress.wall_seconds += start.elapsed().as_secs_f64();
    write_atomically(&progress_file, &serde_json::to_vec(&progress)?)?;
    if !matches!(ended?, Ended::Budget { .. }) {
        return Err(ExperimentError::BeforeBudget);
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
