//! `rewardmux experiment` and `rewardmux report`: the grid of `rewardmux_experiment`, its lines.

use std::net::SocketAddr;
use std::path::Path;

use anyhow::{Result, bail};
use rewardmux_experiment::{Grid, Settings};

/// `--plan`: one line per run, its index (for `--only`) and name, in the order the grid runs them.
pub fn plan(config_path: &Path) -> Result<()> {
    for (index, name) in rewardmux_experiment::plan(config_path)?.iter().enumerate() {
        say!("{index} {name}");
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
    learner_listen: Option<SocketAddr>,
) -> Result<()> {
    let grid = Grid::claim(config_path, out)?;
    let schedule = grid.schedule(only, parallel)?;
    say!(
        "{} runs in {}: {} complete, {} to run, {} at a time",
        grid.runs().len(),
        out.display(),
        schedule.complete,
        schedule.pending.len(),
        schedule.workers
    );
    let settings = Settings {
        learner_listen,
        exe: std::env::current_exe()?,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        provenance: rewardmux_learn::Provenance::here(env!("REWARDMUX_COMMIT")),
    };
    let failures = grid.train(&schedule, &settings)?;
    if only.is_none() {
        report(out)?;
    }
    if !failures.is_empty() {
        bail!("{} runs failed (run the same command again to retry them):\n{}", failures.len(), failures.join("\n"));
    }
    Ok(())
}

/// Writes the report of the experiment folder `dir` and says where.
pub fn report(dir: &Path) -> Result<()> {
    let path = rewardmux_experiment::report::write(dir)?;
    say!("report: {}", path.display());
    Ok(())
}
