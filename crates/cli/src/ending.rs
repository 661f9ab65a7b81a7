//! What `train` and `run` say when a run ends, in one form for both: the counts, the peak of the
//! 50-episode moving average, the trained policy played greedily and what a return means for the
//! environment, and where the files are; as lines, or as one JSON object with `--json`.

use std::path::{Path, PathBuf};

use anyhow::Result;
use rewardmux_actor::RunConfig;
use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence, convergence};
use serde::Serialize;

/// The run's counts, from whichever process trained it.
pub struct Counts {
    pub episodes: u64,
    pub env_steps: u64,
    /// Updates of the whole run.
    pub updates: u64,
    /// Updates before this invocation (a resume's), so that the rate is this invocation's.
    pub updates_before: u64,
    pub seconds: f64,
}

/// The trained policy without exploration, `train.eval_episodes` episodes on the evaluation copy.
#[derive(Serialize)]
struct Greedy {
    episodes: u64,
    mean_return: f64,
    lowest: f64,
    highest: f64,
}

/// How far past its budget a run went (a distributed run's last batches count whole).
#[derive(Serialize)]
struct PastBudget {
    /// Episodes or steps, as the budget counts.
    used: u64,
    budget: u64,
}

/// Everything the end of a run reports.
#[derive(Serialize)]
struct Ending {
    episodes: u64,
    env_steps: u64,
    updates: u64,
    seconds: f64,
    updates_per_second: f64,
    /// Set when the last batches took the run past its budget (they count whole).
    past_budget: Option<PastBudget>,
    /// The first peak of the 50-episode moving average of the training returns (none before 50).
    moving_average_peak: Option<Convergence>,
    /// `None` for an external environment, which only its worker can step.
    greedy: Option<Greedy>,
    /// What a return means for the environment, in words (built-in environments).
    returns_mean: Option<String>,
    run_folder: PathBuf,
    learning_curve: PathBuf,
}

/// Reports the end of the run in `dir` (the folder's rows and final checkpoint are written).
pub fn report(dir: &Path, config: &RunConfig, counts: &Counts, json: bool) -> Result<()> {
    let returns = rewardmux_learn::run_dir::read_returns(&dir.join(rewardmux_learn::run_dir::EPISODES_FILE))?;
    let learning_curve = rewardmux_experiment::plot::run_folder_curve(dir, config, &returns)?;
    let budget = config.train.budget;
    let used = budget.used(counts.episodes, counts.env_steps);
    let ending = Ending {
        episodes: counts.episodes,
        env_steps: counts.env_steps,
        updates: counts.updates,
        seconds: counts.seconds,
        updates_per_second: counts.updates.saturating_sub(counts.updates_before) as f64 / counts.seconds,
        past_budget: (used > budget.total()).then(|| PastBudget { used, budget: budget.total() }),
        moving_average_peak: convergence(&returns, CONVERGENCE_WINDOW),
        greedy: greedy(dir, config)?,
        returns_mean: crate::eval_cmd::what_returns_mean(config),
        run_folder: dir.to_owned(),
        learning_curve,
    };
    if json {
        say!("{}", serde_json::to_string(&ending)?);
    } else {
        print_lines(&ending);
    }
    Ok(())
}

fn greedy(dir: &Path, config: &RunConfig) -> Result<Option<Greedy>> {
    if config.env.external.is_some() {
        return Ok(None);
    }
    let episodes = config.train.eval_episodes.max(1);
    let (played, _) = crate::eval_cmd::greedy_of_run(dir, config, episodes)?;
    let returns: Vec<f64> = played.iter().map(|(r, _)| *r).collect();
    let mean_return = returns.iter().sum::<f64>() / returns.len() as f64;
    let (lowest, highest) = returns.iter().fold((f64::MAX, f64::MIN), |(l, h), &r| (l.min(r), h.max(r)));
    Ok(Some(Greedy { episodes, mean_return, lowest, highest }))
}

fn print_lines(e: &Ending) {
    let over = e
        .past_budget
        .as_ref()
        .map_or(String::new(), |p| format!(" ({} of a budget of {}: the last batches count whole)", p.used, p.budget));
    say!(
        "{} episodes, {} env steps, {} updates in {:.1} s ({:.0} updates/s){over}",
        e.episodes,
        e.env_steps,
        e.updates,
        e.seconds,
        e.updates_per_second
    );
    match &e.moving_average_peak {
        Some(c) => {
            say!("{CONVERGENCE_WINDOW}-episode moving average peaks at episode {} with {:.2}", c.episode, c.value)
        }
        None => say!("fewer than {CONVERGENCE_WINDOW} episodes: no moving average yet"),
    }
    match &e.greedy {
        Some(g) => say!(
            "greedy policy (no exploration; the returns above include it): mean return {:.2} over {} episodes \
             (lowest {:.2}, highest {:.2})",
            g.mean_return,
            g.episodes,
            g.lowest,
            g.highest
        ),
        None => say!("no greedy evaluation here: its Python worker steps the environment, not rewardmux"),
    }
    if let Some(meaning) = &e.returns_mean {
        say!("{meaning}");
    }
    say!(
        "run folder: {} (episodes.csv, updates.jsonl, summary.json, {}, checkpoints/, TensorBoard events)",
        e.run_folder.display(),
        e.learning_curve.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned())
    );
}
