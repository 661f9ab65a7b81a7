//! Checkpoint folders: written atomically and durably, each with a manifest of its files' sizes and
//! CRC-32s checked before anything is loaded, and resumed from the newest one that verifies.
//!
//! ```text
//! checkpoints/NNNNNNNNNN     one folder per checkpoint (update count; NNNNNNNNNN-001 for a repeat)
//! checkpoints/latest         the name of the newest complete one
//! ```

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::failpoint::failpoint;

/// Version of the checkpoint layout; a checkpoint of another version is refused.
pub const CHECKPOINT_FORMAT: u32 = 2;
const MANIFEST_FILE: &str = "manifest.json";

/// Writes a checkpoint folder atomically and durably: `write` fills a temporary folder, every file in it
/// is fsynced with its manifest, the folder is renamed to `root/NNNNNNNNNN` (`label`, zero-padded; with
/// a `-k` suffix when that name is taken, so the folder `latest` names is never deleted or replaced),
/// `root` is fsynced, and `root/latest` is replaced through a fsynced temporary file, a rename and a
/// last fsync of `root`. Power lost at any point leaves `latest` naming a complete checkpoint.
pub fn write_checkpoint(
    root: &Path,
    label: u64,
    write: impl FnOnce(&Path) -> Result<(), LearnError>,
) -> Result<std::path::PathBuf, LearnError> {
    let name = free_name(root, label);
    let target = root.join(&name);
    let tmp = root.join(format!(".{name}.tmp"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    std::fs::create_dir_all(&tmp)?;
    write(&tmp)?;
    abort_at("checkpoint-written");
    write_manifest(&tmp)?;
    sync_dir(&tmp)?;
    std::fs::rename(&tmp, &target)?;
    sync_dir(root)?;
    abort_at("checkpoint-renamed");
    let pointer = root.join(".latest.tmp");
    let mut file = File::create(&pointer)?;
    file.write_all(name.as_bytes())?;
    file.sync_all()?;
    abort_at("checkpoint-pointer-written");
    std::fs::rename(&pointer, root.join("latest"))?;
    sync_dir(root)?;
    Ok(target)
}

/// `NNNNNNNNNN` for `label`, or the first `NNNNNNNNNN-k` not taken (a final checkpoint right after a
/// periodic one at the same update count). The names sort in the order they were written.
fn free_name(root: &Path, label: u64) -> String {
    let base = format!("{label:010}");
    std::iter::once(base.clone())
        .chain((1..).map(|k| format!("{base}-{k:03}")))
        .find(|n| !root.join(n).exists())
        .expect("some suffix is free")
}

/// Aborts the process at the failpoint `name`, as a power cut would there.
fn abort_at(name: &str) {
    if failpoint(name) {
        eprintln!("failpoint {name}: aborting");
        std::process::abort();
    }
}

/// Makes a folder's entries (created, renamed) durable.
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

/// Whether `root` holds a checkpoint: its `latest` pointer, or a checkpoint folder without one (a kill
/// between the folder's rename and the pointer's write leaves a complete first checkpoint unnamed by
/// `latest`; looking for the pointer alone, `--auto-resume` started that run over and cut its rows).
pub fn has_checkpoint(root: &Path) -> bool {
    root.join("latest").exists() || checkpoint_folders(root).is_ok_and(|folders| !folders.is_empty())
}

/// The folder `root/latest` points at (not verified: see [`open_checkpoint`]).
pub fn latest_checkpoint(root: &Path) -> Result<std::path::PathBuf, LearnError> {
    let name = std::fs::read_to_string(root.join("latest"))
        .map_err(|e| LearnError::Checkpoint(format!("no checkpoint in {}: {e}", root.display())))?;
    Ok(root.join(name.trim()))
}

/// The checkpoint to resume from: the folder `root/latest` points at, after checking every file against
/// its manifest; when that one is missing or fails the check, the newest other folder that passes,
/// with a note that says which and why for the caller to show (the error names every folder tried
/// when none passes).
pub fn open_checkpoint(root: &Path) -> Result<(PathBuf, Option<String>), LearnError> {
    load_newest_checkpoint(root, |_| Ok(())).map(|((), folder, note)| (folder, note))
}

/// As [`open_checkpoint`], but a checkpoint counts only once `load` has read it too: one that verifies
/// and still fails to load (a tensor of another shape, a file its manifest vouches for that does not
/// parse) is passed over as a corrupt one is. Before, only a failed verification fell back, and such a
/// checkpoint made every `--auto-resume` start fail the same way. `load` may leave its target half
/// loaded when it fails: the next candidate's load must overwrite all of it.
pub fn load_newest_checkpoint<T>(
    root: &Path,
    mut load: impl FnMut(&Path) -> Result<T, LearnError>,
) -> Result<(T, PathBuf, Option<String>), LearnError> {
    let latest = latest_checkpoint(root);
    let mut tried = Vec::new();
    let mut candidates = Vec::new();
    match &latest {
        Ok(folder) => candidates.push(folder.clone()),
        Err(e) => tried.push(e.to_string()),
    }
    for folder in checkpoint_folders(root)?.into_iter().rev() {
        if !latest.as_ref().is_ok_and(|l| *l == folder) {
            candidates.push(folder);
        }
    }
    for folder in candidates {
        match verify_checkpoint(&folder).and_then(|()| load(&folder)) {
            Ok(loaded) => {
                let why =
                    tried.first().map(|first| format!("resuming from {} instead of latest: {first}", folder.display()));
                return Ok((loaded, folder, why));
            }
            Err(e @ LearnError::CorruptCheckpoint { .. }) => tried.push(e.to_string()),
            Err(e) => tried.push(format!("{} does not load: {e}", folder.display())),
        }
    }
    Err(LearnError::Checkpoint(format!("no checkpoint in {} verifies and loads: {}", root.display(), tried.join("; "))))
}

/// The finished checkpoint folders under `root`, oldest first (temporary ones start with '.').
fn checkpoint_folders(root: &Path) -> Result<Vec<PathBuf>, LearnError> {
    let mut folders: Vec<PathBuf> = std::fs::read_dir(root)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .filter(|p| p.is_dir() && !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')))
        .collect();
    // Names are zero-padded update counts (with a -k suffix for a repeat), so order is age.
    folders.sort();
    Ok(folders)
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
        // Each data file on disk before the rename publishes the folder.
        File::open(&path)?.sync_all()?;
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
    let finished = checkpoint_folders(root)?;
    let kept: Vec<&PathBuf> = finished.iter().rev().take(keep.max(1)).collect();
    for entry in std::fs::read_dir(root)? {
        let path = entry?.path();
        if path.is_dir() && path != latest && !kept.contains(&&path) {
            std::fs::remove_dir_all(&path)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn a_truncated_or_corrupted_latest_falls_back_to_the_newest_that_verifies_saying_why() {
        let dir = tempfile::tempdir().unwrap();
        two_checkpoints(dir.path());
        let file = dir.path().join("0000000200/state.bin");
        assert_eq!(open_checkpoint(dir.path()).unwrap(), (dir.path().join("0000000200"), None));
        std::fs::write(&file, vec![200u8; 10]).unwrap();
        let (folder, note) = open_checkpoint(dir.path()).unwrap();
        assert_eq!(folder, dir.path().join("0000000100"));
        let note = note.unwrap();
        assert!(
            note.contains(&file.display().to_string()) && note.contains("truncated: 10 bytes, expected 64"),
            "{note}"
        );
        let mut flipped = vec![200u8; 64];
        flipped[7] ^= 1;
        std::fs::write(&file, flipped).unwrap();
        let err = verify_checkpoint(&dir.path().join("0000000200")).unwrap_err().to_string();
        assert!(err.contains("state.bin") && err.contains("corrupted"), "{err}");
        std::fs::remove_file(dir.path().join("0000000200").join(MANIFEST_FILE)).unwrap();
        let err = verify_checkpoint(&dir.path().join("0000000200")).unwrap_err().to_string();
        assert!(err.contains("manifest.json") && err.contains("older rewardmux"), "{err}");
        // None verifies: the error names what was tried.
        std::fs::write(dir.path().join("0000000100/state.bin"), [0u8]).unwrap();
        let err = open_checkpoint(dir.path()).unwrap_err().to_string();
        assert!(err.contains("no checkpoint in") && err.contains("0000000100/state.bin"), "{err}");
    }

    #[test]
    fn a_latest_that_verifies_but_does_not_load_falls_back_to_one_that_does() {
        let dir = tempfile::tempdir().unwrap();
        two_checkpoints(dir.path());
        let load = |folder: &Path| -> Result<u8, LearnError> {
            let bytes = std::fs::read(folder.join("state.bin"))?;
            // Stands for a file of another shape: checksummed and whole, but not what the reader wants.
            if bytes[0] == 200 {
                Err(LearnError::Checkpoint("replay obs has 3 values, expected 4".into()))
            } else {
                Ok(bytes[0])
            }
        };
        let (loaded, folder, note) = load_newest_checkpoint(dir.path(), load).unwrap();
        assert_eq!((loaded, folder), (100, dir.path().join("0000000100")));
        let note = note.unwrap();
        assert!(note.contains("0000000200 does not load: ") && note.contains("expected 4"), "{note}");
        let err =
            load_newest_checkpoint(dir.path(), |_| Err::<(), _>(LearnError::Checkpoint("no".into()))).unwrap_err();
        assert!(err.to_string().contains("verifies and loads") && err.to_string().contains("0000000100 does not load"));
    }

    #[test]
    fn a_repeated_label_never_touches_the_folder_latest_names() {
        let dir = tempfile::tempdir().unwrap();
        two_checkpoints(dir.path());
        let again = write_checkpoint(dir.path(), 200, |tmp| Ok(std::fs::write(tmp.join("state.bin"), [9u8; 4])?));
        assert_eq!(again.unwrap(), dir.path().join("0000000200-001"));
        assert_eq!(std::fs::read(dir.path().join("0000000200/state.bin")).unwrap(), vec![200u8; 64], "untouched");
        let (folder, _) = open_checkpoint(dir.path()).unwrap();
        assert_eq!(std::fs::read(folder.join("state.bin")).unwrap(), [9u8; 4], "the repeat is the latest");
        prune_checkpoints(dir.path(), 1).unwrap();
        assert!(!dir.path().join("0000000200").exists() && dir.path().join("0000000200-001").exists());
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
            let (folder, _) = open_checkpoint(dir.path()).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!(std::fs::read(folder.join("state.bin")).unwrap(), vec![200u8; 64], "{what}");
            // The next write after the restart goes through and becomes the latest.
            write_checkpoint(dir.path(), 300, |tmp| Ok(std::fs::write(tmp.join("state.bin"), [3u8; 8])?)).unwrap();
            assert_eq!(std::fs::read(open_checkpoint(dir.path()).unwrap().0.join("state.bin")).unwrap(), [3u8; 8]);
        }
    }
}
