//! The paper's convergence measure and the run folder's metric files.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::Serialize;

/// Episodes in the moving average (the paper: "the averaged total reward over the past 50 episodes").
pub const CONVERGENCE_WINDOW: usize = 50;

/// Moving averages over full windows only: entry k is the mean of returns `k ..= k + window − 1`, so the
/// first value is at episode `window` (1-based). Partial windows at the start are left out: a mean of
/// the first few episodes is not the paper's 50-episode average and would make early luck a maximum.
pub fn moving_average(returns: &[f64], window: usize) -> Vec<f64> {
    if window == 0 || returns.len() < window {
        return Vec::new();
    }
    let mut sum: f64 = returns[..window].iter().sum();
    let mut out = Vec::with_capacity(returns.len() - window + 1);
    out.push(sum / window as f64);
    for k in window..returns.len() {
        sum += returns[k] - returns[k - window];
        out.push(sum / window as f64);
    }
    out
}

/// Where the moving average peaks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Convergence {
    /// 1-based episode whose window first reaches the maximum (the paper's "episodes until convergence").
    pub episode: usize,
    /// The maximum moving-average return.
    pub value: f64,
}

/// The paper's measure: the earliest episode at which the 50-episode moving average of the return is
/// at its maximum, with that maximum. `None` before 50 episodes.
pub fn convergence(returns: &[f64], window: usize) -> Option<Convergence> {
    peak(&moving_average(returns, window), window)
}

/// The first maximum of moving averages `ma` made with `window` (as [`moving_average`] returns them).
pub fn peak(ma: &[f64], window: usize) -> Option<Convergence> {
    let (k, &value) = ma.iter().enumerate().fold(None, |best: Option<(usize, &f64)>, (k, v)| match best {
        Some((_, b)) if b >= v => best,
        _ => Some((k, v)),
    })?;
    Some(Convergence { episode: k + window, value })
}

/// The first 1-based episode whose moving average reaches `threshold`.
pub fn first_reaching(returns: &[f64], window: usize, threshold: f64) -> Option<usize> {
    moving_average(returns, window).iter().position(|&v| v >= threshold).map(|k| k + window)
}

/// The `q`-quantile (0 ≤ q ≤ 1) of `values` by linear interpolation between order statistics (NumPy's
/// default, "type 7"); `None` when empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    quantile_of_sorted(&sorted(values), q)
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted
}

fn quantile_of_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let position = q.clamp(0.0, 1.0) * last as f64;
    let (below, fraction) = (position.floor() as usize, position.fract());
    let above = (below + 1).min(last);
    Some(sorted[below] + fraction * (sorted[above] - sorted[below]))
}

/// Median and interquartile range of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// 25th percentile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// 75th percentile.
    pub q3: f64,
}

impl Spread {
    /// The spread of `values` (see [`quantile`]); `None` when empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        let sorted = sorted(values);
        let at = |q| quantile_of_sorted(&sorted, q);
        Some(Spread { q1: at(0.25)?, median: at(0.5)?, q3: at(0.75)? })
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
    pub metrics: crate::UpdateMetrics,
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
        let mut episodes = BufWriter::new(open("episodes.csv")?);
        if !append {
            let selection: String = signal_names.iter().map(|n| format!(",selected_{n}")).collect();
            writeln!(episodes, "episode,env_steps,updates,env_return,length,mean_shaping,exploration{selection}")?;
        }
        Ok(Self { episodes, updates: BufWriter::new(open("updates.jsonl")?) })
    }

    /// Cuts the files in `dir` back to what a checkpoint holds: the header and `episodes` rows of
    /// `episodes.csv`, and the `updates.jsonl` rows up to update `updates`. Rows written after the
    /// checkpoint would otherwise be repeated when a resumed run writes them again.
    pub fn truncate(dir: &Path, episodes: u64, updates: u64) -> std::io::Result<()> {
        let keep = |name: &str, keep_line: &dyn Fn(usize, &str) -> bool| -> std::io::Result<()> {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path)?;
            let kept: String =
                text.lines().enumerate().filter(|(i, l)| keep_line(*i, l)).map(|(_, l)| format!("{l}\n")).collect();
            std::fs::write(&path, kept)
        };
        keep("episodes.csv", &|i, _| i as u64 <= episodes)?;
        keep("updates.jsonl", &|_, line| {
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
            "{},{},{},{},{},{},{}",
            r.episode, r.env_steps, r.updates, r.env_return, r.length, r.mean_shaping, r.exploration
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_uses_full_windows() {
        assert_eq!(moving_average(&[1.0, 2.0, 3.0, 4.0], 2), vec![1.5, 2.5, 3.5]);
        assert!(moving_average(&[1.0], 2).is_empty());
    }

    #[test]
    fn convergence_is_the_first_peak_of_the_moving_average() {
        // Window 3: averages [2, 3, 4, 4, 3] at episodes 3..=7; the first maximum is at episode 5.
        let returns = [1.0, 2.0, 3.0, 4.0, 5.0, 3.0, 1.0];
        assert_eq!(convergence(&returns, 3), Some(Convergence { episode: 5, value: 4.0 }));
        assert_eq!(convergence(&returns[..2], 3), None);
        assert_eq!(first_reaching(&returns, 3, 3.0), Some(4));
        assert_eq!(first_reaching(&returns, 3, 10.0), None);
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.percentile([3, 1, 4, 1, 5], [25, 50, 75]) = [1, 3, 4].
        let s = Spread::of(&[3.0, 1.0, 4.0, 1.0, 5.0]).unwrap();
        assert_eq!((s.q1, s.median, s.q3), (1.0, 3.0, 4.0));
        // numpy.percentile([10, 20, 30, 40], [25, 50, 75]) = [17.5, 25, 32.5].
        let s = Spread::of(&[40.0, 10.0, 30.0, 20.0]).unwrap();
        assert_eq!((s.q1, s.median, s.q3), (17.5, 25.0, 32.5));
        assert_eq!(quantile(&[7.0], 0.9), Some(7.0));
        assert_eq!(Spread::of(&[]), None);
    }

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
                selection: vec![1.0],
            };
            writer.episode(&record, 1).unwrap();
            let metrics = crate::UpdateMetrics::default();
            writer.update(&UpdateRecord { update: 10 * k, env_steps: 10 * k, metrics }).unwrap();
        }
        writer.flush().unwrap();
        RunWriter::truncate(dir.path(), 3, 30).unwrap();
        let episodes = std::fs::read_to_string(dir.path().join("episodes.csv")).unwrap();
        assert_eq!(episodes.lines().count(), 4);
        assert!(episodes.lines().last().unwrap().starts_with("3,30,"));
        let updates = std::fs::read_to_string(dir.path().join("updates.jsonl")).unwrap();
        assert_eq!(updates.lines().count(), 3);
    }

    #[test]
    fn convergence_on_a_long_hand_made_curve() {
        // 100 episodes of 10, then 60 of 200, then 40 of 150: the 50-window average first reaches 200
        // when its window is episodes 101..=150.
        let returns: Vec<f64> = (0..200)
            .map(|k| {
                if k < 100 {
                    10.0
                } else if k < 160 {
                    200.0
                } else {
                    150.0
                }
            })
            .collect();
        let c = convergence(&returns, CONVERGENCE_WINDOW).unwrap();
        assert_eq!((c.episode, c.value), (150, 200.0));
    }
}
