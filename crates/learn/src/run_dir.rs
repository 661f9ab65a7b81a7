//! The run folder, one layout for every command that trains (`train`, `run`, `learner`, `experiment`):
//!
//! ```text
//! config.toml            the run config as run
//! episodes.csv           one row per finished episode, the columns of EPISODE_COLUMNS + selected_<signal>
//! updates.jsonl          one row of losses every `metrics_interval` updates
//! evaluation.csv         greedy evaluation episodes, when `train.eval_every` asks for them
//! checkpoints/NNNNNNNNNN one folder per checkpoint, with manifest.json; checkpoints/latest names the newest
//! networks.safetensors   the trained online networks (experiments, once complete)
//! summary.json           written last, once a run is complete
//! ```
//!
//! Checkpoints are written atomically (a temporary folder, renamed, then the `latest` pointer replaced
//! through a rename), and each carries a manifest of its files' sizes and CRC-32s, checked before
//! anything is loaded: a truncated or corrupted checkpoint is refused with the file named.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::evaluation::EVALUATION_FILE;
use crate::{LearnError, UpdateMetrics};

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
/// Version of the checkpoint layout; a checkpoint of another version is refused.
pub const CHECKPOINT_FORMAT: u32 = 2;
const MANIFEST_FILE: &str = "manifest.json";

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

/// `episodes.csv` and `updates.jsonl` in a run folder.
#[derive(Debug)]
pub struct RunWriter {
    episodes: BufWriter<File>,
    updates: BufWriter<File>,
}

impl RunWriter {
    /// Creates (or appends to, when resuming) the files in `dir`, with a CSV header naming the signals.
    pub fn open(dir: &Path, signal_names: &[String], append: bool) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let open = |name: &str| {
            std::fs::OpenOptions::new().create(true).append(append).write(true).truncate(!append).open(dir.join(name))
        };
        let mut episodes = BufWriter::new(open(EPISODES_FILE)?);
        if !append {
            let selection: String = signal_names.iter().map(|n| format!(",selected_{n}")).collect();
            writeln!(episodes, "{EPISODE_COLUMNS}{selection}")?;
        }
        Ok(Self { episodes, updates: BufWriter::new(open(UPDATES_FILE)?) })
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
            std::fs::write(&path, kept)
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
        })
    }

    /// Appends one episode row (selection columns left empty for strategies without a selector).
    pub fn episode(&mut self, r: &EpisodeRecord, num_signals: usize) -> std::io::Result<()> {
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
        writeln!(self.episodes)
    }

    /// Appends one update row.
    pub fn update(&mut self, r: &UpdateRecord) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.updates, r)?;
        writeln!(self.updates)
    }

    /// Flushes both files.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.episodes.flush()?;
        self.updates.flush()
    }
}

/// Writes a checkpoint folder atomically: `write` fills a temporary folder, which is renamed to
/// `root/NNNNNNNNNN` (`label`, zero-padded), and then `root/latest` is pointed at it through a temporary
/// file and a rename. A crash at any point leaves the previous checkpoint and pointer intact.
pub fn write_checkpoint(
    root: &Path,
    label: u64,
    write: impl FnOnce(&Path) -> Result<(), LearnError>,
) -> Result<std::path::PathBuf, LearnError> {
    let name = format!("{label:010}");
    let target = root.join(&name);
    let tmp = root.join(format!(".{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    write_manifest(&tmp)?;
    if target.exists() {
        std::fs::remove_dir_all(&target)?;
    }
    std::fs::rename(&tmp, &target)?;
    let pointer = root.join(".latest.tmp");
    std::fs::write(&pointer, &name)?;
    std::fs::rename(&pointer, root.join("latest"))?;
    Ok(target)
}

/// Whether `root` holds a checkpoint (its `latest` pointer exists).
pub fn has_checkpoint(root: &Path) -> bool {
    root.join("latest").exists()
}

/// The folder `root/latest` points at (not verified: see [`open_checkpoint`]).
pub fn latest_checkpoint(root: &Path) -> Result<std::path::PathBuf, LearnError> {
    let name = std::fs::read_to_string(root.join("latest"))
        .map_err(|e| LearnError::Checkpoint(format!("no checkpoint in {}: {e}", root.display())))?;
    Ok(root.join(name.trim()))
}

/// The folder `root/latest` points at, after checking every file against its manifest.
pub fn open_checkpoint(root: &Path) -> Result<PathBuf, LearnError> {
    let folder = latest_checkpoint(root)?;
    verify_checkpoint(&folder)?;
    Ok(folder)
}

/// What a checkpoint folder holds: its layout version and each file's size and CRC-32.
#[derive(Debug, Serialize, Deserialize)]
struct Manifest {
    format: u32,
    files: BTreeMap<String, FileDigest>,
}

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct FileDigest {
    bytes: u64,
    crc32: u32,
}

fn digest(path: &Path) -> Result<FileDigest, LearnError> {
    let data = std::fs::read(path)?;
    Ok(FileDigest { bytes: data.len() as u64, crc32: crc32fast::hash(&data) })
}

fn write_manifest(folder: &Path) -> Result<(), LearnError> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(folder)? {
        let path = entry?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        files.insert(name, digest(&path)?);
    }
    let manifest = Manifest { format: CHECKPOINT_FORMAT, files };
    let mut file = File::create(folder.join(MANIFEST_FILE))?;
    file.write_all(&serde_json::to_vec_pretty(&manifest)?)?;
    // The data must be on disk before the rename publishes the folder.
    file.sync_all()?;
    Ok(())
}

/// Checks every file of a checkpoint folder against its manifest.
pub fn verify_checkpoint(folder: &Path) -> Result<(), LearnError> {
    let corrupt = |file: &str, reason: String| LearnError::CorruptCheckpoint { path: folder.join(file), reason };
    let text = std::fs::read(folder.join(MANIFEST_FILE)).map_err(|e| {
        corrupt(MANIFEST_FILE, format!("{e} (a checkpoint of an older rewardmux has none: start a new run)"))
    })?;
    let manifest: Manifest =
        serde_json::from_slice(&text).map_err(|e| corrupt(MANIFEST_FILE, format!("does not parse: {e}")))?;
    if manifest.format != CHECKPOINT_FORMAT {
        let reason = format!("checkpoint format {}, this rewardmux reads {CHECKPOINT_FORMAT}", manifest.format);
        return Err(corrupt(MANIFEST_FILE, reason));
    }
    for (name, expected) in &manifest.files {
        let found = digest(&folder.join(name)).map_err(|e| corrupt(name, e.to_string()))?;
        if found.bytes != expected.bytes {
            return Err(corrupt(name, format!("truncated: {} bytes, expected {}", found.bytes, expected.bytes)));
        }
        if found.crc32 != expected.crc32 {
            let reason = format!("CRC-32 {:08x}, expected {:08x}: the file is corrupted", found.crc32, expected.crc32);
            return Err(corrupt(name, reason));
        }
    }
    Ok(())
}

/// Keeps the newest `keep` checkpoint folders under `root` (at least the one `latest` points at) and
/// removes the others and any leftover temporary folders, so that a long run's disk use stays bounded.
pub fn prune_checkpoints(root: &Path, keep: usize) -> Result<(), LearnError> {
    let latest = latest_checkpoint(root)?;
    let mut folders: Vec<std::path::PathBuf> = std::fs::read_dir(root)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|p| p.is_dir())
        .collect();
    // Names are zero-padded update counts (temporary folders start with '.'), so order is age.
    folders.sort();
    let finished: Vec<&std::path::PathBuf> =
        folders.iter().filter(|p| !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.'))).collect();
    let kept: Vec<&std::path::PathBuf> = finished.iter().rev().take(keep.max(1)).copied().collect();
    for path in &folders {
        if *path != latest && !kept.contains(&path) {
            std::fs::remove_dir_all(path)?;
        }
    }
    Ok(())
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
    fn pruning_keeps_the_newest_checkpoints_and_the_latest() {
        let dir = tempfile::tempdir().unwrap();
        for label in [100, 200, 300, 400] {
            write_checkpoint(dir.path(), label, |tmp| Ok(std::fs::write(tmp.join("x"), "x")?)).unwrap();
        }
        std::fs::create_dir(dir.path().join(".0000000500.tmp")).unwrap();
        prune_checkpoints(dir.path(), 2).unwrap();
        let mut left: Vec<String> =
            std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
        left.sort();
        assert_eq!(left, ["0000000300", "0000000400", "latest"]);
        prune_checkpoints(dir.path(), 0).unwrap();
        assert!(latest_checkpoint(dir.path()).unwrap().join("x").exists(), "the latest always stays");
        assert!(!dir.path().join("0000000300").exists());
    }

    fn two_checkpoints(dir: &Path) {
        for label in [100, 200] {
            write_checkpoint(dir, label, |tmp| Ok(std::fs::write(tmp.join("state.bin"), vec![label as u8; 64])?))
                .unwrap();
        }
    }

    #[test]
    fn a_truncated_or_corrupted_checkpoint_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        two_checkpoints(dir.path());
        let file = dir.path().join("0000000200/state.bin");
        assert_eq!(open_checkpoint(dir.path()).unwrap(), dir.path().join("0000000200"));
        std::fs::write(&file, vec![200u8; 10]).unwrap();
        let err = open_checkpoint(dir.path()).unwrap_err().to_string();
        assert!(err.contains(&file.display().to_string()) && err.contains("truncated: 10 bytes, expected 64"), "{err}");
        let mut flipped = vec![200u8; 64];
        flipped[7] ^= 1;
        std::fs::write(&file, flipped).unwrap();
        let err = open_checkpoint(dir.path()).unwrap_err().to_string();
        assert!(err.contains("state.bin") && err.contains("corrupted"), "{err}");
        std::fs::remove_file(dir.path().join("0000000200").join(MANIFEST_FILE)).unwrap();
        let err = open_checkpoint(dir.path()).unwrap_err().to_string();
        assert!(err.contains("manifest.json") && err.contains("older rewardmux"), "{err}");
    }

    #[test]
    fn a_crash_at_any_point_of_a_write_leaves_the_previous_checkpoint_loadable() {
        // The states a kill -9 can leave, one per step of write_checkpoint after the first checkpoint.
        type Crash = fn(&Path);
        let crash_points: [(&str, Crash); 3] = [
            ("temporary folder half written", |d| {
                std::fs::create_dir(d.join(".0000000300.tmp")).unwrap();
                std::fs::write(d.join(".0000000300.tmp/state.bin"), [1, 2]).unwrap();
            }),
            ("folder renamed, pointer not yet replaced", |d| {
                std::fs::create_dir(d.join("0000000300")).unwrap();
                std::fs::write(d.join("0000000300/state.bin"), [1, 2]).unwrap();
            }),
            ("pointer written, not yet renamed", |d| std::fs::write(d.join(".latest.tmp"), "0000000300").unwrap()),
        ];
        for (what, crash) in crash_points {
            let dir = tempfile::tempdir().unwrap();
            two_checkpoints(dir.path());
            crash(dir.path());
            let folder = open_checkpoint(dir.path()).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!(std::fs::read(folder.join("state.bin")).unwrap(), vec![200u8; 64], "{what}");
            // The next write after the restart goes through and becomes the latest.
            write_checkpoint(dir.path(), 300, |tmp| Ok(std::fs::write(tmp.join("state.bin"), [3u8; 8])?)).unwrap();
            assert_eq!(std::fs::read(open_checkpoint(dir.path()).unwrap().join("state.bin")).unwrap(), [3u8; 8]);
        }
    }
}
