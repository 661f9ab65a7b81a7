//! Multi-layer perceptrons whose parameters live in a [`ParamStore`](crate::params::ParamStore), with
//! their forward and backward passes written out.
//!
//! Why not autograd: the parameters are views of one flat tensor, and the backward of each view
//! (`narrow`) allocates a zero tensor the size of *all* parameters and adds into it — a dozen full
//! passes over ~134k floats per DDPG update, more than the matrix products cost. Written out, a layer
//! is one product forward (with its bias) and three backward (weight, bias as a product with a ones
//! row, input), each into a buffer allocated once ([`Pass`]) or straight into the gradient's view, each
//! by [`crate::kernel`] (the fixed-order kernel in portable arithmetic, libtorch's `addmm`/`mm` else).

use rand::Rng;
use tch::{Kind, Tensor};

use crate::kernel;
use crate::matmul::{Layout, Product};
use crate::params::ParamLayout;

/// What the last layer's output goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputActivation {
    /// None (Q values, logits).
    Linear,
    /// `tanh` (a DDPG actor before scaling to the action bounds).
    Tanh,
}

/// A ReLU MLP: the segment indices of each layer's weight and bias, and its widths.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<(usize, usize)>,
    widths: Vec<i64>,
    output: OutputActivation,
}

/// The buffers of one batch through an [`Mlp`], allocated once: each layer's output (after ReLU for
/// hidden layers, before the output activation for the last) and the backward's gradients (at each
/// hidden layer's linear output, and at each layer's input).
#[derive(Debug)]
pub struct Pass {
    outputs: Vec<Tensor>,
    pre_grads: Vec<Tensor>,
    input_grads: Vec<Tensor>,
    ones: Tensor,
    /// The gradient at the last layer's output, as [`Mlp::backward_from`] is handed it.
    upstream: Tensor,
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
        Self { layers, widths: widths.to_vec(), output }
    }

    /// The indices of its parameters' segments in the store (its layers', in order).
    pub fn segments(&self) -> std::ops::Range<usize> {
        let first = self.layers.first().map_or(0, |l| l.0);
        first..self.layers.last().map_or(first, |l| l.1 + 1)
    }

    /// Buffers for batches of `batch` rows.
    pub fn pass(&self, batch: i64) -> Pass {
        let zeros = |w: i64| Tensor::zeros([batch, w], (Kind::Float, tch::Device::Cpu));
        Pass {
            outputs: self.widths[1..].iter().map(|&w| zeros(w)).collect(),
            pre_grads: self.widths[1..self.widths.len() - 1].iter().map(|&w| zeros(w)).collect(),
            input_grads: self.widths[..self.widths.len() - 1].iter().map(|&w| zeros(w)).collect(),
            ones: Tensor::ones([1, batch], (Kind::Float, tch::Device::Cpu)),
            upstream: zeros(*self.widths.last().expect("an MLP has layers")),
        }
    }

    /// `x` (`B × inputs`) through the network with the parameter `views` of a store (online, frozen or
    /// target; see [`crate::params::ParamStore::online_views`]), output activation applied. Builds an
    /// autograd graph when the views carry gradients (ASR's gradient alignments need one).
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

    /// `x` through the network into `pass`'s buffers, without autograd; returns the last layer's linear
    /// output (the caller applies the output activation, whose derivative it owns).
    pub fn forward_into<'p>(&self, views: &[Tensor], x: &Tensor, pass: &'p mut Pass) -> &'p Tensor {
        let last = self.layers.len() - 1;
        for (i, &(w, b)) in self.layers.iter().enumerate() {
            let (done, rest) = pass.outputs.split_at_mut(i);
            let input = if i == 0 { x } else { &done[i - 1] };
            let out = &mut rest[0];
            // out = b + input · Wᵀ, broadcasting the bias over the rows.
            kernel::linear_out(out, &views[b], input, &views[w]);
            if i < last {
                kernel::relu_(out);
            }
        }
        &pass.outputs[last]
    }

    /// Back-propagates `grad_out` (`B × outputs`, the gradient of the loss with respect to the last
    /// layer's linear output of the [`Mlp::forward_into`] that filled `pass` from `x`). Writes the
    /// parameter gradients into `grads` (views of the gradient, as [`Mlp::forward`]'s views are of the
    /// parameters) when given, and returns the gradient with respect to `x` when `input_grad`.
    pub fn backward<'p>(
        &self,
        views: &[Tensor],
        x: &Tensor,
        pass: &'p mut Pass,
        grad_out: &Tensor,
        grads: Option<&[Tensor]>,
        input_grad: bool,
    ) -> Option<&'p Tensor> {
        let last = self.layers.len() - 1;
        for i in (0..=last).rev() {
            let (w, b) = self.layers[i];
            // The gradient at this layer's linear output: from the caller, or the next layer's input
            // gradient through the ReLU (zero where the output was clamped).
            let g = if i < last {
                let (from_above, output) = (&pass.input_grads[i + 1], &pass.outputs[i]);
                kernel::relu_backward_out(&pass.pre_grads[i], from_above, output);
                &pass.pre_grads[i]
            } else {
                grad_out
            };
            let input = if i == 0 { x } else { &pass.outputs[i - 1] };
            if let Some(grads) = grads {
                // ∂L/∂W = gᵀ · input (`outputs × inputs`); ∂L/∂b = 1ᵀ · g.
                kernel::mm_tn_out(&grads[w], g, input);
                kernel::column_sums_out(&grads[b], &pass.ones, g);
            }
            if i > 0 || input_grad {
                kernel::mm_out(&pass.input_grads[i], g, &views[w]);
            }
        }
        input_grad.then_some(&pass.input_grads[0])
    }

    /// [`Mlp::backward`] from the gradient `upstream` (the batch's rows, one value per output), copied
    /// into the pass's own buffer: no tensor made per update.
    pub fn backward_from<'p>(
        &self,
        views: &[Tensor],
        x: &Tensor,
        pass: &'p mut Pass,
        upstream: &[f32],
        grads: Option<&[Tensor]>,
        input_grad: bool,
    ) -> Option<&'p Tensor> {
        kernel::copy_into(&pass.upstream, upstream);
        let upstream = pass.upstream.shallow_clone();
        self.backward(views, x, pass, &upstream, grads, input_grad)
    }

    /// Scales this network's gradients in `grads` (views as [`Mlp::backward`] writes) down to L2 norm
    /// `max_norm` when longer: PyTorch's `clip_grad_norm_`, factor max_norm / (norm + 1e-6) capped at 1,
    /// with the norm summed in double precision. A non-finite norm makes the gradient non-finite, which
    /// the all-or-nothing Adam step then refuses, as PyTorch's default leaves NaN in the gradient.
    pub fn clip_grad_norm(&self, grads: &[Tensor], max_norm: f64) {
        let parts = || self.layers.iter().flat_map(|&(w, b)| [w, b]);
        let squares: f64 = parts().map(|i| grads[i].square().sum(Kind::Double).double_value(&[])).sum();
        let factor = max_norm / (squares.sqrt() + 1e-6);
        if factor.is_nan() || factor < 1.0 {
            for i in parts() {
                let _ = grads[i].shallow_clone().g_mul_scalar_(factor);
            }
        }
    }

    /// The matrix products of a pass over `batch` rows, in the layouts it computes them: the forward's,
    /// and with `backward` the weight, bias and (where needed) input gradients' of [`Mlp::backward`].
    pub fn products(&self, batch: i64, backward: Backward) -> Vec<Product> {
        let product = |m, k, n, layout| Product { m, k, n, layout };
        let layers: Vec<(i64, i64)> = self.widths.windows(2).map(|w| (w[0], w[1])).collect();
        let mut out: Vec<Product> =
            layers.iter().map(|&(i, o)| product(batch, i, o, Layout::RightTransposed)).collect();
        for (l, &(i, o)) in layers.iter().enumerate() {
            let input_gradient = product(batch, o, i, Layout::Plain);
            match backward {
                Backward::None => {}
                Backward::Weights => {
                    out.extend([product(o, batch, i, Layout::LeftTransposed), product(1, batch, o, Layout::Plain)]);
                    if l > 0 {
                        out.push(input_gradient);
                    }
                }
                Backward::Input => out.push(input_gradient),
            }
        }
        out
    }
}

/// Which gradients a pass computes, for counting its products.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backward {
    /// Forward only.
    None,
    /// Parameter gradients (and the hidden layers' input gradients on the way).
    Weights,
    /// The network input's gradient only (a frozen network).
    Input,
}

impl Pass {
    /// The last layer's linear output of the latest [`Mlp::forward_into`].
    pub fn output(&self) -> &Tensor {
        self.outputs.last().expect("an MLP has layers")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{AdamConfig, ParamStore};
    use rand::SeedableRng;

    /// The written-out passes give what autograd gives, for the parameters and the input.
    #[test]
    fn backward_matches_autograd() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut layout = ParamLayout::default();
        let mlp = Mlp::build(&mut layout, "n", &[3, 5, 4, 2], OutputActivation::Linear, 0.1, &mut rng);
        let store = ParamStore::new(layout, AdamConfig::default(), false);
        let x = Tensor::from_slice(&[0.5f32, -1.0, 2.0, 0.1, 0.2, -0.3, -2.0, 1.5, 0.7, 0.0, 0.4, -0.8]).view([4, 3]);
        let upstream = Tensor::from_slice(&[1.0f32, -0.5, 0.25, 2.0, -1.0, 0.0, 0.3, 0.6]).view([4, 2]);
        let x_leaf = x.copy().set_requires_grad(true);
        let reference = mlp.forward(store.online_views(), &x_leaf);
        (&reference * &upstream).sum(Kind::Float).backward();
        let param_grad = store.flat().grad();

        let mut pass = mlp.pass(4);
        let grads = tch::no_grad(|| {
            let out = mlp.forward_into(store.frozen_views(), &x, &mut pass).copy();
            assert!(out.allclose(&reference.detach(), 1e-6, 1e-6, false));
            let grad = store.flat().zeros_like();
            let views: Vec<Tensor> = (0..6).map(|i| store.segment(i).view(&grad)).collect();
            let input = mlp.backward(store.frozen_views(), &x, &mut pass, &upstream, Some(&views), true).unwrap();
            assert!(input.allclose(&x_leaf.grad(), 1e-6, 1e-6, false), "input gradient");
            grad
        });
        assert!(grads.allclose(&param_grad, 1e-6, 1e-6, false), "{grads} vs {param_grad}");
    }
}
