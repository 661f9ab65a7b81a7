//! The paper's convergence measure and the statistics the reports print.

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

/// A paired comparison over seeds: the median of the per-seed differences and its percentile
/// bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedDifference {
    /// Number of paired seeds.
    pub pairs: usize,
    /// Median of the differences.
    pub median: f64,
    /// Lower end of the 95 % interval.
    pub low: f64,
    /// Upper end of the 95 % interval.
    pub high: f64,
}

impl PairedDifference {
    /// Resamples of the bootstrap.
    pub const RESAMPLES: usize = 10_000;

    /// The median of `differences` (one per seed, the same seed in both arms) with a 95 % percentile
    /// bootstrap interval of it: seeds are drawn with replacement `RESAMPLES` times from a generator
    /// seeded with `seed`, so a report is reproducible. `None` without differences.
    pub fn of(differences: &[f64], seed: u64) -> Option<Self> {
        use rand::{Rng, SeedableRng};
        let median = quantile(differences, 0.5)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = differences.len();
        let medians: Vec<f64> = (0..Self::RESAMPLES)
            .map(|_| {
                let resample: Vec<f64> = (0..n).map(|_| differences[rng.random_range(0..n)]).collect();
                quantile(&resample, 0.5).expect("n > 0")
            })
            .collect();
        let sorted = sorted(&medians);
        Some(Self {
            pairs: n,
            median,
            low: quantile_of_sorted(&sorted, 0.025)?,
            high: quantile_of_sorted(&sorted, 0.975)?,
        })
    }

    /// Whether the interval excludes zero: the only case a report calls a difference real.
    pub fn excludes_zero(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_paired_interval_excludes_zero_only_when_every_seed_agrees() {
        // All five differences positive: every resampled median is positive.
        let all = PairedDifference::of(&[3.0, 1.0, 4.0, 1.0, 5.0], 0).unwrap();
        assert_eq!((all.pairs, all.median), (5, 3.0));
        assert!(all.low >= 1.0 && all.high <= 5.0 && all.excludes_zero(), "{all:?}");
        // Mixed signs: the interval spans zero.
        let mixed = PairedDifference::of(&[3.0, -2.0, 4.0, -1.0, 0.5], 0).unwrap();
        assert!(mixed.low < 0.0 && mixed.high > 0.0 && !mixed.excludes_zero(), "{mixed:?}");
        assert_eq!(PairedDifference::of(&[3.0, -2.0, 4.0, -1.0, 0.5], 0), Some(mixed), "reproducible");
        assert_eq!(PairedDifference::of(&[], 0), None);
    }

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
