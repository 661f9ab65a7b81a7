//! What a report is made of: the complete runs of every (cell, strategy, seed) of an experiment folder,
//! with their returns and metrics, read once and shared by the report's sections.

use std::path::Path;

use crate::config::ExperimentConfig;
use rewardmux_learn::evaluation::{EVALUATION_FILE, read_evaluation_means};
use rewardmux_learn::metrics::{RunMetrics, Spread};
use rewardmux_learn::run_dir::EPISODES_FILE;

use rewardmux_learn::run_dir::read_returns;

use crate::Result;
use crate::folder::{CompletedRun, completed, run_dir};

/// One complete run of a (cell, strategy).
pub(super) struct SeedResult {
    pub(super) seed: u64,
    pub(super) returns: Vec<f64>,
    pub(super) metrics: RunMetrics,
    pub(super) run: CompletedRun,
}

/// The complete runs of one (cell, strategy) and how many seeds are missing.
pub(super) struct StrategyResult {
    pub(super) strategy: String,
    pub(super) seeds: Vec<SeedResult>,
    pub(super) missing: usize,
}

/// Results of every (cell, strategy), in the experiment file's order.
pub(super) type Cells = Vec<Vec<StrategyResult>>;

/// The complete runs of every (cell, strategy, seed) under `dir`.
pub(super) fn load_results(dir: &Path, experiment: &ExperimentConfig) -> Result<Cells> {
    let mut cells = Vec::new();
    for (index, cell) in experiment.cells.iter().enumerate() {
        let mut strategies = Vec::new();
        for strategy in &cell.strategies {
            let mut result = StrategyResult { strategy: strategy.clone(), seeds: Vec::new(), missing: 0 };
            for &seed in &experiment.seeds {
                let folder = run_dir(dir, &experiment.run_name(index, strategy, seed));
                let Some(run) = completed(&folder) else {
                    result.missing += 1;
                    continue;
                };
                let returns = read_returns(&folder.join(EPISODES_FILE))?;
                let evaluations = read_evaluation_means(&folder.join(EVALUATION_FILE))?;
                let metrics = RunMetrics::of(&returns, &evaluations, &cell.thresholds);
                result.seeds.push(SeedResult { seed, returns, metrics, run });
            }
            strategies.push(result);
        }
        cells.push(strategies);
    }

    Ok(cells)
}

/// `median [q1, q3]` with `digits` decimals, or a dash without data.
pub(super) fn spread_text(values: &[f64], digits: usize) -> String {
    match Spread::of(values) {
        Some(s) => format!("{:.digits$} [{:.digits$}, {:.digits$}]", s.median, s.q1, s.q3),
        None => "–".into(),
    }
}

/// Writes a complete run folder `name` under `dir` with these returns (for the report's tests).
#[cfg(test)]
pub(super) fn write_hand_made_run(dir: &Path, name: &str, returns: &[f64]) {
    let folder = run_dir(dir, name);
    std::fs::create_dir_all(&folder).unwrap();
    let rows: String = returns.iter().enumerate().map(|(k, r)| format!("{},{},{r}\n", k + 1, k + 1)).collect();
    std::fs::write(folder.join(EPISODES_FILE), format!("episode,env_steps,env_return\n{rows}")).unwrap();
    let episodes = returns.len() as u64;
    let record = rewardmux_learn::ExperimentRecord { wall_seconds: 1.0, resumes: 0, provenance: None };
    let summary = rewardmux_learn::RunSummary {
        episodes,
        env_steps: episodes,
        updates: 36,
        convergence: None,
        first_at_threshold: None,
        skipped_nonfinite: 0,
        experiment: Some(record),
    };
    summary.write(&folder).unwrap();
}
