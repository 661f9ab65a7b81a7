//! An experiment folder as the experiment runner writes it and the report reads it: the experiment
//! file, one run folder per (cell, strategy, seed) in `rewardmux_learn::run_dir`'s layout with a
//! `summary.json` once complete, `progress.json` between checkpoints, and `invocations.jsonl`.

use std::path::{Path, PathBuf};

use rewardmux_learn::experiment::ExperimentConfig;
use rewardmux_learn::{ExperimentRecord, Provenance, RunSummary};
use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Result};

/// A complete run: its `summary.json`, which has the [`ExperimentRecord`] that the runner writes last.
#[derive(Debug)]
pub struct CompletedRun {
    /// The counts and measures.
    pub summary: RunSummary,
    /// The wall time, resumes and provenance.
    pub record: ExperimentRecord,
}

/// `progress.json`, written with every checkpoint: what [`ExperimentRecord`] adds up across resumptions.
#[derive(Debug, Default, Serialize, Deserialize)]
pub(crate) struct Progress {
    pub(crate) wall_seconds: f64,
    pub(crate) resumes: u32,
}

impl Progress {
    /// The run's record once complete, trained by `provenance`.
    pub(crate) fn record(&self, provenance: &Provenance) -> ExperimentRecord {
        ExperimentRecord {
            wall_seconds: self.wall_seconds,
            resumes: self.resumes,
            provenance: Some(provenance.clone()),
        }
    }
}

/// Reads and checks an experiment file.
pub fn load_experiment(path: &Path) -> Result<(String, ExperimentConfig)> {
    let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read { path: path.into(), source })?;
    let config =
        ExperimentConfig::from_toml(&text).map_err(|source| ExperimentError::Config { path: path.into(), source })?;
    Ok((text, config))
}

/// Where run `name` of the experiment in `dir` lives.
pub fn run_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("runs").join(name)
}

/// Whether a run finished (its `summary.json` exists, parses and has the runner's record).
pub fn completed(dir: &Path) -> Option<CompletedRun> {
    let mut summary = RunSummary::read(dir)?;
    let record = summary.experiment.take()?;
    Some(CompletedRun { summary, record })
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

/// One sentence naming what trained an experiment's runs (its invocations' records and its complete
/// runs' own), each distinct provenance once.
pub fn trained_by<'a>(invocations: &'a [Invocation], runs: impl Iterator<Item = &'a CompletedRun>) -> String {
    let mut distinct: Vec<String> = Vec::new();
    let recorded = invocations
        .iter()
        .filter_map(|i| i.provenance.as_ref())
        .chain(runs.filter_map(|r| r.record.provenance.as_ref()));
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
    text.lines().map(|l| serde_json::from_str(l).map_err(ExperimentError::Invocations)).collect()
}

/// Adds one line to `dir/invocations.jsonl`. Several `--only` processes finish into one folder (the
/// Kubernetes Indexed Job), so the line goes out in one write under an exclusive lock: `writeln!` on a
/// `File` writes the record and its newline separately, and two processes' records then shared a line.
pub fn append_invocation(dir: &Path, invocation: &Invocation) -> Result<()> {
    use std::io::Write;
    let mut line = serde_json::to_string(invocation)?;
    line.push('\n');
    let mut file = std::fs::OpenOptions::new().create(true).append(true).open(dir.join("invocations.jsonl"))?;
    file.lock()?;
    file.write_all(line.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invocations_appended_at_once_from_many_writers_stay_one_per_line() {
        let dir = tempfile::tempdir().unwrap();
        let (writers, each) = (8, 200);
        std::thread::scope(|scope| {
            for writer in 0..writers {
                let dir = dir.path();
                scope.spawn(move || {
                    for run in 0..each {
                        let invocation = Invocation {
                            command: format!("rewardmux experiment --only {writer}"),
                            cores: 2,
                            parallel: 1,
                            runs: run,
                            wall_seconds: 0.5,
                            provenance: None,
                        };
                        append_invocation(dir, &invocation).unwrap();
                    }
                });
            }
        });
        let read = read_invocations(dir.path()).unwrap();
        assert_eq!(read.len(), writers * each);
        for writer in 0..writers {
            let command = format!("rewardmux experiment --only {writer}");
            let runs: Vec<usize> = read.iter().filter(|i| i.command == command).map(|i| i.runs).collect();
            assert_eq!(runs, (0..each).collect::<Vec<_>>(), "writer {writer}'s lines, in its order");
        }
    }
}
