//! An experiment folder as the experiment runner writes it and the report reads it: the experiment
//! file, one run folder per (cell, strategy, seed) in `rewardmux_learn::run_dir`'s layout with a
//! `summary.json` once complete, `progress.json` between checkpoints, and `invocations.jsonl`; and a
//! learner's run folder finished once its budget is spent ([`finish_learner_run`]).

use std::path::{Path, PathBuf};

use crate::config::ExperimentConfig;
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

/// A run's progress file (beside its checkpoints).
pub(crate) const PROGRESS_FILE: &str = "progress.json";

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
    /// Wall-clock seconds of the invocation; absent while it runs, and for good if it was stopped
    /// before it could record its end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
    /// Tells this invocation's line from the others (process id and start time), so that its end
    /// completes the line its start wrote; absent in lines written before starts were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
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

/// Adds one line to `dir/invocations.jsonl`, or, for an invocation whose start wrote its line already
/// (the same `id`), puts the new line in its place: a start is recorded when it happens, so an
/// invocation stopped before its end still names what trained its runs. Several `--only` processes
/// write into one folder (the Kubernetes Indexed Job), so the file is read and written under an
/// exclusive lock, each line in one write: `writeln!` on a `File` writes the record and its newline
/// separately, and two processes' records then shared a line.
pub fn record_invocation(dir: &Path, invocation: &Invocation) -> Result<()> {
    use std::io::{Read, Seek, Write};
    let mut line = serde_json::to_string(invocation)?;
    line.push('\n');
    let path = dir.join("invocations.jsonl");
    let mut file = std::fs::OpenOptions::new().create(true).read(true).append(true).open(&path)?;
    file.lock()?;
    let mut text = String::new();
    file.read_to_string(&mut text)?;
    let same = |l: &&str| {
        invocation.id.is_some() && serde_json::from_str::<Invocation>(l).is_ok_and(|i| i.id == invocation.id)
    };
    let Some(started) = text.lines().find(same) else {
        file.write_all(line.as_bytes())?;
        return Ok(());
    };
    let replaced = text.replacen(&format!("{started}\n"), &line, 1);
    // Rewritten in place, still under the lock; appends go to the end whatever the position.
    let mut file = std::fs::OpenOptions::new().write(true).open(&path)?;
    file.rewind()?;
    file.write_all(replaced.as_bytes())?;
    file.set_len(replaced.len() as u64)?;
    Ok(())
}

/// `summary.json` and `learning-curve.png` of the learner's run in `run_dir` once it reached its budget;
/// the figure's path, or `None` for a run that stopped before (an interrupted run is not complete, and
/// experiments skip only complete ones).
pub fn finish_learner_run(config: &rewardmux_actor::RunConfig, run_dir: &Path) -> Result<Option<PathBuf>> {
    let (progress, updates) = rewardmux_learner::final_progress(run_dir)?;
    if !config.train.budget.spent(progress.episodes, progress.env_steps) {
        return Ok(None);
    }
    // Transitions a worker dropped as non-finite never reach the learner: each worker counts its own.
    RunSummary::of(config, &progress, updates, 0).write(run_dir)?;
    let returns = rewardmux_learn::run_dir::read_returns(&run_dir.join(rewardmux_learn::run_dir::EPISODES_FILE))?;
    Ok(Some(crate::plot::run_folder_curve(run_dir, config, &returns)?))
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
                            wall_seconds: Some(0.5),
                            id: None,
                            provenance: None,
                        };
                        record_invocation(dir, &invocation).unwrap();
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

    #[test]
    fn an_invocations_end_completes_the_line_its_start_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let line = |id: &str, wall_seconds: Option<f64>| Invocation {
            command: format!("rewardmux experiment {id}"),
            cores: 2,
            parallel: 2,
            runs: 3,
            wall_seconds,
            id: Some(id.into()),
            provenance: None,
        };
        record_invocation(dir.path(), &line("a", None)).unwrap();
        record_invocation(dir.path(), &line("b", None)).unwrap();
        record_invocation(dir.path(), &line("a", Some(12.5))).unwrap();
        let read = read_invocations(dir.path()).unwrap();
        let summary: Vec<(Option<String>, Option<f64>)> = read.into_iter().map(|i| (i.id, i.wall_seconds)).collect();
        let expected = vec![(Some("a".into()), Some(12.5)), (Some("b".into()), None)];
        assert_eq!(summary, expected, "a's end replaced its start in place; b, never ended, keeps its start");
    }
}
