//! The 50-episode moving average of the returns a status reports, advanced episode by episode. A
//! leaf: the status cache holds it and the status is built from it.

use std::collections::VecDeque;

use rewardmux_learn::metrics::{CONVERGENCE_WINDOW, Convergence};

/// The 50-episode moving average of the returns and where it peaked, advanced episode by episode: the
/// numbers `metrics::moving_average` and `metrics::peak` give over the whole list, at a cost of the new
/// episodes only.
#[derive(Debug, Default)]
pub struct ReturnTracker {
    seen: usize,
    window: VecDeque<f64>,
    best: Option<Convergence>,
}

impl ReturnTracker {
    /// Takes in the returns past the ones already seen (all of them again if the list got shorter,
    /// as a resume's cut-back would make it).
    pub fn advance(&mut self, returns: &[f64]) {
        if returns.len() < self.seen {
            *self = Self::default();
        }
        for &r in &returns[self.seen..] {
            self.seen += 1;
            self.window.push_back(r);
            if self.window.len() > CONVERGENCE_WINDOW {
                self.window.pop_front();
            }
            if self.window.len() == CONVERGENCE_WINDOW {
                // Summed afresh: a running sum would drift from the one-pass figure over a long run.
                let mean = self.window.iter().sum::<f64>() / CONVERGENCE_WINDOW as f64;
                if self.best.is_none_or(|b| mean > b.value) {
                    self.best = Some(Convergence { episode: self.seen, value: mean });
                }
            }
        }
    }

    /// The latest window's mean; NaN before a full window.
    pub fn recent_mean(&self) -> f64 {
        if self.window.len() < CONVERGENCE_WINDOW {
            return f64::NAN;
        }
        self.window.iter().sum::<f64>() / CONVERGENCE_WINDOW as f64
    }

    /// The highest window mean and the first episode that reached it.
    pub fn best(&self) -> Option<Convergence> {
        self.best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rewardmux_learn::metrics::{moving_average, peak};

    #[test]
    fn the_tracker_gives_the_whole_lists_moving_average_and_peak_in_pieces() {
        let returns: Vec<f64> = (0..400u64).map(|k| ((k * 7919) % 211) as f64 + 0.1 * k as f64).collect();
        let mut tracker = ReturnTracker::default();
        for end in [0, 10, 49, 50, 51, 137, 300, 400] {
            tracker.advance(&returns[..end]);
            let ma = moving_average(&returns[..end], CONVERGENCE_WINDOW);
            let recent = ma.last().copied().unwrap_or(f64::NAN);
            assert!(recent.is_nan() == tracker.recent_mean().is_nan(), "{end}");
            assert!(recent.is_nan() || (recent - tracker.recent_mean()).abs() < 1e-9, "{end}");
            let (want, got) = (peak(&ma, CONVERGENCE_WINDOW), tracker.best());
            assert_eq!(want.map(|p| p.episode), got.map(|p| p.episode), "{end}");
            assert!(want.zip(got).is_none_or(|(w, g)| (w.value - g.value).abs() < 1e-9), "{end}");
        }
        // A shorter list (a resume cut the run back) starts it over.
        tracker.advance(&returns[..60]);
        assert_eq!(tracker.best().map(|p| p.episode), peak(&moving_average(&returns[..60], 50), 50).map(|p| p.episode));
    }
}
