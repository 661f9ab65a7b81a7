//! The selector's equations (Section 4, Algorithm 1), as pure functions on the CPU: B·n numbers, where
//! each libtorch operation would cost more than the whole loop.
//!
//! Choices where the paper is silent, made here:
//! - **Which values form δ**: the ones the update already computed: Q(s, a) of the online network, and
//!   the bootstrap the TD target uses (the online network's max for DQN without a target network, the
//!   target networks' Q′(s′, μ′(s′)) for DDPG), so the selector costs no extra forward pass.
//! - **Scale**: δ is compared with the shaping term as applied, λ·ΔΦᵢ.
//! - **Eq. 6's denominator**: by default |λΔΦᵢ| + c, the same discounted difference as the numerator
//!   (the paper prints |φᵢ(s′) − φᵢ(s)|; with γ ≥ 0.95 the two differ by at most 5 % of φ(s′));
//!   `denominator = "printed"` uses the undiscounted difference instead.

use super::SelectShaping;

/// How far a signal's ΔΦᵢ is from δ (Eq. 6 and the choices beside it, `denominator` in the config).
#[derive(Debug, Clone, Copy)]
pub enum Distance<'a> {
    /// Eq. 6: |δ − ΔΦᵢ| / (|Dᵢ| + c), with Dᵢ (`B × n`) the denominator's differences: ΔΦᵢ itself by
    /// default, the undiscounted λ(φᵢ(s′) − φᵢ(s)) as the paper prints it. It favours the larger |Dᵢ|.
    Eq6 {
        /// Dᵢ per transition and signal.
        denominator: &'a [f32],
        /// The paper's small constant.
        c: f32,
    },
    /// |δ − ΔΦᵢ|: weighs no signal by its size.
    Plain,
    /// |δ/σ_δ − ΔΦᵢ/σᵢ|: each side divided by its running scale (see `RunningScales`), so that
    /// multiplying a signal by a constant changes no choice.
    ScaleFree {
        /// σ_δ.
        delta: f32,
        /// σᵢ, one per signal.
        signals: &'a [f32],
    },
}

/// Every signal's [`Distance`] to δ, `B × n` into `out`. `delta` has B values; `dphi` is `B × n`,
/// row-major, as applied (λΔΦᵢ). (Eq. 6 takes the reciprocal first and multiplies, as the committed runs
/// computed it, so they reproduce bit for bit.)
pub fn selector_distances(delta: &[f32], dphi: &[f32], distance: Distance<'_>, out: &mut Vec<f32>) {
    let n = (dphi.len() / delta.len().max(1)).max(1);
    out.clear();
    for (row, (&d, differences)) in delta.iter().zip(dphi.chunks_exact(n)).enumerate() {
        match distance {
            Distance::Eq6 { denominator, c } => {
                let den = &denominator[row * n..(row + 1) * n];
                out.extend(differences.iter().zip(den).map(|(&p, &q)| (d - p).abs() * (1.0 / (q.abs() + c))));
            }
            Distance::Plain => out.extend(differences.iter().map(|&p| (d - p).abs())),
            Distance::ScaleFree { delta: sd, signals } => {
                out.extend(differences.iter().zip(signals).map(|(&p, &sp)| (d / sd - p / sp).abs()));
            }
        }
    }
}

/// The signal nearest δ in each row of `distances` (`B × n`), the first on ties: the selector's target
/// (Eq. 6, Algorithm 1 lines 9–10). Computed on the CPU: B·n is tiny, and each libtorch operation it
/// replaces costs more than the whole loop.
pub fn nearest_signals(distances: &[f32], n: usize, out: &mut Vec<i64>) {
    out.clear();
    out.extend(distances.chunks_exact(n.max(1)).map(|row| first_extreme(row.iter().copied(), |a, b| a < b)));
}

/// The selector's loss (Algorithm 1, line 11): the batch mean of the cross-entropy of its logits
/// (`B × n`, row-major) toward the Eq. 6 targets, and into `grad` its gradient with respect to the
/// logits, (softmax − one-hot)/B.
pub fn selector_loss(logits: &[f32], targets: &[i64], n: usize, grad: &mut Vec<f32>) -> f64 {
    let rows = targets.len();
    grad.clear();
    grad.resize(rows * n, 0.0);
    let mut loss = 0.0;
    // Each row's softmax weights are made in its gradient's place, then turned into the gradient: no
    // vector allocated per transition.
    for ((row, &target), g) in logits.chunks_exact(n).zip(targets).zip(grad.chunks_exact_mut(n)) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        for (w, &l) in g.iter_mut().zip(row) {
            *w = (l - max).exp();
        }
        let total: f32 = g.iter().sum();
        loss += f64::from(total.ln() + max - row[target as usize]);
        for (k, w) in g.iter_mut().enumerate() {
            let p = *w / total;
            *w = (if k as i64 == target { p - 1.0 } else { p }) / rows as f32;
        }
    }
    loss / rows as f64
}

/// The shaping reward F from the selector's logits and ΔΦ (both `B × n`, row-major) under `mode`
/// (Eq. 4, Eq. 5 or the mixture), and the most probable signal of each transition. F carries no
/// gradient into the selector: the selector learns from its own loss only (Algorithm 1, line 11).
pub fn selected_shaping(
    logits: &[f32],
    dphi: &[f32],
    n: usize,
    mode: SelectShaping,
    shaping: &mut Vec<f32>,
    choice: &mut Vec<i64>,
) {
    shaping.clear();
    choice.clear();
    for (row_logits, row_dphi) in logits.chunks_exact(n).zip(dphi.chunks_exact(n)) {
        let k = first_extreme(row_logits.iter().copied(), |candidate, best| candidate > best);
        choice.push(k);
        let k = k as usize;
        let probability = || {
            let max = row_logits[k];
            let weights: Vec<f32> = row_logits.iter().map(|&l| (l - max).exp()).collect();
            let total: f32 = weights.iter().sum();
            weights.into_iter().map(move |w| w / total)
        };
        shaping.push(match mode {
            SelectShaping::Argmax => row_dphi[k],
            SelectShaping::Probability => probability().nth(k).unwrap_or(0.0) * row_dphi[k],
            SelectShaping::Mixture => probability().zip(row_dphi).map(|(p, d)| p * d).sum(),
        });
    }
}

/// Index of the first value that no later one beats under `better`.
fn first_extreme(values: impl Iterator<Item = f32>, better: impl Fn(f32, f32) -> bool) -> i64 {
    let mut best: Option<(usize, f32)> = None;
    for (i, v) in values.enumerate() {
        if best.is_none_or(|(_, b)| better(v, b)) {
            best = Some((i, v));
        }
    }
    best.map_or(0, |(i, _)| i as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    /// The Eq. 6 targets of a batch, distances and nearest signal in one call.
    fn selector_targets(delta: &[f32], dphi: &[f32], distance: Distance<'_>, out: &mut Vec<i64>) {
        let mut distances = Vec::new();
        selector_distances(delta, dphi, distance, &mut distances);
        nearest_signals(&distances, dphi.len() / delta.len(), out);
    }

    fn eq6(denominator: &[f32]) -> Distance<'_> {
        Distance::Eq6 { denominator, c: 0.001 }
    }

    fn values(x: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(x.to_kind(Kind::Float).flatten(0, -1)).unwrap()
    }

    #[test]
    fn selector_target_by_hand() {
        // δ = 1.0; ΔΦ = [0.9, 3.0]: distances 0.1/0.901 ≈ 0.111 and 2/3.001 ≈ 0.666 → signal 0.
        // δ = 1.0; ΔΦ = [0.0, 1.5]: 1/0.001 = 1000 and 0.5/1.501 ≈ 0.333 → signal 1.
        // δ = −2;  ΔΦ = [−1, 1]: 1/1.001 and 3/1.001 → signal 0.
        // The |ΔΦ| + c denominator favours larger signals: δ = 1, ΔΦ = [0.5, 2]: 0.5/0.501 ≈ 0.998 and
        // 1/2.001 ≈ 0.4998 → signal 1 although 0.5 and 2 are equally far from 1 on a log scale.
        let delta = [1.0, 1.0, -2.0, 1.0];
        let dphi = [0.9, 3.0, 0.0, 1.5, -1.0, 1.0, 0.5, 2.0];
        let mut target = Vec::new();
        selector_targets(&delta, &dphi, eq6(&dphi), &mut target);
        assert_eq!(target, vec![0, 1, 0, 1]);
        // c keeps a zero ΔΦ finite: δ = 0.01, ΔΦ = [0, 0.02]: distances 0.01/0.001 = 10 and
        // 0.01/0.021 ≈ 0.48 → signal 1. Equal distances (δ = 0, ΔΦ = ±1) pick the first.
        selector_targets(&[0.01], &[0.0, 0.02], eq6(&[0.0, 0.02]), &mut target);
        assert_eq!(target, vec![1]);
        selector_targets(&[0.0], &[1.0, -1.0], eq6(&[1.0, -1.0]), &mut target);
        assert_eq!(target, vec![0]);
        // The printed denominator changes the pick: δ = 1, ΔΦ = [0.5, 2] with undiscounted differences
        // [0.5, 0.1] (signal 1's φ(s′) is large, so γ matters): 0.5/0.501 ≈ 0.998 and 1/0.101 ≈ 9.9
        // → signal 0, where the discounted denominator picked 1 above.
        selector_targets(&[1.0], &[0.5, 2.0], eq6(&[0.5, 0.1]), &mut target);
        assert_eq!(target, vec![0]);
        // The plain distance weighs no signal by its size: δ = 1, ΔΦ = [0.5, 2] are 0.5 and 1 away →
        // signal 0, where the discounted denominator picked 1. With ΔΦ_bad = −3·ΔΦ_good and δ = 4·ΔΦ_good,
        // Eq. 6 picks bad (3/(1 + c) ≈ 3.0 against 7/(3 + c) ≈ 2.33), the plain distance good (3 against 7).
        selector_targets(&[1.0], &[0.5, 2.0], Distance::Plain, &mut target);
        assert_eq!(target, vec![0]);
        selector_targets(&[4.0], &[1.0, -3.0], eq6(&[1.0, -3.0]), &mut target);
        assert_eq!(target, vec![1], "Eq. 6 picks the larger signal");
        selector_targets(&[4.0], &[1.0, -3.0], Distance::Plain, &mut target);
        assert_eq!(target, vec![0], "the plain distance picks the nearer one");
        // Scale-free: with σ_bad = 3σ_good the two signals are one signal up to sign, and δ picks by sign
        // alone: δ/σ_δ = 2 against ΔΦ/σ = [1, −1] → good; δ = −2 → bad.
        let scales = Distance::ScaleFree { delta: 2.0, signals: &[1.0, 3.0] };
        selector_targets(&[4.0, -4.0], &[1.0, -3.0, 1.0, -3.0], scales, &mut target);
        assert_eq!(target, vec![0, 1]);
    }

    #[test]
    fn the_cross_entropy_and_its_gradient_by_hand() {
        let mut grad = Vec::new();
        // Logits [0, ln 3] (probabilities [0.25, 0.75]), targets 1 and 0 → the mean of −ln 0.75 and
        // −ln 0.25; gradients (p − one-hot)/2.
        let logits = [0.0, 3.0f32.ln(), 0.0, 3.0f32.ln()];
        let ce = selector_loss(&logits, &[1, 0], 2, &mut grad);
        assert!((ce - (-(0.75f64.ln()) - 0.25f64.ln()) / 2.0).abs() < 1e-6, "{ce}");
        let expected = [0.125, -0.125, -0.375, 0.375];
        assert!(grad.iter().zip(expected).all(|(g, e)| (g - e).abs() < 1e-6), "{grad:?}");
    }

    #[test]
    fn the_loss_gradients_are_libtorchs() {
        // The written-out gradients against autograd on the same numbers.
        let logits = t(&[0.3, -1.2, 2.0, 0.5, 0.0, -0.7]).view([2, 3]).set_requires_grad(true);
        let targets = Tensor::from_slice(&[2i64, 0]);
        logits.cross_entropy_for_logits(&targets).backward();
        let mut grad = Vec::new();
        let ce = selector_loss(&[0.3, -1.2, 2.0, 0.5, 0.0, -0.7], &[2, 0], 3, &mut grad);
        let reference = logits.detach().cross_entropy_for_logits(&targets).double_value(&[]);
        assert!((ce - reference).abs() < 1e-6, "{ce} vs {reference}");
        let autograd = values(&logits.grad());
        assert!(grad.iter().zip(&autograd).all(|(a, b)| (a - b).abs() < 1e-6), "{grad:?} vs {autograd:?}");
    }

    #[test]
    fn selected_shaping_modes_by_hand() {
        // logits [0, ln 3] → probabilities [0.25, 0.75]; ΔΦ = [2, −4]. Second row: a tie picks signal 0.
        let logits = [0.0, 3.0f32.ln(), 1.0, 1.0];
        let dphi = [2.0, -4.0, 5.0, 7.0];
        let (mut f, mut choice) = (Vec::new(), Vec::new());
        selected_shaping(&logits, &dphi, 2, SelectShaping::Argmax, &mut f, &mut choice);
        assert_eq!((f.clone(), choice.clone()), (vec![-4.0, 5.0], vec![1, 0]));
        selected_shaping(&logits, &dphi, 2, SelectShaping::Probability, &mut f, &mut choice);
        assert!((f[0] - -3.0).abs() < 1e-6 && (f[1] - 2.5).abs() < 1e-6, "{f:?}");
        selected_shaping(&logits, &dphi, 2, SelectShaping::Mixture, &mut f, &mut choice);
        assert!((f[0] - (0.5 - 3.0)).abs() < 1e-6 && (f[1] - 6.0).abs() < 1e-6, "{f:?}");
    }

}
