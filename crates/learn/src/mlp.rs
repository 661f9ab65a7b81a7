//! Multi-layer perceptrons whose parameters live in a [`ParamStore`](crate::params::ParamStore).

use rand::Rng;
use tch::Tensor;

use crate::params::ParamLayout;

/// What the last layer's output goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputActivation {
    /// None (Q values, logits).
    Linear,
    /// `tanh` (a DDPG actor before scaling to the action bounds).
    Tanh,
}

/// A ReLU MLP: the segment indices of each layer's weight and bias.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<(usize, usize)>,
    output: OutputActivation,
}

impl Mlp {
    /// Adds layers of `widths` (input first, output last) to `layout` under `name` (layers `name.0`,
    /// `name.2`, …, as PyTorch's `nn.Sequential` of Linear/ReLU would name them).
    pub fn build(
        layout: &mut ParamLayout,
        name: &str,
        widths: &[i64],
        output: OutputActivation,
        lr: f32,
        rng: &mut impl Rng,
    ) -> Self {
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| layout.add_linear(&format!("{name}.{}", 2 * i), w[0], w[1], lr, rng))
            .collect();
        Self { layers, output }
    }

    /// `x` (`B × inputs`) through the network with the parameter `views` of a store (online, frozen or
    /// target; see [`crate::params::ParamStore::online_views`]).
    pub fn forward(&self, views: &[Tensor], x: &Tensor) -> Tensor {
        let last = self.layers.len() - 1;
        let mut h = x.shallow_clone();
        for (i, &(w, b)) in self.layers.iter().enumerate() {
            h = h.linear(&views[w], Some(&views[b]));
            if i < last {
                h = h.relu();
            }
        }
        match self.output {
            OutputActivation::Linear => h,
            OutputActivation::Tanh => h.tanh(),
        }
    }
}
