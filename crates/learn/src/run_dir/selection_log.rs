//! `selection.csv`: the selector's per-transition arithmetic on a sample of updates (`[train]
//! selection_log_every`), one row per transition of each logged batch: the update, the row, δ, every
//! λΔΦᵢ, every distance to δ (Eq. 6's or the configured one), the target and the selector's choice.
//! What a question about the mechanism needs (does the target follow the larger |ΔΦ|, or what is
//! selected?), which the episode shares cannot answer.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::write_atomically;
use crate::update_terms::SelectionExtras;

/// The per-transition selection rows of a run folder.
pub const SELECTION_FILE: &str = "selection.csv";

/// Appends logged batches to a run folder's [`SELECTION_FILE`], created with its header at the first.
#[derive(Debug)]
pub struct SelectionLog {
    path: PathBuf,
    names: Vec<String>,
    file: Option<BufWriter<File>>,
}

impl SelectionLog {
    /// The log of `dir` for signals `names`; a fresh run (`append` false) removes an older file first.
    pub fn open(dir: &Path, names: &[String], append: bool) -> std::io::Result<Self> {
        let path = dir.join(SELECTION_FILE);
        if !append && path.exists() {
            std::fs::remove_file(&path)?;
        }
        Ok(Self { path, names: names.to_vec(), file: None })
    }

    /// One row per transition of the batch `extras` describes, after update `update`.
    pub fn write(&mut self, update: u64, extras: &SelectionExtras<'_>) -> std::io::Result<()> {
        let file = match &mut self.file {
            Some(file) => file,
            None => {
                let new = !self.path.exists();
                let mut file = BufWriter::new(std::fs::OpenOptions::new().create(true).append(true).open(&self.path)?);
                if new {
                    let columns =
                        |prefix: &str| self.names.iter().map(|n| format!(",{prefix}_{n}")).collect::<String>();
                    writeln!(file, "update,row,delta{}{},target,choice", columns("dphi"), columns("distance"))?;
                }
                self.file.insert(file)
            }
        };
        let n = self.names.len().max(1);
        let rows = extras.delta.iter().zip(extras.dphi.chunks_exact(n).zip(extras.distance.chunks_exact(n)));
        for (row, (delta, (dphi, distance))) in rows.enumerate() {
            write!(file, "{update},{row},{delta}")?;
            for value in dphi.iter().chain(distance) {
                write!(file, ",{value}")?;
            }
            writeln!(file, ",{},{}", extras.target[row], extras.choice[row])?;
        }
        Ok(())
    }

    /// Flushes the rows to the disk (before a checkpoint, as the other rows are).
    pub fn flush(&mut self) -> std::io::Result<()> {
        if let Some(file) = &mut self.file {
            file.flush()?;
            file.get_ref().sync_data()?;
        }
        Ok(())
    }
}

/// Cuts `dir`'s log back to the rows of updates up to `updates`, what a checkpoint holds.
pub fn truncate(dir: &Path, updates: u64) -> std::io::Result<()> {
    let path = dir.join(SELECTION_FILE);
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .enumerate()
        .filter(|(i, line)| {
            *i == 0 || line.split(',').next().and_then(|u| u.parse::<u64>().ok()).is_some_and(|u| u <= updates)
        })
        .map(|(_, line)| format!("{line}\n"))
        .collect();
    write_atomically(&path, kept.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_name_every_signal_and_truncate_to_a_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = SelectionLog::open(dir.path(), &["good".into(), "bad".into()], false).unwrap();
        let extras = SelectionExtras {
            choice: &[1, 0],
            target: &[0, 0],
            shaping: &[-3.0, 0.5],
            delta: &[1.0, -0.25],
            dphi: &[1.0, -3.0, 0.5, -1.5],
            distance: &[0.0, 1.3, 1.5, 0.8],
        };
        log.write(100, &extras).unwrap();
        log.write(200, &extras).unwrap();
        log.flush().unwrap();
        let text = std::fs::read_to_string(dir.path().join(SELECTION_FILE)).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "update,row,delta,dphi_good,dphi_bad,distance_good,distance_bad,target,choice");
        assert_eq!(lines[1], "100,0,1,1,-3,0,1.3,0,1");
        assert_eq!(lines[2], "100,1,-0.25,0.5,-1.5,1.5,0.8,0,0");
        assert_eq!(lines.len(), 5);
        truncate(dir.path(), 150).unwrap();
        let kept = std::fs::read_to_string(dir.path().join(SELECTION_FILE)).unwrap();
        assert_eq!(kept.lines().count(), 3, "the header and update 100's two rows: {kept}");
        drop(log);
        SelectionLog::open(dir.path(), &["good".into(), "bad".into()], false).unwrap();
        assert!(!dir.path().join(SELECTION_FILE).exists(), "a fresh run starts without an older log");
    }
}
