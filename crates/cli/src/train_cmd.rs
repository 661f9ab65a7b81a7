//! `rewardmux train`: one run in this process, with a progress bar and a run folder.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rewardmux_actor::RunConfig;
use rewardmux_learn::Trainer;
use rewardmux_learn::run_dir::{CHECKPOINTS_DIR, CONFIG_FILE, has_checkpoint, prune_checkpoints, write_atomically};
use signal_hook::consts::{SIGINT, SIGTERM};

use crate::config_cmd::Overrides;

/// Reads and validates a run config file, its strategy written out in full.
pub fn load_config(path: &Path) -> Result<RunConfig> {
    crate::config_cmd::load(Some(path), &Default::default())
}

/// `runs/<kind>-<unix seconds>`: a folder name that a second run does not collide with.
pub fn fresh_run_dir(kind: &str) -> std::path::PathBuf {
    let seconds = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    std::path::PathBuf::from(format!("runs/{kind}-{seconds}"))
}

/// Refuses a run folder that already holds a run: starting afresh there would overwrite its metrics
/// and checkpoints.
pub fn ensure_new_run_dir(out: &Path) -> Result<()> {
    if has_checkpoint(&out.join(CHECKPOINTS_DIR)) || out.join("episodes.csv").exists() {
        anyhow::bail!(
            "{} already holds a run; continue it with --resume {} or choose another folder",
            out.display(),
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))
}

/// The config to resume the run in `dir` with: `given` (the command's --config), else the run's own
/// `config.toml`, with the command's --set and --seed over it; only the budget may differ from the
/// run's, as for `learner --resume`.
pub fn resumed_config(dir: &Path, given: Option<&Path>, overrides: &Overrides) -> Result<RunConfig> {
    let own = dir.join(CONFIG_FILE);
    if !own.exists() {
        anyhow::bail!("{} holds no run to resume (no {CONFIG_FILE})", dir.display());
    }
    let config = crate::config_cmd::load(Some(given.unwrap_or(&own)), overrides)?;
    let changed = crate::config_cmd::load(Some(&own), &Overrides::default())?.changed_on_resume(&config);
    if !changed.is_empty() {
        return Err(rewardmux_learner::LearnerError::ConfigChanged { dir: dir.to_owned(), fields: changed }.into());
    }
    Ok(config)
}

/// Seconds between two checkpoints of `rewardmux train`: what a killed run loses at most.
const CHECKPOINT_SECONDS: u64 = 60;

/// Checkpoints `rewardmux train` keeps, newest first.
const KEEP_CHECKPOINTS: usize = 3;

/// Trains `config` to its budget under `out` (a fresh folder, or with `resume` the run there, from its
/// newest checkpoint), checkpointing every minute and on Ctrl-C or SIGTERM, after which it stops and
/// says how to continue.
pub fn train(config: RunConfig, out: &Path, resume: bool, quiet: bool, json: bool) -> Result<()> {
    if !resume {
        ensure_new_run_dir(out)?;
    }
    let _lock = rewardmux_learn::run_dir::lock(out)?;
    write_atomically(&out.join(CONFIG_FILE), toml::to_string(&config)?.as_bytes())?;
    let budget = config.train.budget;
    let mut trainer = Trainer::new(config.clone())?;
    if resume {
        // With --json, stdout holds the one object at the end.
        let note = |text: String| if json { eprintln!("{text}") } else { say!("{text}") };
        if let Some(text) = trainer.resume_from(out)? {
            note(text);
        }
        note(format!("resuming {} at episode {}", out.display(), trainer.summary().episodes));
    } else {
        trainer.write_to(out, false)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    let bar = if quiet || json { ProgressBar::hidden() } else { ProgressBar::new(budget.total()) };
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}]")?);
    let (start, updates_before) = (std::time::Instant::now(), trainer.summary().updates);
    let mut since_save = std::time::Instant::now();
    while !trainer.done() && !stop.load(Ordering::Relaxed) {
        for record in trainer.step()? {
            bar.set_position(budget.used(record.episode, record.env_steps));
            bar.set_message(format!("return {:.1}", record.env_return));
        }
        if since_save.elapsed().as_secs() >= CHECKPOINT_SECONDS {
            save(&mut trainer, out)?;
            since_save = std::time::Instant::now();
        }
    }
    bar.finish_and_clear();
    let checkpoint = save(&mut trainer, out)?;
    let summary = trainer.summary();
    if !trainer.done() {
        anyhow::bail!(
            "stopped at episode {} ({}); continue with: rewardmux train --resume {}",
            summary.episodes,
            checkpoint.display(),
            out.display()
        );
    }
    let seconds = start.elapsed().as_secs_f64();
    summary.write(out)?;
    let counts = crate::ending::Counts {
        episodes: summary.episodes,
        env_steps: summary.env_steps,
        updates: summary.updates,
        updates_before,
        seconds,
    };
    crate::ending::report(out, &config, &counts, json)
}

/// Writes the rows so far and a checkpoint, keeping the newest few.
fn save(trainer: &mut Trainer, out: &Path) -> Result<std::path::PathBuf> {
    trainer.flush()?;
    let checkpoints = out.join(CHECKPOINTS_DIR);
    let checkpoint = trainer.save_checkpoint(&checkpoints)?;
    prune_checkpoints(&checkpoints, KEEP_CHECKPOINTS)?;
    Ok(checkpoint)
}
