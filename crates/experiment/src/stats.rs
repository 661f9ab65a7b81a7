//! Exact paired statistics over seeds: the Wilcoxon signed-rank test, the sign test, the
//! Hodges–Lehmann estimate with its distribution-free interval, and Holm's adjustment.
//!
//! Runs of two arms with the same seed share their initial networks, resets and replay draws until the
//! arms diverge, so the unit of analysis is the per-seed difference. With 5–20 seeds a normal
//! approximation or a bootstrap is not to be trusted (with five seeds a percentile bootstrap of the
//! median is the range of the five differences), so every p-value here comes from the exact
//! permutation distribution: each of the 2ⁿ sign patterns of the n non-zero differences equally likely.

/// The exact Wilcoxon signed-rank test of `differences` against a median of zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wilcoxon {
    /// Non-zero differences (zeros are dropped, Wilcoxon's own convention and SciPy's default).
    pub n: usize,
    /// W⁺: the sum of the ranks of |d| over the positive differences (tied |d| share their mean rank).
    pub w_plus: f64,
    /// Two-sided p: 2 · min(P(W⁺ ≤ w), P(W⁺ ≥ w)) under the exact null distribution, at most 1.
    pub p: f64,
}

/// Mid-ranks (1-based) of `values`, ties sharing the mean of their ranks.
fn mid_ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]));
    let mut ranks = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]] == values[order[start]] {
            end += 1;
        }
        let mean = (start + 1 + end) as f64 / 2.0;
        for &i in &order[start..end] {
            ranks[i] = mean;
        }
        start = end;
    }
    ranks
}

/// Counts of each value of Σ (doubled rank) over the 2ⁿ sign patterns: entry s is the number of
/// patterns whose positive doubled ranks sum to s. Doubled mid-ranks are integers.
fn null_counts(doubled_ranks: &[usize]) -> Vec<f64> {
    let total: usize = doubled_ranks.iter().sum();
    let mut counts = vec![0.0; total + 1];
    counts[0] = 1.0;
    let mut reach = 0;
    for &r in doubled_ranks {
        for s in (0..=reach).rev() {
            if counts[s] > 0.0 {
                counts[s + r] += counts[s];
            }
        }
        reach += r;
    }
    counts
}

/// The non-zero differences' count, W⁺, and the exact P(W⁺ ≤ w) and P(W⁺ ≥ w) at the observed w.
fn signed_rank_tails(differences: &[f64]) -> Option<(usize, f64, f64, f64)> {
    let nonzero: Vec<f64> = differences.iter().copied().filter(|d| *d != 0.0).collect();
    if nonzero.is_empty() {
        return None;
    }
    let ranks = mid_ranks(&nonzero.iter().map(|d| d.abs()).collect::<Vec<_>>());
    let w_plus: f64 = nonzero.iter().zip(&ranks).filter(|(d, _)| **d > 0.0).map(|(_, r)| r).sum();
    let doubled: Vec<usize> = ranks.iter().map(|r| (2.0 * r).round() as usize).collect();
    let counts = null_counts(&doubled);
    let observed = (2.0 * w_plus).round() as usize;
    let all: f64 = counts.iter().sum();
    let at_most: f64 = counts[..=observed].iter().sum();
    let at_least: f64 = counts[observed..].iter().sum();
    Some((nonzero.len(), w_plus, at_most / all, at_least / all))
}

/// The exact Wilcoxon signed-rank test; `None` when every difference is zero (or there are none).
pub fn wilcoxon(differences: &[f64]) -> Option<Wilcoxon> {
    let (n, w_plus, at_most, at_least) = signed_rank_tails(differences)?;
    Some(Wilcoxon { n, w_plus, p: (2.0 * at_most.min(at_least)).min(1.0) })
}

/// The tail a one-sided test looks in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tail {
    /// Against a median above zero: p = P(W⁺ ≥ w).
    Greater,
    /// Against a median below zero: p = P(W⁺ ≤ w).
    Less,
}

/// The exact one-sided Wilcoxon signed-rank p of `differences` (zeros dropped); `None` when every
/// difference is zero.
pub fn wilcoxon_tail(differences: &[f64], tail: Tail) -> Option<f64> {
    let (_, _, at_most, at_least) = signed_rank_tails(differences)?;
    Some(match tail {
        Tail::Greater => at_least,
        Tail::Less => at_most,
    })
}

/// The exact two-sided sign test: `(positive, negative, p)` with zeros dropped; p is 1 without
/// non-zero differences.
pub fn sign_test(differences: &[f64]) -> (usize, usize, f64) {
    let positive = differences.iter().filter(|d| **d > 0.0).count();
    let negative = differences.iter().filter(|d| **d < 0.0).count();
    let n = positive + negative;
    // P(K ≤ k) for K ~ Binomial(n, ½), by the running binomial coefficient.
    let mut coefficient = 1.0;
    let mut at_most = 0.0;
    for k in 0..=positive.min(negative) {
        at_most += coefficient;
        coefficient = coefficient * (n - k) as f64 / (k + 1) as f64;
    }
    let p = (2.0 * at_most / 2f64.powi(n as i32)).min(1.0);
    (positive, negative, p)
}

/// The smallest two-sided p the exact Wilcoxon test can give with `n` non-zero differences: 2 / 2ⁿ.
pub fn smallest_wilcoxon_p(n: usize) -> f64 {
    (2.0 / 2f64.powi(n as i32)).min(1.0)
}

/// The Hodges–Lehmann estimate of the median difference with its distribution-free interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HodgesLehmann {
    /// The median of the n(n+1)/2 Walsh averages (dᵢ + dⱼ)/2, i ≤ j.
    pub estimate: f64,
    /// The interval at the confidence below, or `None` when n is too small to reach it.
    pub interval: Option<(f64, f64)>,
    /// The interval's exact confidence (at least the one asked for).
    pub confidence: f64,
}

/// The Hodges–Lehmann estimate of `differences` (all of them, zeros included) with the interval
/// [W₍ₖ₎, W₍ₘ₊₁₋ₖ₎] of the sorted Walsh averages, k the largest with P(W⁺ ≤ k − 1) ≤ (1 − level)/2
/// under the exact no-ties null distribution (Hollander & Wolfe, *Nonparametric Statistical Methods*,
/// §3.3). `None` without differences.
pub fn hodges_lehmann(differences: &[f64], level: f64) -> Option<HodgesLehmann> {
    let n = differences.len();
    if n == 0 {
        return None;
    }
    let mut walsh = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            walsh.push((differences[i] + differences[j]) / 2.0);
        }
    }
    walsh.sort_by(f64::total_cmp);
    let m = walsh.len();
    let estimate = if m % 2 == 1 { walsh[m / 2] } else { (walsh[m / 2 - 1] + walsh[m / 2]) / 2.0 };
    // Ranks 1..=n doubled, so the counts are over 2·W⁺.
    let counts = null_counts(&(1..=n).map(|r| 2 * r).collect::<Vec<_>>());
    let all: f64 = counts.iter().sum();
    let tail = |w: usize| counts[..=(2 * w).min(counts.len() - 1)].iter().sum::<f64>() / all;
    let alpha_half = (1.0 - level) / 2.0;
    // k − 1 = the largest w with P(W⁺ ≤ w) ≤ α/2.
    let below = (0..m).take_while(|&w| tail(w) <= alpha_half).last();
    let (interval, confidence) = match below {
        Some(w) => (Some((walsh[w], walsh[m - 1 - w])), 1.0 - 2.0 * tail(w)),
        None => (None, level),
    };
    Some(HodgesLehmann { estimate, interval, confidence })
}

/// Holm's step-down adjustment of `p` (one family): the i-th smallest becomes
/// max over j ≤ i of min(1, (m − j + 1)·p₍ⱼ₎), returned in the input order.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p[i].total_cmp(&p[j]));
    let mut adjusted = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    #[test]
    fn five_seeds_agreeing_in_sign_give_one_sixteenth() {
        // All five positive: W⁺ = 15, P(W⁺ ≥ 15) = 1/32, two-sided 1/16 — never below 0.05.
        let w = wilcoxon(&[3.0, 1.0, 4.0, 1.5, 5.0]).unwrap();
        assert_eq!((w.n, w.w_plus), (5, 15.0));
        assert!(close(w.p, 0.0625), "{w:?}");
        assert!(close(smallest_wilcoxon_p(5), 0.0625) && smallest_wilcoxon_p(6) < 0.05);
        assert!(close(sign_test(&[3.0, 1.0, 4.0, 1.5, 5.0]).2, 0.0625));
    }

    #[test]
    fn wilcoxon_by_hand_with_a_zero_and_a_tie() {
        // d = [0, 2, −2, 3, 5]: the zero is dropped; |d| = 2, 2, 3, 5 get ranks 1.5, 1.5, 3, 4; W⁺ = 8.5.
        // Doubled ranks 3, 3, 6, 8 (sum 20): of the 16 sign patterns, 2·W⁺ ≥ 17 for {3,6,8} (17),
        // {3,6,8} with the other 3 (17), {3,3,6,8} (20): 3 patterns, and ≤ 17 for 15; p = 2·3/16.
        let w = wilcoxon(&[0.0, 2.0, -2.0, 3.0, 5.0]).unwrap();
        assert_eq!((w.n, w.w_plus), (4, 8.5));
        assert!(close(w.p, 0.375), "{w:?}");
        assert_eq!(wilcoxon(&[0.0, 0.0]), None);
    }

    #[test]
    fn sign_test_by_hand() {
        // 1 negative of 6: P(K ≤ 1) = 7/64, two-sided 14/64.
        let (pos, neg, p) = sign_test(&[1.0, 2.0, 3.0, -1.0, 4.0, 5.0, 0.0]);
        assert_eq!((pos, neg), (5, 1));
        assert!(close(p, 14.0 / 64.0));
        assert_eq!(sign_test(&[]).2, 1.0);
    }

    #[test]
    fn hodges_lehmann_by_hand() {
        // d = [1, 2, 4]: Walsh averages 1, 1.5, 2, 2.5, 3, 4; estimate (2 + 2.5)/2. With n = 3 no
        // interval reaches 95 % (P(W⁺ ≤ 0) = 1/8).
        let hl = hodges_lehmann(&[4.0, 1.0, 2.0], 0.95).unwrap();
        assert_eq!((hl.estimate, hl.interval), (2.25, None));
        // n = 10: P(W⁺ ≤ 8) = 25/1024 ≤ 0.025 < P(W⁺ ≤ 9) = 33/1024, so k = 9: the 9th smallest and
        // 9th largest of the 55 Walsh averages of 1..=10, i.e. 3 and 8, at confidence 1 − 50/1024.
        let d: Vec<f64> = (1..=10).map(f64::from).collect();
        let hl = hodges_lehmann(&d, 0.95).unwrap();
        assert_eq!((hl.estimate, hl.interval), (5.5, Some((3.0, 8.0))));
        assert!(close(hl.confidence, 1.0 - 50.0 / 1024.0), "{hl:?}");
    }

    #[test]
    fn holm_by_hand() {
        // Sorted 0.01, 0.02, 0.04, 0.5 → 0.04, 0.06, 0.08, 0.5; monotone, in input order.
        let adjusted = holm(&[0.5, 0.02, 0.01, 0.04]);
        let expected = [0.5, 0.06, 0.04, 0.08];
        assert!(adjusted.iter().zip(expected).all(|(a, e)| close(*a, e)), "{adjusted:?}");
        // Monotone: a later, smaller product is raised to the running maximum.
        let adjusted = holm(&[0.01, 0.011, 0.9]);
        assert!(close(adjusted[0], 0.03) && close(adjusted[1], 0.03) && close(adjusted[2], 0.9), "{adjusted:?}");
    }
}
