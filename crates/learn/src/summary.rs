//! `summary.json`, the one record of a finished run that every path writes: `rewardmux train`, a
//! learner that reached its budget, and the experiment runner, which adds its [`ExperimentRecord`].

use std::path::Path;

use rewardmux_actor::config::RunConfig;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::arithmetic::{Arithmetic, cpu_kind};
use crate::learner::Progress;
use crate::metrics::{CONVERGENCE_WINDOW, Convergence, convergence, first_reaching};
use crate::run_dir::{SUMMARY_FILE, write_atomically};

/// What a finished (or interrupted) run measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Episodes finished.
    pub episodes: u64,
    /// Environment steps.
    pub env_steps: u64,
    /// Gradient updates.
    pub updates: u64,
    /// The paper's measure: the 50-episode moving average's first peak.
    #[serde(default)]
    pub convergence: Option<Convergence>,
    /// First episode whose moving average reached the threshold, if any.
    #[serde(default)]
    pub first_at_threshold: Option<usize>,
    /// Transitions not trained on because a φ was not finite.
    #[serde(default)]
    pub skipped_nonfinite: u64,
    /// Set by the experiment runner, whose runs are complete only with it; the experiment summaries
    /// committed before this field's siblings existed hold it alone, beside the three counts.
    #[serde(default, flatten, skip_serializing_if = "Option::is_none")]
    pub experiment: Option<ExperimentRecord>,
}

impl RunSummary {
    /// The measures of a run of `config` that has seen `progress` and done `updates`.
    pub fn of(config: &RunConfig, progress: &Progress, updates: u64, skipped_nonfinite: u64) -> Self {
        let threshold = config
            .train
            .return_threshold
            .or_else(|| rewardmux_envs::spec(&config.env.id).ok().and_then(|s| s.reward_threshold));
        RunSummary {
            episodes: progress.episodes,
            env_steps: progress.env_steps,
            updates,
            convergence: convergence(&progress.returns, CONVERGENCE_WINDOW),
            first_at_threshold: threshold.and_then(|t| first_reaching(&progress.returns, CONVERGENCE_WINDOW, t)),
            skipped_nonfinite,
            experiment: None,
        }
    }

    /// The `summary.json` of the run folder `dir`, if it has one that parses.
    pub fn read(dir: &Path) -> Option<Self> {
        serde_json::from_slice(&std::fs::read(dir.join(SUMMARY_FILE)).ok()?).ok()
    }

    /// Writes it as the run folder `dir`'s `summary.json`.
    pub fn write(&self, dir: &Path) -> Result<(), LearnError> {
        Ok(write_atomically(&dir.join(SUMMARY_FILE), &serde_json::to_vec_pretty(self)?)?)
    }
}

/// What an experiment's run adds to its summary: the wall time over all invocations and what trained it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentRecord {
    /// Seconds of training, summed over resumptions.
    pub wall_seconds: f64,
    /// How often the run was resumed from a checkpoint.
    pub resumes: u32,
    /// What trained it (recorded by the run itself: an invocation killed before its end records
    /// nothing in `invocations.jsonl`); absent in runs from before.
    #[serde(default, flatten, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// The binary, CPU and arithmetic of an invocation: what another machine needs to retrain its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The commit the binary was built from (`-dirty` with uncommitted changes).
    pub commit: String,
    /// The CPU's model and widest vector unit.
    pub cpu: String,
    /// The arithmetic: `portable` repeats on every x86-64 CPU with AVX2 and FMA, `compatible` too (MKL's
    /// products, portable before 96591a5), `native` on this kind only.
    pub arithmetic: Arithmetic,
}

impl Provenance {
    /// This process's, with the `commit` its binary was built from (the binary's build stamps it, so
    /// that a new commit rebuilds only the binary).
    pub fn here(commit: &str) -> Self {
        Self { commit: commit.to_owned(), cpu: cpu_kind(), arithmetic: Arithmetic::in_force() }
    }
}

impl std::fmt::Display for Provenance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let arithmetic = match self.arithmetic {
            Arithmetic::Portable => "portable arithmetic",
            Arithmetic::Compatible => "MKL's compatible arithmetic",
            Arithmetic::Native => "this CPU kind's own arithmetic",
        };
        write!(f, "commit `{}` on {}, {arithmetic}", self.commit, self.cpu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_experiment_summary_committed_before_the_trainers_measures_were_added_parses() {
        let text = r#"{"episodes": 1000, "env_steps": 146984, "updates": 146921, "wall_seconds": 33.7, "resumes": 0}"#;
        let summary: RunSummary = serde_json::from_str(text).unwrap();
        assert_eq!(summary.experiment, Some(ExperimentRecord { wall_seconds: 33.7, resumes: 0, provenance: None }));
        assert_eq!((summary.convergence, summary.skipped_nonfinite), (None, 0));
    }

    #[test]
    fn a_learners_summary_has_no_experiment_record_and_writes_none() {
        let summary = RunSummary {
            episodes: 3,
            env_steps: 30,
            updates: 20,
            convergence: None,
            first_at_threshold: None,
            skipped_nonfinite: 0,
            experiment: None,
        };
        let text = serde_json::to_string(&summary).unwrap();
        assert!(!text.contains("wall_seconds"), "{text}");
        assert_eq!(serde_json::from_str::<RunSummary>(&text).unwrap(), summary);
    }
}
