//! `rewardmux train`: one run in this process, with a progress bar and a run folder.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use indicatif::ProgressBar;
use rewardmux_actor::RunConfig;
use rewardmux_experiment::progress;
use rewardmux_learn::{Checkpointing, FolderRun};
use signal_hook::consts::{SIGINT, SIGTERM};

/// How `rewardmux train` checkpoints: every minute (what a killed run loses at most), the newest 3 kept.
const CHECKPOINTING: Checkpointing = Checkpointing { every: std::time::Duration::from_secs(60), keep: 3 };

/// Trains `config` to its budget under `out` (a fresh folder, or with `resume` the run there, from its
/// newest checkpoint), checkpointing every minute and on Ctrl-C or SIGTERM, after which it stops and
/// says how to continue.
pub fn train(config: RunConfig, out: &Path, resume: bool, quiet: bool, json: bool) -> Result<()> {
    if !resume {
        rewardmux_learn::run_dir::ensure_new(out)?;
    }
    let budget = config.train.budget;
    let (mut run, note) = FolderRun::open(config.clone(), out, resume, CHECKPOINTING)?;
    if resume {
        // With --json, stdout holds the one object at the end.
        let say = |text: String| if json { eprintln!("{text}") } else { say!("{text}") };
        if let Some(text) = note {
            say(text);
        }
        say(format!("resuming {} at episode {}", out.display(), run.trainer.summary().episodes));
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    let bar = if quiet || json { ProgressBar::hidden() } else { progress::bar(budget.total()) };
    let (start, before) = (std::time::Instant::now(), run.trainer.summary());
    let stopped = run.train(
        &stop,
        |trainer, record| {
            bar.set_position(budget.used(record.episode, record.env_steps));
            bar.set_message(progress::Line::of_trainer(trainer, record, &before, start).to_string());
        },
        |_| Ok(()),
    )?;
    bar.finish_and_clear();
    let summary = run.trainer.summary();
    if !stopped.done {
        anyhow::bail!(
            "stopped at episode {} ({}); continue with: rewardmux train --resume {}",
            summary.episodes,
            stopped.checkpoint.display(),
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
