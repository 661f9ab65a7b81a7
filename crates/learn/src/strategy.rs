//! The paper's equations and the reward-adaptation strategies, as pure functions on tensors.
//!
//! Shapes: B transitions, n signals. `dphi` is ΔΦ (`B × n`), ΔΦᵢ = γ·φᵢ(s′)·(1 − terminated) − φᵢ(s),
//! computed when the batch is staged ([`crate::replay::ReplayBuffer::stage`]).
//!
//! Choices where the paper is silent, made here:
//! - **Terminal transitions**: the bootstrap γ·V(s′) is masked by (1 − terminated) in both the TD target
//!   and the selector's TD difference δ, and φ(s′) = 0 there, so δ and ΔΦ agree on what a terminal
//!   state is worth. Truncated transitions bootstrap.
//! - **Which values form δ**: the ones the update already computed: Q(s, a) of the online network, and
//!   the bootstrap the TD target uses (the online network's max for DQN without a target network, the
//!   target networks' Q′(s′, μ′(s′)) for DDPG), so the selector costs no extra forward pass.
//! - **Scale**: δ is compared with the shaping term as applied, scale·ΔΦᵢ.
//! - **Eq. 6's denominator**: by default |scale·ΔΦᵢ| + c, the same discounted difference as the numerator
//!   (the paper prints |φᵢ(s′) − φᵢ(s)|; with γ ≥ 0.95 the two differ by at most 5 % of φ(s′));
//!   `denominator = "printed"` stages the undiscounted difference for it instead.

use tch::{Kind, Tensor};

use rewardmux_actor::config::{AsrMode, SelectShaping, TdLoss};

/// The bootstrapped environment return r + γ(1 − terminated)·V(s′), from `discount` = γ(1 − terminated),
/// per transition (all `[B]`); shared by the TD target and the selector's δ.
pub fn bootstrap(reward: &[f32], discount: &[f32], next_value: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend(reward.iter().zip(discount).zip(next_value).map(|((&r, &g), &v)| r + g * v));
}

/// TD target y = r + F + γ(1 − terminated)·V(s′) (Eq. 2), from the bootstrap and F (all `[B]`).
pub fn td_target(bootstrap: &[f32], shaping: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend(bootstrap.iter().zip(shaping).map(|(&b, &f)| b + f));
}

/// The TD difference δ = r + γ(1 − terminated)·V(s′) − Q(s, a) that the selector matches (Section 4.1),
/// all `[B]`.
pub fn td_difference(bootstrap: &[f32], q_sa: &[f32], out: &mut Vec<f32>) {
    out.clear();
    out.extend(bootstrap.iter().zip(q_sa).map(|(&b, &q)| b - q));
}

/// The selector's target (Eq. 6, Algorithm 1 lines 9–10), the whole equation: for each transition the
/// index of the signal minimising |δ − ΔΦᵢ| / (|Dᵢ| + c) (first on ties). `delta` has B values; `dphi`
/// is `B × n`, row-major, as applied (λΔΦᵢ); `denominator` (`B × n`) is the difference Dᵢ of the
/// denominator: `dphi` itself by default, the undiscounted λ(φᵢ(s′) − φᵢ(s)) as the paper prints it;
/// `c` the paper's small constant. Computed on the CPU: B·n is tiny, and each libtorch operation it
/// replaces costs more than the whole loop. (The reciprocal is taken first and multiplied, as the
/// committed runs computed it, so they reproduce bit for bit.)
pub fn selector_targets(delta: &[f32], dphi: &[f32], denominator: &[f32], c: f32, out: &mut Vec<i64>) {
    let n = (dphi.len() / delta.len().max(1)).max(1);
    out.clear();
    out.extend(delta.iter().zip(dphi.chunks_exact(n).zip(denominator.chunks_exact(n))).map(|(&d, (row, den))| {
        let distances = row.iter().zip(den).map(|(&p, &q)| (d - p).abs() * (1.0 / (q.abs() + c)));
        first_extreme(distances, |candidate, best| candidate < best)
    }));
}

/// The TD loss (Eq. 2 as a regression) of the errors e = Q(s, a) − y, and into `grad` its gradient with
/// respect to Q(s, a). Squared: mean e², gradient 2e/B. Huber (δ = 1): mean of e²/2 where |e| ≤ 1 and
/// |e| − 1/2 beyond, gradient clamp(e, −1, 1)/B. The target takes no gradient.
pub fn td_loss(q_sa: &[f32], target: &[f32], loss: TdLoss, grad: &mut Vec<f32>) -> f64 {
    let rows = q_sa.len() as f32;
    let errors = q_sa.iter().zip(target).map(|(&q, &y)| q - y);
    grad.clear();
    let sum: f64 = match loss {
        TdLoss::Squared => {
            grad.extend(errors.clone().map(|e| 2.0 / rows * e));
            errors.map(|e| f64::from(e).powi(2)).sum()
        }
        TdLoss::Huber => {
            grad.extend(errors.clone().map(|e| e.clamp(-1.0, 1.0) / rows));
            errors.map(|e| f64::from(e.abs())).map(|a| if a <= 1.0 { a * a / 2.0 } else { a - 0.5 }).sum()
        }
    };
    sum / q_sa.len() as f64
}

/// The selector's loss (Algorithm 1, line 11): the batch mean of the cross-entropy of its logits
/// (`B × n`, row-major) toward the Eq. 6 targets, and into `grad` its gradient with respect to the
/// logits, (softmax − one-hot)/B.
pub fn selector_loss(logits: &[f32], targets: &[i64], n: usize, grad: &mut Vec<f32>) -> f64 {
    let rows = targets.len();
    grad.clear();
    let mut loss = 0.0;
    for (row, &target) in logits.chunks_exact(n).zip(targets) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let weights: Vec<f32> = row.iter().map(|&l| (l - max).exp()).collect();
        let total: f32 = weights.iter().sum();
        loss += f64::from(total.ln() + max - row[target as usize]);
        grad.extend(weights.iter().enumerate().map(|(k, &w)| {
            let p = w / total;
            (if k as i64 == target { p - 1.0 } else { p }) / rows as f32
        }));
    }
    loss / rows as f64
}

/// The DDPG actor's loss (Lillicrap et al. 2016): −mean Q(s, μ(s)) over the batch, and into `grad` its
/// gradient with respect to each Q(s, μ(s)), −1/B; it reaches the actor through a critic whose
/// parameters take no gradient from it.
pub fn ddpg_actor_loss(q_pi: &[f32], grad: &mut Vec<f32>) -> f64 {
    grad.clear();
    grad.extend(std::iter::repeat_n(-1.0 / q_pi.len() as f32, q_pi.len()));
    -q_pi.iter().map(|&q| f64::from(q)).sum::<f64>() / q_pi.len() as f64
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

/// ASR weights from the alignment of each signal's TD-loss gradient with the environment reward's
/// (cosine similarities, one per signal): `Selection` is one-hot on the best aligned; `Shrinking` keeps
/// the positive alignments and L2-normalises them (all zero when none is positive: no shaping helps).
pub fn asr_weights(alignments: &[f32], mode: AsrMode) -> Vec<f32> {
    let mut weights = vec![0.0; alignments.len()];
    match mode {
        AsrMode::Selection => {
            let best = alignments.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i);
            if let Some(best) = best {
                weights[best] = 1.0;
            }
        }
        AsrMode::Shrinking => {
            let norm = alignments.iter().map(|a| a.max(0.0).powi(2)).sum::<f32>().sqrt();
            if norm > 0.0 {
                for (w, a) in weights.iter_mut().zip(alignments) {
                    *w = a.max(0.0) / norm;
                }
            }
        }
    }
    weights
}

/// Fu et al. (2019) re-implemented: the cosine between ∇θ of the TD loss whose reward is signal i's
/// ΔΦᵢ alone and ∇θ of the TD loss with the environment reward r, for every signal. `q_sa` `[B]` must
/// still hold its graph to `params`; the other tensors are detached. Costs n + 1 backward passes.
pub fn gradient_alignments(
    params: &Tensor,
    q_sa: &Tensor,
    reward: &Tensor,
    discount: &Tensor,
    next_value: &Tensor,
    dphi: &Tensor,
) -> Vec<f32> {
    let gradient = |r: &Tensor| {
        let y = r.addcmul(discount, next_value).detach();
        let loss = q_sa.mse_loss(&y, tch::Reduction::Mean);
        Tensor::run_backward(&[loss], &[params], true, false).remove(0)
    };
    let g_env = gradient(reward);
    let env_norm = g_env.norm().double_value(&[]);
    (0..dphi.size()[1])
        .map(|i| {
            let g = gradient(&dphi.select(1, i));
            let denom = env_norm * g.norm().double_value(&[]);
            if denom > 0.0 { ((&g * &g_env).sum(Kind::Float).double_value(&[]) / denom) as f32 } else { 0.0 }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    fn values(x: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(x.to_kind(Kind::Float).flatten(0, -1)).unwrap()
    }

    #[test]
    fn td_target_and_difference_by_hand() {
        // r = 1, F = 0.5, γ = 0.9 not terminal / terminal, V(s′) = 2, Q(s, a) = 1.5.
        let (mut boot, mut y, mut delta) = (Vec::new(), Vec::new(), Vec::new());
        bootstrap(&[1.0, 1.0], &[0.9, 0.0], &[2.0, 2.0], &mut boot);
        td_target(&boot, &[0.5, 0.5], &mut y);
        assert_eq!(y, vec![1.0 + 0.5 + 1.8, 1.5]);
        td_difference(&boot, &[1.5, 1.5], &mut delta);
        assert!((delta[0] - 1.3).abs() < 1e-6 && (delta[1] - -0.5).abs() < 1e-6, "{delta:?}");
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
        selector_targets(&delta, &dphi, &dphi, 0.001, &mut target);
        assert_eq!(target, vec![0, 1, 0, 1]);
        // c keeps a zero ΔΦ finite: δ = 0.01, ΔΦ = [0, 0.02]: distances 0.01/0.001 = 10 and
        // 0.01/0.021 ≈ 0.48 → signal 1. Equal distances (δ = 0, ΔΦ = ±1) pick the first.
        selector_targets(&[0.01], &[0.0, 0.02], &[0.0, 0.02], 0.001, &mut target);
        assert_eq!(target, vec![1]);
        selector_targets(&[0.0], &[1.0, -1.0], &[1.0, -1.0], 0.001, &mut target);
        assert_eq!(target, vec![0]);
        // The printed denominator changes the pick: δ = 1, ΔΦ = [0.5, 2] with undiscounted differences
        // [0.5, 0.1] (signal 1's φ(s′) is large, so γ matters): 0.5/0.501 ≈ 0.998 and 1/0.101 ≈ 9.9
        // → signal 0, where the discounted denominator picked 1 above.
        selector_targets(&[1.0], &[0.5, 2.0], &[0.5, 0.1], 0.001, &mut target);
        assert_eq!(target, vec![0]);
    }

    #[test]
    fn losses_and_their_gradients_by_hand() {
        let mut grad = Vec::new();
        // TD: Q = [1, 2], y = [0, 4] → ((1 − 0)² + (2 − 4)²) / 2 = 2.5; ∂/∂Q = 2(Q − y)/B = [1, −2].
        assert_eq!(td_loss(&[1.0, 2.0], &[0.0, 4.0], TdLoss::Squared, &mut grad), 2.5);
        assert_eq!(grad, vec![1.0, -2.0]);
        // Huber: errors [0.5, −2] → (0.5²/2 + (2 − 0.5)) / 2 = 0.8125; gradients [0.5, −1]/2.
        assert_eq!(td_loss(&[1.0, 2.0], &[0.5, 4.0], TdLoss::Huber, &mut grad), 0.8125);
        assert_eq!(grad, vec![0.25, -0.5]);
        // Cross-entropy: logits [0, ln 3] (probabilities [0.25, 0.75]), targets 1 and 0 → the mean of
        // −ln 0.75 and −ln 0.25; gradients (p − one-hot)/2.
        let logits = [0.0, 3.0f32.ln(), 0.0, 3.0f32.ln()];
        let ce = selector_loss(&logits, &[1, 0], 2, &mut grad);
        assert!((ce - (-(0.75f64.ln()) - 0.25f64.ln()) / 2.0).abs() < 1e-6, "{ce}");
        let expected = [0.125, -0.125, -0.375, 0.375];
        assert!(grad.iter().zip(expected).all(|(g, e)| (g - e).abs() < 1e-6), "{grad:?}");
        // Actor: Q(s, μ(s)) = [1, 3] → −2, gradient −1/B each.
        assert_eq!(ddpg_actor_loss(&[1.0, 3.0], &mut grad), -2.0);
        assert_eq!(grad, vec![-0.5, -0.5]);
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

    #[test]
    fn asr_weight_modes() {
        assert_eq!(asr_weights(&[0.1, 0.7, -0.3], AsrMode::Selection), vec![0.0, 1.0, 0.0]);
        let w = asr_weights(&[0.3, 0.4, -0.5], AsrMode::Shrinking);
        assert!((w[0] - 0.6).abs() < 1e-6 && (w[1] - 0.8).abs() < 1e-6 && w[2] == 0.0, "{w:?}");
        assert_eq!(asr_weights(&[-0.3, -0.1], AsrMode::Shrinking), vec![0.0, 0.0]);
    }

    #[test]
    fn gradient_alignment_sees_a_signal_equal_to_the_reward() {
        // q = θ·x with θ = 0, so ∇θ of the TD loss is −(2/B)·Σ y·x: a signal whose ΔΦ equals r has the
        // environment gradient exactly (cosine 1); its negation points the other way (cosine −1).
        let params = t(&[0.0, 0.0]).set_requires_grad(true);
        let x = t(&[1.0, 2.0, -1.0, 0.5]).view([2, 2]);
        let q = x.mv(&params);
        let r = t(&[1.0, -2.0]);
        let dphi = Tensor::stack(&[r.shallow_clone(), -&r], 1);
        let zeros = t(&[0.0, 0.0]);
        let a = gradient_alignments(&params, &q, &r, &zeros, &zeros, &dphi);
        assert!((a[0] - 1.0).abs() < 1e-5 && (a[1] - -1.0).abs() < 1e-5, "{a:?}");
    }
}
