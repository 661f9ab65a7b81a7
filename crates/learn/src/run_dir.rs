//! The run folder, one layout for every command that trains (`train`, `run`, `learner`, `experiment`):
//!
//! ```text
//! config.toml            the run config as run
//! episodes.csv           one row per finished episode, the columns of EPISODE_COLUMNS + selected_<signal>
//! updates.jsonl          one row of losses every `metrics_interval` updates
//! evaluation.csv         greedy evaluation episodes, when `train.eval_every` asks for them
//! selection.csv          the selector's per-transition arithmetic, when `train.selection_log_every` asks
//! checkpoints/NNNNNNNNNN one folder per checkpoint, with manifest.json; checkpoints/latest names the newest
//! networks.safetensors   the trained online networks (experiments, once complete)
//! summary.json           written last, once a run is complete
//! .lock                  while a process trains into the folder: its pid (the folder is locked)
//! ```
//!
//! `episodes.csv`'s `mean_shaping` and `selected_<signal>` columns describe the learner's updates, not
//! the episode's own steps: the mean F and the share of transitions for which each signal was chosen
//! (strategies that choose one; no columns for the others) over the updates since the previous
//! episodes ended. Episodes that end together (one step of the trainer, one batch of a worker) share
//! the same values; rows before the first update hold 0.
//!
//! Checkpoints are written atomically (a temporary folder, renamed, then the `latest` pointer replaced
//! through a rename), and each carries a manifest of its files' sizes and CRC-32s, checked before
//! anything is loaded: a truncated or corrupted checkpoint is refused with the file named.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::evaluation::EVALUATION_FILE;
use crate::tensorboard::EventWriter;
use crate::update_terms::SelectionExtras;
use crate::{LearnError, UpdateMetrics};

pub mod selection_log;

use selection_log::SelectionLog;

/// The run config of a run folder.
pub const CONFIG_FILE: &str = "config.toml";
/// Episode rows.
pub const EPISODES_FILE: &str = "episodes.csv";
/// Update-metric rows.
pub const UPDATES_FILE: &str = "updates.jsonl";
/// The checkpoints folder.
pub const CHECKPOINTS_DIR: &str = "checkpoints";
/// A complete run's summary, written last.
pub const SUMMARY_FILE: &str = "summary.json";
/// A complete run's trained networks.
pub const NETWORKS_FILE: &str = "networks.safetensors";
/// The fixed columns of `episodes.csv`, before one `selected_<signal>` column per signal.
pub const EPISODE_COLUMNS: &str =
    "episode,env_steps,updates,env_return,length,mean_shaping,exploration,worker,weights_version";
pub use crate::checkpoint::{
    CHECKPOINT_FORMAT, has_checkpoint, latest_checkpoint, load_newest_checkpoint, open_checkpoint, prune_checkpoints,
    verify_checkpoint, write_checkpoint,
};

/// Refuses a run folder that already holds a run (a checkpoint or episode rows): starting afresh there
/// would overwrite its metrics and checkpoints. Makes the folder otherwise.
pub fn ensure_new(dir: &Path) -> Result<(), LearnError> {
    if has_checkpoint(&dir.join(CHECKPOINTS_DIR)) || dir.join(EPISODES_FILE).exists() {
        return Err(LearnError::RunExists(dir.to_owned()));
    }
    Ok(std::fs::create_dir_all(dir)?)
}

/// `runs/<kind>-<unix seconds>`: a folder name that a second run does not collide with.
pub fn fresh(kind: &str) -> std::path::PathBuf {
    let seconds = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    std::path::PathBuf::from(format!("runs/{kind}-{seconds}"))
}

/// The run folder's lock file.
pub const LOCK_FILE: &str = ".lock";

/// An exclusive lock on a run folder, held while a process trains into it: a lock on the folder itself
/// (released when dropped, or by the kernel when the process dies: a killed learner never leaves a
/// stale lock) and [`LOCK_FILE`] naming the holder's pid for the one refused, removed as the lock is
/// released (a killed process leaves it, naming a dead pid, for the next holder to overwrite).
#[derive(Debug)]
pub struct RunLock {
    /// Fields drop after `drop`'s body: the pid file goes while the folder is still locked.
    _folder: File,
    pid_file: PathBuf,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.pid_file);
    }
}

/// Locks the run folder `dir` (created if need be) for this process. Before, two learners on one
/// `--out` wrote the same rows and pruned each other's checkpoints; now the second is refused, naming
/// the process that holds the folder.
pub fn lock(dir: &Path) -> Result<RunLock, LearnError> {
    std::fs::create_dir_all(dir)?;
    let pid_file = dir.join(LOCK_FILE);
    // The folder's own descriptor carries the lock, so the pid file can go when the run ends.
    let folder = File::open(dir)?;
    match folder.try_lock() {
        Ok(()) => {
            std::fs::write(&pid_file, std::process::id().to_string())?;
            Ok(RunLock { _folder: folder, pid_file })
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&pid_file).unwrap_or_default();
            Err(LearnError::RunInUse { dir: dir.to_owned(), holder: holder.trim().to_owned() })
        }
        Err(std::fs::TryLockError::Error(e)) => Err(e.into()),
    }
}

/// Replaces `path` with `bytes` so that a kill at any point leaves the old file or the new one, never
/// a part: a temporary file of this process's own (another process may write the same file), fsynced,
/// renamed over `path`, and the folder fsynced.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    let mut file = File::create(&tmp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    // `write-episodes.csv`: killed with the new file written and synced, before it replaces the old.
    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    if crate::failpoint::failpoint(&format!("write-{name}")) {
        std::process::abort();
    }
    std::fs::rename(&tmp, path)
        .map_err(|e| std::io::Error::new(e.kind(), format!("writing {}: {e}", path.display())))?;
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => File::open(dir)?.sync_all(),
        None => Ok(()),
    }
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// 1-based episode number.
    pub episode: u64,
    /// Environment steps when it ended.
    pub env_steps: u64,
    /// Updates when it ended.
    pub updates: u64,
    /// Return in the environment's own reward (never the shaped one).
    pub env_return: f64,
    /// Steps in the episode.
    pub length: u32,
    /// Mean shaping reward F of the transitions trained on since the previous episode ended.
    pub mean_shaping: f64,
    /// Exploration parameter at its end (ε for DQN, OU σ for DDPG).
    pub exploration: f64,
    /// The worker that ran it (0 in one process).
    pub worker: u32,
    /// Policy version of the episode's last action.
    pub weights_version: u64,
    /// For `select`: fraction of trained transitions since the previous episode where each signal was
    /// chosen (empty otherwise).
    pub selection: Vec<f64>,
}

/// Update metrics at one update count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UpdateRecord {
    /// Updates done.
    pub update: u64,
    /// Environment steps done.
    pub env_steps: u64,
    /// Losses and selector quality.
    #[serde(flatten)]
    pub metrics: UpdateMetrics,
}

/// The `env_return` column of an `episodes.csv` that [`RunWriter`] wrote (the trainer's or the learner's).
pub fn read_returns(csv: &Path) -> Result<Vec<f64>, LearnError> {
    let bad = |what: String| LearnError::RunFile(format!("{}{what}", csv.display()));
    let text =
        std::fs::read_to_string(csv).map_err(|e| LearnError::RunFile(format!("reading {}: {e}", csv.display())))?;
    let mut lines = text.lines();
    let header = lines.next().ok_or_else(|| bad(" is empty".into()))?;
    let column =
        header.split(',').position(|h| h == "env_return").ok_or_else(|| bad(" has no env_return column".into()))?;
    lines
        .enumerate()
        .map(|(i, line)| {
            line.split(',')
                .nth(column)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| bad(format!(" line {}: no return", i + 2)))
        })
        .collect()
}

/// `episodes.csv` and `updates.jsonl` in a run folder, and the same rows as TensorBoard scalars (a new
/// event file per open: a resumed run's steps that go back over a truncated stretch are the newer ones,
/// as TensorBoard's reader purges a tag's out-of-order steps).
#[derive(Debug)]
pub struct RunWriter {
    episodes: BufWriter<File>,
    updates: BufWriter<File>,
    events: EventWriter,
    selection_log: SelectionLog,
    selection_tags: Vec<String>,
    /// The update count and time of the last update row, for updates per second.
    last_update: Option<(u64, std::time::Instant)>,
}

impl RunWriter {
    /// Creates (or appends to, when resuming) the files in `dir`, with a CSV header naming the signals.
    pub fn open(dir: &Path, signal_names: &[String], append: bool) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let open = |name: &str| {
            std::fs::OpenOptions::new().create(true).append(append).write(true).truncate(!append).open(dir.join(name))
        };
        if !append {
            crate::tensorboard::remove_event_files(dir)?;
        }
        let mut episodes = BufWriter::new(open(EPISODES_FILE)?);
        if !append {
            let selection: String = signal_names.iter().map(|n| format!(",selected_{n}")).collect();
            writeln!(episodes, "{EPISODE_COLUMNS}{selection}")?;
        }
        Ok(Self {
            episodes,
            updates: BufWriter::new(open(UPDATES_FILE)?),
            events: EventWriter::create(dir)?,
            selection_log: SelectionLog::open(dir, signal_names, append)?,
            selection_tags: signal_names.iter().map(|n| format!("selection/{n}")).collect(),
            last_update: None,
        })
    }

    /// Cuts the files in `dir` back to what a checkpoint holds: the header and `episodes` rows of
    /// `episodes.csv`, the `updates.jsonl` rows up to update `updates`, and the evaluations run after at
    /// most `episodes` episodes. Rows written after the
    /// checkpoint would otherwise be repeated when a resumed run writes them again.
    pub fn truncate(dir: &Path, episodes: u64, updates: u64) -> std::io::Result<()> {
        let keep = |name: &str, keep_line: &dyn Fn(usize, &str) -> bool| -> std::io::Result<()> {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path)?;
            let kept: String =
                text.lines().enumerate().filter(|(i, l)| keep_line(*i, l)).map(|(_, l)| format!("{l}\n")).collect();
            // In place, a kill between the truncation and the write would empty the file.
            write_atomically(&path, kept.as_bytes())
        };
        keep(EPISODES_FILE, &|i, _| i as u64 <= episodes)?;
        if dir.join(EVALUATION_FILE).exists() {
            keep(EVALUATION_FILE, &|i, line| {
                i == 0 || line.split(',').next().and_then(|a| a.parse::<u64>().ok()).is_some_and(|a| a <= episodes)
            })?;
        }
        keep(UPDATES_FILE, &|_, line| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v["update"].as_u64())
                .is_some_and(|u| u <= updates)
        })?;
        selection_log::truncate(dir, updates)
    }

    /// Appends one episode row (selection columns left empty for strategies without a selector).
    pub fn episode(&mut self, r: &EpisodeRecord, num_signals: usize) -> std::io::Result<()> {
        if crate::failpoint::failpoint("run-rows") {
            return Err(std::io::Error::other(
                "failpoint run-rows (a write of episodes.csv failing, as on a full disk)",
            ));
        }
        write!(
            self.episodes,
            "{},{},{},{},{},{},{},{},{}",
            r.episode,
            r.env_steps,
            r.updates,
            r.env_return,
            r.length,
            r.mean_shaping,
            r.exploration,
            r.worker,
            r.weights_version
        )?;
        for i in 0..num_signals {
            match r.selection.get(i) {
                Some(f) => write!(self.episodes, ",{f}")?,
                None => write!(self.episodes, ",")?,
            }
        }
        writeln!(self.episodes)?;
        let mut scalars = vec![
            ("episode/return", r.env_return),
            ("episode/length", f64::from(r.length)),
            ("episode/mean_shaping", r.mean_shaping),
            ("episode/exploration", r.exploration),
        ];
        scalars.extend(self.selection_tags.iter().map(String::as_str).zip(r.selection.iter().copied()));
        self.events.scalars(r.env_steps, &scalars)
    }

    /// Appends one update row. In TensorBoard a loss the run has no network for (the actor's under DQN,
    /// the selector's without `select`) is left out rather than drawn as a line at 0.
    pub fn update(&mut self, r: &UpdateRecord) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.updates, r)?;
        writeln!(self.updates)?;
        let m = &r.metrics;
        let mut scalars = vec![("train/td_loss", m.td_loss)];
        if m.actor_loss != 0.0 {
            scalars.push(("train/actor_loss", m.actor_loss));
        }
        if m.selector_loss != 0.0 {
            scalars
                .extend([("train/selector_loss", m.selector_loss), ("train/selector_accuracy", m.selector_accuracy)]);
        }
        let now = std::time::Instant::now();
        if let Some((update, at)) = self.last_update.filter(|(u, _)| r.update > *u) {
            let seconds = now.duration_since(at).as_secs_f64();
            if seconds > 0.0 {
                scalars.push(("time/updates_per_second", (r.update - update) as f64 / seconds));
            }
        }
        self.last_update = Some((r.update, now));
        self.events.scalars(r.env_steps, &scalars)
    }

    /// Appends the per-transition rows of a logged update (see [`selection_log`]).
    pub fn selection(&mut self, update: u64, extras: &SelectionExtras<'_>) -> std::io::Result<()> {
        self.selection_log.write(update, extras)
    }

    /// Flushes the files to the disk (a checkpoint calls this first, so the rows hold at least what it
    /// does even after a power cut).
    pub fn flush(&mut self) -> std::io::Result<()> {
        for file in [&mut self.episodes, &mut self.updates] {
            file.flush()?;
            file.get_ref().sync_data()?;
        }
        self.selection_log.flush()?;
        self.events.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncate_keeps_what_the_checkpoint_holds() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = RunWriter::open(dir.path(), &["a".into()], false).unwrap();
        for k in 1..=5u64 {
            let record = EpisodeRecord {
                episode: k,
                env_steps: 10 * k,
                updates: 10 * k,
                env_return: k as f64,
                length: 10,
                mean_shaping: 0.0,
                exploration: 0.5,
                worker: 0,
                weights_version: k,
                selection: vec![1.0],
            };
            writer.episode(&record, 1).unwrap();
            let metrics = UpdateMetrics::default();
            writer.update(&UpdateRecord { update: 10 * k, env_steps: 10 * k, metrics }).unwrap();
        }
        writer.flush().unwrap();
        RunWriter::truncate(dir.path(), 3, 30).unwrap();
        let episodes = std::fs::read_to_string(dir.path().join(EPISODES_FILE)).unwrap();
        assert_eq!(episodes.lines().count(), 4);
        assert!(episodes.lines().last().unwrap().starts_with("3,30,"));
        let updates = std::fs::read_to_string(dir.path().join(UPDATES_FILE)).unwrap();
        assert_eq!(updates.lines().count(), 3);
    }

    #[test]
    fn a_locked_folder_refuses_a_second_holder_by_pid_and_its_pid_file_goes_with_the_lock() {
        let dir = tempfile::tempdir().unwrap();
        let held = lock(dir.path()).unwrap();
        let pid_file = dir.path().join(LOCK_FILE);
        assert_eq!(std::fs::read_to_string(&pid_file).unwrap(), std::process::id().to_string());
        // Another open descriptor of the folder, as another process's: refused, naming the holder.
        match lock(dir.path()) {
            Err(LearnError::RunInUse { holder, .. }) => assert_eq!(holder, std::process::id().to_string()),
            other => panic!("a second lock: {other:?}"),
        }
        drop(held);
        assert!(!pid_file.exists(), "the pid file outlived the lock");
        // A pid file a killed holder left (a dead pid) does not hold the folder.
        std::fs::write(&pid_file, "999999999").unwrap();
        let again = lock(dir.path()).unwrap();
        assert_eq!(std::fs::read_to_string(&pid_file).unwrap(), std::process::id().to_string());
        drop(again);
    }
}
