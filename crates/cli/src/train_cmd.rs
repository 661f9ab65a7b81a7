//! `rewardmux train`: one run in this process, with a progress bar and a run folder.

use std::path::Path;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rewardmux_actor::RunConfig;
use rewardmux_learn::Trainer;
use rewardmux_learn::run_dir::has_checkpoint;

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
    if has_checkpoint(&out.join("checkpoints")) || out.join("episodes.csv").exists() {
        anyhow::bail!(
            "{} already holds a run; choose another folder (or, for a learner, continue it with --resume)",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))
}

/// Trains `config` to its budget, writing metrics and a final checkpoint under `out`.
pub fn train(config: RunConfig, out: &Path, quiet: bool) -> Result<()> {
    ensure_new_run_dir(out)?;
    std::fs::write(out.join("config.toml"), toml::to_string(&config)?)?;
    let budget = config.train.budget;
    let title = format!("{} - {}", config.env.id, config.strategy.kind());
    let mut trainer = Trainer::new(config)?;
    trainer.write_to(out, false)?;
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(budget.total()) };
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} {msg} [{elapsed_precise}<{eta_precise}]")?);
    let start = std::time::Instant::now();
    let mut last_return = 0.0;
    let summary = trainer.run(|record| {
        last_return = record.env_return;
        bar.set_position(budget.used(record.episode, record.env_steps));
        bar.set_message(format!("return {:.1}", record.env_return));
    })?;
    bar.finish_and_clear();
    let checkpoint = trainer.save_checkpoint(&out.join("checkpoints"))?;
    let seconds = start.elapsed().as_secs_f64();
    std::fs::write(out.join("summary.json"), serde_json::to_vec_pretty(&summary)?)?;
    say!(
        "{} episodes, {} env steps, {} updates in {seconds:.1} s ({:.0} updates/s); last return {last_return:.1}",
        summary.episodes,
        summary.env_steps,
        summary.updates,
        summary.updates as f64 / seconds
    );
    match summary.convergence {
        Some(c) => say!("50-episode moving average peaks at episode {} with {:.2}", c.episode, c.value),
        None => say!("fewer than 50 episodes: no moving average yet"),
    }
    let png = crate::plot_cmd::run_folder_curve(out, &title)?;
    say!("run folder: {} (checkpoint {}, {})", out.display(), checkpoint.display(), png.display());
    Ok(())
}
