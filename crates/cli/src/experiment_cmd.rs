//! `rewardmux experiment`: an experiment grid, several runs at a time, every run resumable.
//!
//! Folder layout: `DIR/experiment.toml` (the experiment file as given), `DIR/runs/<run>/` with the
//! run's `config.toml`, `episodes.csv`, `updates.jsonl`, `checkpoints/` (the newest only) and, once the
//! run is complete, `networks.safetensors` (the trained networks) and `summary.json`, written last: a run with it is skipped, a run without it continues
//! from its newest checkpoint (episodes in progress restart; rows written after that checkpoint are cut
//! away first). `DIR/invocations.jsonl` records every invocation's command, cores and wall time.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rewardmux_learn::experiment::{ExperimentConfig, PlannedRun};
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, moving_average};
use rewardmux_learn::run_dir::{
    CONFIG_FILE, NETWORKS_FILE, SUMMARY_FILE, has_checkpoint, prune_checkpoints, write_atomically,
};

use crate::experiment_dir::{CompletedRun, Invocation, Provenance, completed, load_experiment, run_dir};
use rewardmux_learn::{RunSummary, Trainer};
use serde::{Deserialize, Serialize};

/// `progress.json`, written with every checkpoint: what [`CompletedRun`] adds up across resumptions.
#[derive(Debug, Default, Serialize, Deserialize)]
pub(crate) struct Progress {
    pub(crate) wall_seconds: f64,
    pub(crate) resumes: u32,
}

/// Reads and plans the experiment at `config_path`, and claims `out` for it: writes its
/// `experiment.toml`, or checks that the one there is the same (so several processes — the pods of a
/// Kubernetes Indexed Job — can share one folder).
fn claim(config_path: &Path, out: &Path) -> Result<(ExperimentConfig, Vec<PlannedRun>)> {
    let (text, experiment) = load_experiment(config_path)?;
    let runs = experiment.plan(config_path.parent().unwrap_or(Path::new(".")))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let saved = out.join("experiment.toml");
    match std::fs::read_to_string(&saved) {
        Ok(existing) if existing != text => bail!(
            "{} holds a different experiment (its experiment.toml differs from {}); choose another --out",
            out.display(),
            config_path.display()
        ),
        Ok(_) => {}
        // A plain run's folder (`run --out runs/acrobot`, then the experiment's default `runs/acrobot`)
        // was taken over silently; its files would sit among the experiment's.
        Err(_) if out.join(CONFIG_FILE).exists() || out.join("episodes.csv").exists() => bail!(
            "{} holds a run ({CONFIG_FILE}, episodes.csv), not an experiment; choose another --out",
            out.display()
        ),
        Err(_) => write_atomically(&saved, text.as_bytes())?,
    }
    Ok((experiment, runs))
}

/// `--plan`: one line per run, its index (for `--only`) and name, in the order the grid runs them.
pub fn plan(config_path: &Path) -> Result<()> {
    let (_, experiment) = load_experiment(config_path)?;
    for (index, run) in experiment.plan(config_path.parent().unwrap_or(Path::new(".")))?.iter().enumerate() {
        say!("{index} {}", run.name);
    }
    Ok(())
}

/// Runs every incomplete run of the experiment at `config_path` into `out`, then writes the report;
/// with `only`, just the run of that index of [`plan`] (one pod of an Indexed Job), and no report. With
/// `learner_listen`, an external run's learner listens there and waits for workers started apart (a
/// second container of the pod) instead of starting the config's own.
pub fn experiment(
    config_path: &Path,
    out: &Path,
    parallel: Option<usize>,
    only: Option<usize>,
    learner_listen: Option<std::net::SocketAddr>,
) -> Result<()> {
    let (experiment, runs) = claim(config_path, out)?;
    let chosen = match only {
        Some(index) if index >= runs.len() => bail!("--only {index}: the plan has {} runs", runs.len()),
        Some(index) => index..index + 1,
        None => 0..runs.len(),
    };
    // Each run's summary is read once: which runs are complete decides both the count and the work.
    let done: Vec<bool> = runs.iter().map(|r| completed(&run_dir(out, &r.name)).is_some()).collect();
    let complete = done.iter().filter(|&&d| d).count();
    let mut pending: Vec<&PlannedRun> = chosen.filter(|&i| !done[i]).map(|i| &runs[i]).collect();
    // Seed by seed (every arm of the first seed, then the next): a grid stopped early still has whole
    // paired seeds, the unit every comparison of the report is made on.
    pending.sort_by_key(|r| experiment.seeds.iter().position(|&s| s == r.seed));
    let workers = parallel.unwrap_or(experiment.parallel).clamp(1, pending.len().max(1));
    say!(
        "{} runs in {}: {} complete, {} to run, {workers} at a time",
        runs.len(),
        out.display(),
        complete,
        pending.len()
    );
    let started = Instant::now();
    let bars = MultiProgress::new();
    let grid = bars.add(ProgressBar::new(runs.len() as u64));
    grid.set_style(ProgressStyle::with_template("runs {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}]")?);
    grid.set_position(complete as u64);
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::new());
    let checkpoint_every = Duration::from_secs(experiment.checkpoint_seconds);
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let bar = bars.add(ProgressBar::new(0));
            bar.set_style(
                ProgressStyle::with_template("{prefix:32} {bar:30} {pos}/{len} {msg}").expect("valid template"),
            );
            let (next, failures, pending, grid) = (&next, &failures, &pending, &grid);
            scope.spawn(move || {
                rewardmux_learn::threads::pin_current_thread();
                while let Some(run) = pending.get(next.fetch_add(1, Ordering::Relaxed)) {
                    bar.set_prefix(run.name.clone());
                    match train_run(run, &run_dir(out, &run.name), checkpoint_every, learner_listen, &bar) {
                        Ok(()) => grid.inc(1),
                        Err(e) => {
                            let message = format!("{}: {e:#}", run.name);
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
    record_invocation(out, started.elapsed(), workers, pending.len())?;
    let failures = failures.into_inner().expect("threads joined");
    if only.is_none() {
        let report = crate::report_cmd::report(out)?;
        say!("report: {}", report.display());
    }
    if !failures.is_empty() {
        bail!("{} runs failed (run the same command again to retry them):\n{}", failures.len(), failures.join("\n"));
    }
    Ok(())
}

/// Trains one run to its budget, continuing from its newest checkpoint when it has one.
fn train_run(
    run: &PlannedRun,
    dir: &Path,
    checkpoint_every: Duration,
    learner_listen: Option<std::net::SocketAddr>,
    bar: &ProgressBar,
) -> Result<()> {
    if run.config.env.external.is_some() {
        return crate::experiment_external::train_external_run(run, dir, learner_listen, bar);
    }
    // Two experiment commands on one --out would otherwise train the same run side by side.
    let _lock = rewardmux_learn::run_dir::lock(dir)?;
    let config_text = toml::to_string(&run.config)?;
    let checkpoints = dir.join("checkpoints");
    let mut trainer = Trainer::new(run.config.clone())?;
    let mut progress = Progress::default();
    if has_checkpoint(&checkpoints) {
        let saved = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
        if saved != config_text {
            bail!("{} was started with another config; move it away or use another --out", dir.display());
        }
        if let Some(note) = crate::train_cmd::resume_trainer(&mut trainer, dir)? {
            bar.println(format!("{}: {note}", run.name));
        }
        progress = serde_json::from_slice(&std::fs::read(dir.join("progress.json"))?)?;
        progress.resumes += 1;
    } else {
        // Nothing saved yet: whatever a previous attempt wrote is started over.
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("config.toml"), &config_text)?;
        trainer.write_to(dir, false)?;
    }
    let budget = run.config.train.budget;
    bar.set_length(budget.total());
    // Wall time is added up at every checkpoint, which also starts the next interval.
    let mut since_save = Instant::now();
    while !trainer.done() {
        for record in trainer.step()? {
            bar.set_position(budget.used(record.episode, record.env_steps));
            if let Some(&ma) = moving_average(trainer.returns(), CONVERGENCE_WINDOW).last() {
                bar.set_message(format!("avg50 {ma:.1}"));
            }
        }
        if since_save.elapsed() >= checkpoint_every {
            progress.wall_seconds += since_save.elapsed().as_secs_f64();
            since_save = Instant::now();
            save(&mut trainer, dir, &progress)?;
        }
    }
    progress.wall_seconds += since_save.elapsed().as_secs_f64();
    save(&mut trainer, dir, &progress)?;
    // The trained networks alone: what the report draws the selector from, small enough to commit.
    trainer.agent().save_networks(&dir.join(NETWORKS_FILE))?;
    let RunSummary { episodes, env_steps, updates, .. } = trainer.summary();
    let done = CompletedRun {
        episodes,
        env_steps,
        updates,
        wall_seconds: progress.wall_seconds,
        resumes: progress.resumes,
        provenance: Some(Provenance::here()),
    };
    Ok(write_atomically(&dir.join(SUMMARY_FILE), &serde_json::to_vec_pretty(&done)?)?)
}

fn save(trainer: &mut Trainer, dir: &Path, progress: &Progress) -> Result<()> {
    trainer.flush()?;
    let checkpoints = dir.join("checkpoints");
    trainer.save_checkpoint(&checkpoints)?;
    write_atomically(&dir.join("progress.json"), &serde_json::to_vec(progress)?)?;
    prune_checkpoints(&checkpoints, 1)?;
    Ok(())
}

fn record_invocation(out: &Path, elapsed: Duration, parallel: usize, runs: usize) -> Result<()> {
    use std::io::Write;
    let invocation = Invocation {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        cores: std::thread::available_parallelism().map_or(1, usize::from),
        parallel,
        runs,
        wall_seconds: elapsed.as_secs_f64(),
        provenance: Some(Provenance::here()),
    };
    let mut file = std::fs::OpenOptions::new().create(true).append(true).open(out.join("invocations.jsonl"))?;
    writeln!(file, "{}", serde_json::to_string(&invocation)?)?;
    Ok(())
}
