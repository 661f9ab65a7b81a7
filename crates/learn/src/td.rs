//! The value learners' equations, as pure functions on the CPU: the bootstrapped return, the TD target
//! (Eq. 2) with the shaping reward F, the TD difference the selector matches, and the losses.
//!
//! Terminal transitions (the paper is silent): the bootstrap γ·V(s′) is masked by (1 − terminated) in
//! both the TD target and δ, and the strategies take φ(s′) = 0 there by default, so δ and ΔΦ agree on
//! what a terminal state is worth. Truncated transitions bootstrap.

use serde::{Deserialize, Serialize};

/// The regression loss of the TD error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TdLoss {
    /// Squared error (the paper's Eq. 2 read as a regression; Keras' `mse`).
    #[default]
    Squared,
    /// Huber with δ = 1 (PyTorch's `smooth_l1_loss`, SB3's DQN default): linear beyond |error| 1.
    Huber,
}

/// The bootstrapped environment return r + γ(1 − terminated)·V(s′), from `discount` = γ(1 − terminated),
/// per transition (`reward`, `discount` `[B]`; `next_value` and `out` `[B]`, or `[B × heads]` row-major
/// for a learner of several value heads); shared by the TD target and the selector's δ.
pub fn bootstrap(reward: &[f32], discount: &[f32], next_value: &[f32], out: &mut Vec<f32>) {
    let heads = next_value.len() / reward.len().max(1);
    out.clear();
    let rows = reward.iter().zip(discount).zip(next_value.chunks_exact(heads.max(1)));
    out.extend(rows.flat_map(|((&r, &g), values)| values.iter().map(move |&v| r + g * v)));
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
            // e·e, not powi(2): the same product, without a libm call per transition.
            errors.map(|e| f64::from(e) * f64::from(e)).sum()
        }
        TdLoss::Huber => {
            grad.extend(errors.clone().map(|e| e.clamp(-1.0, 1.0) / rows));
            errors.map(|e| f64::from(e.abs())).map(|a| if a <= 1.0 { a * a / 2.0 } else { a - 0.5 }).sum()
        }
    };
    sum / q_sa.len() as f64
}

/// The DDPG actor's loss (Lillicrap et al. 2016): −mean Q(s, μ(s)) over the batch, and into `grad` its
/// gradient with respect to each Q(s, μ(s)), −1/B; it reaches the actor through a critic whose
/// parameters take no gradient from it.
pub fn ddpg_actor_loss(q_pi: &[f32], grad: &mut Vec<f32>) -> f64 {
    grad.clear();
    grad.extend(std::iter::repeat_n(-1.0 / q_pi.len() as f32, q_pi.len()));
    -q_pi.iter().map(|&q| f64::from(q)).sum::<f64>() / q_pi.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn losses_and_their_gradients_by_hand() {
        let mut grad = Vec::new();
        // TD: Q = [1, 2], y = [0, 4] → ((1 − 0)² + (2 − 4)²) / 2 = 2.5; ∂/∂Q = 2(Q − y)/B = [1, −2].
        assert_eq!(td_loss(&[1.0, 2.0], &[0.0, 4.0], TdLoss::Squared, &mut grad), 2.5);
        assert_eq!(grad, vec![1.0, -2.0]);
        // Huber: errors [0.5, −2] → (0.5²/2 + (2 − 0.5)) / 2 = 0.8125; gradients [0.5, −1]/2.
        assert_eq!(td_loss(&[1.0, 2.0], &[0.5, 4.0], TdLoss::Huber, &mut grad), 0.8125);
        assert_eq!(grad, vec![0.25, -0.5]);
        // Actor: Q(s, μ(s)) = [1, 3] → −2, gradient −1/B each.
        assert_eq!(ddpg_actor_loss(&[1.0, 3.0], &mut grad), -2.0);
        assert_eq!(grad, vec![-0.5, -0.5]);
    }
}
