//! SAC's policy samples on the CPU: the action bounds it squashes into, and one batch of tanh-Gaussian
//! samples with their log-probabilities.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tch::Tensor;

use super::LOG_STD;

/// The action bounds as the update squashes into them: a = tanh(u)·half + mid.
pub(super) struct Squash {
    pub half: Vec<f32>,
    pub mid: Vec<f32>,
    pub half_t: Tensor,
    pub mid_t: Tensor,
}

impl Squash {
    pub fn of(bounds: &[(f32, f32)]) -> Self {
        let half: Vec<f32> = bounds.iter().map(|(l, h)| (h - l) / 2.0).collect();
        let mid: Vec<f32> = bounds.iter().map(|(l, h)| (h + l) / 2.0).collect();
        let (half_t, mid_t) = (Tensor::from_slice(&half), Tensor::from_slice(&mid));
        Self { half, mid, half_t, mid_t }
    }

    pub fn dims(&self) -> usize {
        self.half.len()
    }
}

/// One batch of policy samples on the CPU, from the policy's outputs (`B × 2A`: means, then log σ
/// before squashing) and standard normal draws ε (`B × A`).
#[derive(Default)]
pub(super) struct Samples {
    pub eps: Vec<f32>,
    pub outputs: Vec<f32>,
    /// The action a, tanh(u), σ (`B × A`) and log π(a|s) (`B`).
    pub action: Vec<f32>,
    pub tanh: Vec<f32>,
    pub std: Vec<f32>,
    pub log_pi: Vec<f32>,
}

impl Samples {
    /// Fills `eps` with `B × A` draws from `rng`.
    pub fn draw(&mut self, rows: usize, dims: usize, rng: &mut ChaCha8Rng) {
        self.eps.clear();
        self.eps.extend((0..rows * dims).map(|_| StandardNormal.sample(rng)).map(|n: f64| n as f32));
    }

    /// u = μ + σε, a = tanh(u)·half + mid, and log π(a|s) = Σⱼ log N(uⱼ; μⱼ, σⱼ) − log(halfⱼ(1 − tanh²uⱼ) + 10⁻⁶)
    /// (CleanRL's change of variables), from `outputs`.
    pub fn sample(&mut self, squash: &Squash) {
        let a = squash.dims();
        let (log_min, log_max) = (LOG_STD.0 as f32, LOG_STD.1 as f32);
        let rows = self.eps.len() / a;
        let half_log_two_pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        self.action.clear();
        self.tanh.clear();
        self.std.clear();
        self.log_pi.clear();
        for r in 0..rows {
            let (mean, pre_log_std) = self.outputs[r * 2 * a..(r + 1) * 2 * a].split_at(a);
            let mut log_pi = 0.0;
            for j in 0..a {
                let log_std = log_min + 0.5 * (log_max - log_min) * (pre_log_std[j].tanh() + 1.0);
                let (std, eps) = (log_std.exp(), self.eps[r * a + j]);
                let t = (mean[j] + std * eps).tanh();
                log_pi += -0.5 * eps * eps - log_std - half_log_two_pi - (squash.half[j] * (1.0 - t * t) + 1e-6).ln();
                self.action.push(t * squash.half[j] + squash.mid[j]);
                self.tanh.push(t);
                self.std.push(std);
            }
            self.log_pi.push(log_pi);
        }
    }
}
