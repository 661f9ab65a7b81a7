//! The paper's convergence measure, the other measures of a run, and the spreads the reports print.

use serde::{Deserialize, Serialize};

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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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

/// What a run is measured by in a paired comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Metric {
    /// Mean environment return over every episode of the budget (the area under the learning curve).
    MeanReturn,
    /// Mean return of the last 100 episodes.
    Last100,
    /// The paper's converged return: the 50-episode moving average's peak.
    PeakReturn,
    /// The paper's episodes to convergence: where that peak first is.
    PeakEpisode,
    /// The last greedy evaluation's mean return.
    EvalReturn,
    /// The first episode whose 50-episode mean reaches this return.
    EpisodesTo(f64),
}

impl Metric {
    /// Parses a name as [`Comparison::metric`] documents it.
    pub fn parse(name: &str) -> Result<Self, String> {
        Ok(match name {
            "mean_return" => Metric::MeanReturn,
            "last_100" => Metric::Last100,
            "peak_return" => Metric::PeakReturn,
            "peak_episode" => Metric::PeakEpisode,
            "eval_return" => Metric::EvalReturn,
            _ => match name.strip_prefix("episodes_to:").map(str::parse::<f64>) {
                Some(Ok(t)) if t.is_finite() => Metric::EpisodesTo(t),
                _ => {
                    return Err(format!(
                        "unknown metric {name:?} (known: mean_return, last_100, peak_return, peak_episode, \
                         eval_return, episodes_to:T)"
                    ));
                }
            },
        })
    }

    /// Whether a smaller value is better (episode counts).
    pub fn lower_is_better(self) -> bool {
        matches!(self, Metric::PeakEpisode | Metric::EpisodesTo(_))
    }
}

impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Metric::MeanReturn => write!(f, "mean return over the budget"),
            Metric::Last100 => write!(f, "mean return of the last 100 episodes"),
            Metric::PeakReturn => write!(f, "peak 50-episode mean"),
            Metric::PeakEpisode => write!(f, "episode of the peak"),
            Metric::EvalReturn => write!(f, "last greedy evaluation"),
            Metric::EpisodesTo(t) => write!(f, "episodes to a 50-episode mean ≥ {t}"),
        }
    }
}

/// Episodes in the "last episodes" measure.
pub const LAST_EPISODES: usize = 100;

/// What one run is measured by, from its returns and greedy evaluations (see [`Metric`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    /// Episodes the run finished.
    pub episodes: usize,
    /// Mean return over every episode: the area under the learning curve, divided by its length.
    pub mean_return: Option<f64>,
    /// Mean return of the last [`LAST_EPISODES`] episodes (all of them when fewer).
    pub last_100: Option<f64>,
    /// The paper's measure: the 50-episode moving average's first peak.
    pub peak: Option<Convergence>,
    /// Mean return of the last greedy evaluation.
    pub eval_return: Option<f64>,
    /// Per threshold, the first episode whose 50-episode mean reaches it (`None`: never).
    pub reaching: Vec<(f64, Option<usize>)>,
}

impl RunMetrics {
    /// The measures of a run with `returns`, evaluation means `evaluations` (`(after_episode, mean)`,
    /// in order) and the thresholds of its cell.
    pub fn of(returns: &[f64], evaluations: &[(u64, f64)], thresholds: &[f64]) -> Self {
        let mean = |values: &[f64]| (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64);
        let ma = moving_average(returns, CONVERGENCE_WINDOW);
        let reaching =
            thresholds.iter().map(|&t| (t, ma.iter().position(|&v| v >= t).map(|k| k + CONVERGENCE_WINDOW))).collect();
        RunMetrics {
            episodes: returns.len(),
            mean_return: mean(returns),
            last_100: mean(&returns[returns.len().saturating_sub(LAST_EPISODES)..]),
            peak: peak(&ma, CONVERGENCE_WINDOW),
            eval_return: evaluations.last().map(|&(_, m)| m),
            reaching,
        }
    }

    /// The run's value of `metric`. A threshold never reached counts as one episode past the run's
    /// end: a lower bound of the real count, which ranks it behind every run that got there.
    pub fn value(&self, metric: Metric) -> Option<f64> {
        match metric {
            Metric::MeanReturn => self.mean_return,
            Metric::Last100 => self.last_100,
            Metric::PeakReturn => self.peak.map(|c| c.value),
            Metric::PeakEpisode => self.peak.map(|c| c.episode as f64),
            Metric::EvalReturn => self.eval_return,
            Metric::EpisodesTo(t) => {
                let (_, first) = self.reaching.iter().find(|(x, _)| *x == t)?;
                Some(first.map_or(self.episodes as f64 + 1.0, |e| e as f64))
            }
        }
    }

    /// Whether the run never reached threshold `t` (for "never" in the tables).
    pub fn never_reached(&self, t: f64) -> bool {
        self.reaching.iter().any(|&(x, first)| x == t && first.is_none())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_metrics_of_a_hand_made_curve() {
        // 60 episodes of 0 then 60 of 300: the 50-episode mean first reaches 150 at episode 85 (25 of
        // 300 in the window), 300 at episode 110; 400 never.
        let returns: Vec<f64> = (0..120).map(|k| if k < 60 { 0.0 } else { 300.0 }).collect();
        let m = RunMetrics::of(&returns, &[(50, 10.0), (100, 250.0)], &[150.0, 300.0, 400.0]);
        assert_eq!((m.episodes, m.mean_return, m.last_100), (120, Some(150.0), Some(180.0)));
        assert_eq!(m.peak, Some(Convergence { episode: 110, value: 300.0 }));
        assert_eq!(m.value(Metric::EvalReturn), Some(250.0));
        assert_eq!(m.value(Metric::EpisodesTo(150.0)), Some(85.0));
        assert_eq!(m.value(Metric::EpisodesTo(300.0)), Some(110.0));
        assert_eq!(m.value(Metric::EpisodesTo(400.0)), Some(121.0), "never: one past the end");
        assert!(m.never_reached(400.0) && !m.never_reached(300.0));
        assert_eq!(m.value(Metric::EpisodesTo(1.0)), None, "not a threshold of the cell");
        assert_eq!(RunMetrics::of(&[], &[], &[]).mean_return, None);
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
