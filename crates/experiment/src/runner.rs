//! The experiment runner: an experiment grid, several runs at a time, every run resumable.
//!
//! Folder layout: `DIR/experiment.toml` (the experiment file as given), `DIR/runs/<run>/` with the
//! run's `config.toml`, `episodes.csv`, `updates.jsonl`, `checkpoints/` (the newest only) and, once the
//! run is complete, `networks.safetensors` (the trained networks) and `summary.json`, written last: a
//! run with it is skipped, a run without it continues from its newest checkpoint (episodes in progress
//! restart; rows written after that checkpoint are cut away first). `DIR/invocations.jsonl` records
//! every invocation's command, cores and wall time.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use crate::config::{ExperimentConfig, PlannedRun};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rewardmux_learn::run_dir::{CHECKPOINTS_DIR, CONFIG_FILE, NETWORKS_FILE, has_checkpoint, write_atomically};
use rewardmux_learn::{Checkpointing, FolderRun, Provenance};

use crate::folder::{Invocation, PROGRESS_FILE, Progress, completed, load_experiment, record_invocation, run_dir};
use crate::progress::Line;
use crate::{ExperimentError, Result};

mod external;

/// How an invocation trains its runs, beside the grid itself.
#[derive(Debug, Clone)]
pub struct Settings {
    /// For a run over an external environment: its learner listens here and waits for workers started
    /// apart (a second container of a pod) instead of starting the config's own.
    pub learner_listen: Option<SocketAddr>,
    /// The `rewardmux` binary, which an external run starts as its learner and, for a built-in
    /// environment, as its worker.
    pub exe: PathBuf,
    /// The command line, for `invocations.jsonl`.
    pub command: String,
    /// What trains the runs, recorded in their summaries and the invocation's line.
    pub provenance: Provenance,
}

/// An experiment read, planned and in possession of its folder.
#[derive(Debug)]
pub struct Grid {
    experiment: ExperimentConfig,
    runs: Vec<PlannedRun>,
    out: PathBuf,
}

/// The runs an invocation trains, in order, and how many at a time.
#[derive(Debug)]
pub struct Schedule<'a> {
    /// The runs of the plan already complete.
    pub complete: usize,
    /// The incomplete runs chosen, seed by seed.
    pub pending: Vec<&'a PlannedRun>,
    /// Runs trained at the same time.
    pub workers: usize,
}

/// `--plan`: the names of the runs of the experiment at `config_path`, in the order the grid runs
/// them (an index into it is `--only`'s).
pub fn plan(config_path: &Path) -> Result<Vec<String>> {
    let (_, experiment) = load_experiment(config_path)?;
    let runs = experiment.plan(config_path.parent().unwrap_or(Path::new(".")))?;
    Ok(runs.into_iter().map(|run| run.name).collect())
}

impl Grid {
    /// Reads and plans the experiment at `config_path`, and claims `out` for it: writes its
    /// `experiment.toml`, or checks that the one there is the same (so several processes — the pods of
    /// a Kubernetes Indexed Job — can share one folder).
    pub fn claim(config_path: &Path, out: &Path) -> Result<Self> {
        let (text, experiment) = load_experiment(config_path)?;
        let runs = experiment.plan(config_path.parent().unwrap_or(Path::new(".")))?;
        std::fs::create_dir_all(out).map_err(|source| ExperimentError::Create { path: out.into(), source })?;
        let saved = out.join("experiment.toml");
        match std::fs::read_to_string(&saved) {
            Ok(existing) if existing != text => {
                return Err(ExperimentError::DifferentExperiment { out: out.into(), config: config_path.into() });
            }
            Ok(_) => {}
            // A plain run's folder (`run --out runs/acrobot`, then the experiment's default
            // `runs/acrobot`) was taken over silently; its files would sit among the experiment's.
            Err(_) if out.join(CONFIG_FILE).exists() || out.join("episodes.csv").exists() => {
                return Err(ExperimentError::HoldsARun(out.into()));
            }
            Err(_) => write_atomically(&saved, text.as_bytes())?,
        }
        Ok(Self { experiment, runs, out: out.to_owned() })
    }

    /// The runs of the plan, in its order.
    pub fn runs(&self) -> &[PlannedRun] {
        &self.runs
    }

    /// The incomplete runs of the plan, or with `only` the run of that index if incomplete, seed by
    /// seed (every arm of the first seed, then the next): a grid stopped early still has whole paired
    /// seeds, the unit every comparison of the report is made on.
    pub fn schedule(&self, only: Option<usize>, parallel: Option<usize>) -> Result<Schedule<'_>> {
        let chosen = match only {
            Some(index) if index >= self.runs.len() => {
                return Err(ExperimentError::NotInPlan { index, runs: self.runs.len() });
            }
            Some(index) => index..index + 1,
            None => 0..self.runs.len(),
        };
        // Each run's summary is read once: which runs are complete decides both the count and the work.
        let done: Vec<bool> = self.runs.iter().map(|r| completed(&run_dir(&self.out, &r.name)).is_some()).collect();
        let complete = done.iter().filter(|&&d| d).count();
        let mut pending: Vec<&PlannedRun> = chosen.filter(|&i| !done[i]).map(|i| &self.runs[i]).collect();
        pending.sort_by_key(|r| self.experiment.seeds.iter().position(|&s| s == r.seed));
        let workers = parallel.unwrap_or(self.experiment.parallel).clamp(1, pending.len().max(1));
        Ok(Schedule { complete, pending, workers })
    }

    /// Trains the runs of `schedule`, `schedule.workers` at a time, with a progress bar each, and
    /// records the invocation; returns one line per run that failed (the others are complete).
    pub fn train(&self, schedule: &Schedule<'_>, settings: &Settings) -> Result<Vec<String>> {
        let started = Instant::now();
        let id = invocation_id();
        self.record_invocation(&id, None, schedule, settings)?;
        let bars = MultiProgress::new();
        let grid = bars.add(ProgressBar::new(self.runs.len() as u64));
        grid.set_style(ProgressStyle::with_template("runs {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}]")?);
        grid.set_position(schedule.complete as u64);
        let next = AtomicUsize::new(0);
        let failures = Mutex::new(Vec::new());
        let checkpoint_every = Duration::from_secs(self.experiment.checkpoint_seconds);
        std::thread::scope(|scope| {
            for _ in 0..schedule.workers {
                let bar = bars.add(ProgressBar::new(0));
                bar.set_style(
                    ProgressStyle::with_template("{prefix:32} {bar:30} {pos}/{len} {msg}").expect("valid template"),
                );
                let (next, failures, grid) = (&next, &failures, &grid);
                scope.spawn(move || {
                    rewardmux_learn::threads::pin_current_thread();
                    while let Some(run) = schedule.pending.get(next.fetch_add(1, Ordering::Relaxed)) {
                        bar.set_prefix(run.name.clone());
                        let dir = run_dir(&self.out, &run.name);
                        match train_run(run, &dir, checkpoint_every, settings, &bar) {
                            Ok(()) => grid.inc(1),
                            Err(e) => {
                                let message = format!("{}: {}", run.name, crate::error::chain(&e));
                                grid.println(format!("failed: {message}"));
                                failures.lock().expect("no panics while held").push(message);
                            }
                        }
                    }
                    bar.finish_and_clear();
                });
            }
        });
        grid.finish_and_clear();
        self.record_invocation(&id, Some(started.elapsed()), schedule, settings)?;
        Ok(failures.into_inner().expect("threads joined"))
    }

    /// The invocation's line: at its start without a wall time, at its end with one, in the same place.
    fn record_invocation(
        &self,
        id: &str,
        elapsed: Option<Duration>,
        schedule: &Schedule<'_>,
        settings: &Settings,
    ) -> Result<()> {
        let invocation = Invocation {
            command: settings.command.clone(),
            cores: std::thread::available_parallelism().map_or(1, usize::from),
            parallel: schedule.workers,
            runs: schedule.pending.len(),
            wall_seconds: elapsed.map(|e| e.as_secs_f64()),
            id: Some(id.to_owned()),
            provenance: Some(settings.provenance.clone()),
        };
        record_invocation(&self.out, &invocation)
    }
}

/// This process's id and the start time in nanoseconds: unique among the invocations of one folder.
fn invocation_id() -> String {
    let since_epoch = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    format!("{}-{}", std::process::id(), since_epoch.as_nanos())
}

/// Trains one run to its budget, continuing from its newest checkpoint when it has one.
fn train_run(run: &PlannedRun, dir: &Path, every: Duration, settings: &Settings, bar: &ProgressBar) -> Result<()> {
    if run.config.env.external.is_some() {
        return external::train_external_run(run, dir, settings, bar);
    }
    let resume = has_checkpoint(&dir.join(CHECKPOINTS_DIR));
    let (mut folder, note) = FolderRun::open(run.config.clone(), dir, resume, Checkpointing { every, keep: 1 })?;
    let mut progress = Progress::default();
    if resume {
        if let Some(note) = note {
            bar.println(format!("{}: {note}", run.name));
        }
        progress = serde_json::from_slice(&std::fs::read(dir.join(PROGRESS_FILE))?)?;
        progress.resumes += 1;
    }
    let budget = run.config.train.budget;
    bar.set_length(budget.total());
    let (started, before) = (Instant::now(), folder.trainer.summary());
    // Wall time is added up at every checkpoint.
    folder.train(
        &AtomicBool::new(false),
        |trainer, record| {
            bar.set_position(budget.used(record.episode, record.env_steps));
            bar.set_message(Line::of_trainer(trainer, record, &before, started).to_string());
        },
        |since_last| {
            progress.wall_seconds += since_last.as_secs_f64();
            Ok(write_atomically(&dir.join(PROGRESS_FILE), &serde_json::to_vec(&progress)?)?)
        },
    )?;
    // The trained networks alone: what the report draws the selector from, small enough to commit.
    let trainer = &folder.trainer;
    trainer.agent().save_networks(&dir.join(NETWORKS_FILE)).map_err(rewardmux_learn::LearnError::from)?;
    let mut summary = trainer.summary();
    summary.experiment = Some(progress.record(&settings.provenance));
    Ok(summary.write(dir)?)
}
