//! An experiment folder as the experiment runner writes it and the report reads it: the experiment
//! file, one run folder per (cell, strategy, seed) in `rewardmux_learn::run_dir`'s layout with a
//! `summary.json` once complete, and `invocations.jsonl`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rewardmux_learn::arithmetic::{Arithmetic, cpu_kind};
use rewardmux_learn::experiment::ExperimentConfig;
use rewardmux_learn::run_dir::SUMMARY_FILE;
use serde::{Deserialize, Serialize};

/// `summary.json` of a complete run: the trainer's summary and the wall time over all invocations.
#[derive(Debug, Serialize, Deserialize)]
pub struct CompletedRun {
    /// Episodes finished.
    pub episodes: u64,
    /// Environment steps.
    pub env_steps: u64,
    /// Gradient updates.
    pub updates: u64,
    /// Seconds of training, summed over resumptions.
    pub wall_seconds: f64,
    /// How often the run was resumed from a checkpoint.
    pub resumes: u32,
    /// What trained it (recorded by the run itself: an invocation killed before its end records
    /// nothing in `invocations.jsonl`); absent in runs from before.
    #[serde(default, flatten, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
}

/// Reads and checks an experiment file.
pub fn load_experiment(path: &Path) -> Result<(String, ExperimentConfig)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let config = ExperimentConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
    Ok((text, config))
}

/// Where run `name` of the experiment in `dir` lives.
pub fn run_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("runs").join(name)
}

/// Whether a run finished (its `summary.json` exists and parses).
pub fn completed(dir: &Path) -> Option<CompletedRun> {
    serde_json::from_slice(&std::fs::read(dir.join(SUMMARY_FILE)).ok()?).ok()
}

/// One line of `invocations.jsonl`.
#[derive(Debug, Serialize, Deserialize)]
pub struct Invocation {
    /// The command line.
    pub command: String,
    /// Cores this machine reports.
    pub cores: usize,
    /// Runs trained at the same time.
    pub parallel: usize,
    /// Runs this invocation started or continued.
    pub runs: usize,
    /// Wall-clock seconds of the invocation.
    pub wall_seconds: f64,
    /// What trained the runs; absent in invocations recorded before it was.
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
    /// libtorch's arithmetic: `portable` repeats on every x86-64 CPU with AVX2, `native` on this kind only.
    pub arithmetic: Arithmetic,
}

impl Provenance {
    /// This process's.
    pub fn here() -> Self {
        Self { commit: env!("REWARDMUX_COMMIT").to_owned(), cpu: cpu_kind(), arithmetic: Arithmetic::in_force() }
    }
}

impl std::fmt::Display for Provenance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let arithmetic = match self.arithmetic {
            Arithmetic::Portable => "portable arithmetic",
            Arithmetic::Native => "this CPU kind's own arithmetic",
        };
        write!(f, "commit `{}` on {}, {arithmetic}", self.commit, self.cpu)
    }
}

/// One sentence naming what trained an experiment's runs (its invocations' records and its complete
/// runs' own), each distinct provenance once.
pub fn trained_by<'a>(invocations: &'a [Invocation], runs: impl Iterator<Item = &'a CompletedRun>) -> String {
    let mut distinct: Vec<String> = Vec::new();
    let recorded =
        invocations.iter().filter_map(|i| i.provenance.as_ref()).chain(runs.filter_map(|r| r.provenance.as_ref()));
    for text in recorded.map(Provenance::to_string) {
        if !distinct.contains(&text) {
            distinct.push(text);
        }
    }
    if distinct.is_empty() {
        "**Trained by:** not recorded in these runs, which predate the record (docs/results/README.md names what \
         trained them)."
            .into()
    } else {
        format!("**Trained by:** {}.", distinct.join("; "))
    }
}

/// `runs/<file stem>`: the same experiment file resumes into the same folder by default.
pub fn default_out(config: &Path) -> PathBuf {
    let stem = config.file_stem().map_or_else(|| "experiment".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from("runs").join(stem)
}

/// Every invocation recorded in `dir`, in order.
pub fn read_invocations(dir: &Path) -> Result<Vec<Invocation>> {
    let Ok(text) = std::fs::read_to_string(dir.join("invocations.jsonl")) else { return Ok(Vec::new()) };
    text.lines().map(|l| serde_json::from_str(l).context("invocations.jsonl")).collect()
}
