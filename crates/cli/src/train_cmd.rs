//! `rewardmux train`: one run in this process, with a progress bar and a run folder.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Result;
use indicatif::ProgressBar;
use rewardmux_actor::RunConfig;
use rewardmux_experiment::progress;
use rewardmux_learn::Trainer;
use rewardmux_learn::run_dir::{CHECKPOINTS_DIR, CONFIG_FILE, prune_checkpoints, write_atomically};
use signal_hook::consts::{SIGINT, SIGTERM};

/// Seconds between two checkpoints of `rewardmux train`: what a killed run loses at most.
const CHECKPOINT_SECONDS: u64 = 60;

/// Checkpoints `rewardmux train` keeps, newest first.
const KEEP_CHECKPOINTS: usize = 3;

/// Trains `config` to its budget under `out` (a fresh folder, or with `resume` the run there, from its
/// newest checkpoint), checkpointing every minute and on Ctrl-C or SIGTERM, after which it stops and
/// says how to continue.
pub fn train(config: RunConfig, out: &Path, resume: bool, quiet: bool, json: bool) -> Result<()> {
    if !resume {
        rewardmux_learn::run_dir::ensure_new(out)?;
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
    let bar = if quiet || json { ProgressBar::hidden() } else { progress::bar(budget.total()) };
    let (start, before) = (std::time::Instant::now(), trainer.summary());
    let mut since_save = std::time::Instant::now();
    while !trainer.done() && !stop.load(Ordering::Relaxed) {
        for record in trainer.step()? {
            bar.set_position(budget.used(record.episode, record.env_steps));
            bar.set_message(progress::Line::of_trainer(&trainer, &record, &before, start).to_string());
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
        updates_before: before.updates,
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
