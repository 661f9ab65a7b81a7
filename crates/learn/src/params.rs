//! All trainable parameters of an agent in one flat tensor, with one Adam over it.
//!
//! libtorch's per-operation overhead (~8 µs here) dominates small-network updates, so every network an
//! agent trains (Q or critic, actor, selector) lives in one contiguous leaf tensor. A single backward
//! gives one flat gradient, and Adam is one pass on the host over all networks together, whatever their
//! number of layers; each network keeps its own learning rate through a per-element rate tensor.
//! Target networks are a second flat tensor, so a Polyak update is one `lerp_`.
//!
//! The per-parameter views (`narrow` + `view`, two operations each) are made once and reused by every
//! update: they share the flat tensor's storage, so in-place Adam steps show through them, and their
//! autograd nodes save no tensors, so each backward can pass through them again.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::LearnError;

mod adam;

/// How network parameters start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkInit {
    /// PyTorch's `nn.Linear`: weights and biases uniform in ±1/√fan_in.
    #[default]
    Pytorch,
    /// Keras' default (the paper used TensorFlow 2.1): Glorot-uniform weights in ±√(6/(fan_in + fan_out)),
    /// zero biases.
    GlorotUniform,
}

/// Where one named parameter (a weight matrix or bias) sits in the flat tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Name as saved, e.g. `q.0.weight` (PyTorch's `nn.Sequential` naming).
    pub name: String,
    /// First element in the flat tensor.
    pub offset: i64,
    /// Shape of the parameter.
    pub shape: Vec<i64>,
}

impl Segment {
    /// Number of elements.
    pub fn numel(&self) -> i64 {
        self.shape.iter().product()
    }

    /// Its elements' indices in the flat tensor.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset as usize..(self.offset + self.numel()) as usize
    }

    /// This parameter as a view into `flat` (the online, a target, or a detached copy of the parameters).
    pub fn view(&self, flat: &Tensor) -> Tensor {
        flat.narrow(0, self.offset, self.numel()).view(self.shape.as_slice())
    }
}

/// Builds the layout: networks are added layer by layer, each with its learning rate.
#[derive(Debug, Default)]
pub struct ParamLayout {
    segments: Vec<Segment>,
    init: Vec<f32>,
    lr: Vec<f32>,
    scheme: NetworkInit,
}

impl ParamLayout {
    /// An empty layout whose linear layers start as `scheme` says.
    pub fn new(scheme: NetworkInit) -> Self {
        Self { scheme, ..Self::default() }
    }

    /// Adds a linear layer `out × in` weight and `out` bias, initialised by the layout's scheme
    /// (PyTorch's `nn.Linear` by default), and returns the indices of its two segments.
    pub fn add_linear(
        &mut self,
        name: &str,
        inputs: i64,
        outputs: i64,
        lr: f32,
        rng: &mut impl rand::Rng,
    ) -> (usize, usize) {
        let (weight_bound, bias_bound) = match self.scheme {
            NetworkInit::Pytorch => (1.0 / (inputs as f32).sqrt(), 1.0 / (inputs as f32).sqrt()),
            NetworkInit::GlorotUniform => ((6.0 / (inputs + outputs) as f32).sqrt(), 0.0),
        };
        let mut uniform = |bound: f32| if bound > 0.0 { rng.random_range(-bound..bound) } else { 0.0 };
        let weight = self.add(&format!("{name}.weight"), vec![outputs, inputs], lr, || uniform(weight_bound));
        let bias = self.add(&format!("{name}.bias"), vec![outputs], lr, || uniform(bias_bound));
        (weight, bias)
    }

    /// Adds a parameter of `shape` whose every element starts at `value` (a learned scalar, as SAC's
    /// log α), and returns its segment's index.
    pub fn add_constant(&mut self, name: &str, shape: Vec<i64>, lr: f32, value: f32) -> usize {
        self.add(name, shape, lr, || value)
    }

    fn add(&mut self, name: &str, shape: Vec<i64>, lr: f32, mut init: impl FnMut() -> f32) -> usize {
        let segment = Segment { name: name.to_owned(), offset: self.init.len() as i64, shape };
        let n = segment.numel() as usize;
        self.init.extend((0..n).map(|_| init()));
        self.lr.extend(std::iter::repeat_n(lr, n));
        self.segments.push(segment);
        self.segments.len() - 1
    }
}

/// Adam's hyperparameters (Kingma & Ba 2015), PyTorch's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

/// The parameters, their Adam state and optional target copy.
#[derive(Debug)]
pub struct ParamStore {
    segments: Vec<Segment>,
    /// The online parameters: a leaf that requires grad.
    flat: Tensor,
    /// Polyak-averaged copy (target networks), if the agent uses one.
    target: Option<Tensor>,
    /// Adam's state and the per-element learning rate, on the host: one fused pass updates them.
    lr: Vec<f32>,
    exp_avg: Vec<f32>,
    exp_avg_sq: Vec<f32>,
    /// Where a step writes the new moments (swapped with the moments once it is taken).
    spare_exp_avg: Vec<f32>,
    spare_exp_avg_sq: Vec<f32>,
    /// Where a step writes the new parameters, copied over them once it is taken.
    host_params: Vec<f32>,
    /// Adam steps each segment took: all alike but where a learner holds some (TD3's delayed actor),
    /// whose bias correction then counts its own steps, as a separate PyTorch optimiser would.
    steps: Vec<i64>,
    adam: AdamConfig,
    online_views: Vec<Tensor>,
    frozen_views: Vec<Tensor>,
    target_views: Vec<Tensor>,
    /// The gradient of every parameter, written by the passes of [`crate::mlp::Mlp::backward`].
    grad: Tensor,
    grad_views: Vec<Tensor>,
}

impl ParamStore {
    /// Materialises `layout`; `with_target` adds a target copy equal to the initial parameters.
    pub fn new(layout: ParamLayout, adam: AdamConfig, with_target: bool) -> Self {
        let flat = Tensor::from_slice(&layout.init).set_requires_grad(true);
        let target = with_target.then(|| flat.detach().copy());
        let views_of = |t: &Tensor| layout.segments.iter().map(|s| s.view(t)).collect::<Vec<_>>();
        let online_views = views_of(&flat);
        let frozen_views = views_of(&flat.detach());
        let target_views = target.as_ref().map(views_of).unwrap_or_default();
        let grad = flat.detach().zeros_like();
        let grad_views = views_of(&grad);
        Self {
            online_views,
            frozen_views,
            target_views,
            grad,
            grad_views,
            exp_avg: vec![0.0; layout.lr.len()],
            exp_avg_sq: vec![0.0; layout.lr.len()],
            spare_exp_avg: vec![0.0; layout.lr.len()],
            spare_exp_avg_sq: vec![0.0; layout.lr.len()],
            host_params: vec![0.0; layout.lr.len()],
            steps: vec![0; layout.segments.len()],
            segments: layout.segments,
            lr: layout.lr,
            flat,
            target,
            adam,
        }
    }

    /// The online parameters (requires grad).
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// Views of the online parameters, one per segment (gradients flow to the flat tensor).
    pub fn online_views(&self) -> &[Tensor] {
        &self.online_views
    }

    /// Views of the online parameters without gradient (a network used, not trained, by a loss).
    pub fn frozen_views(&self) -> &[Tensor] {
        &self.frozen_views
    }

    /// Views of the target parameters; panics if the store has none.
    pub fn target_views(&self) -> &[Tensor] {
        assert!(self.target.is_some(), "agent was built without target networks");
        &self.target_views
    }

    /// The segment at `index`.
    pub fn segment(&self, index: usize) -> &Segment {
        &self.segments[index]
    }

    /// Overwrites the online values of the segment at `index` (a number kept beside the networks
    /// that takes no gradient and no learning rate, as the confidence rule's head scales).
    pub(crate) fn overwrite(&self, index: usize, values: &[f32]) {
        let mut view = self.segments[index].view(&self.flat);
        tch::no_grad(|| view.copy_(&Tensor::from_slice(values).view(self.segments[index].shape.as_slice())));
    }

    /// The gradient the latest backward passes wrote (all parameters, flat).
    pub fn grad(&self) -> &Tensor {
        &self.grad
    }

    /// Views of the gradient, one per segment, for the backward passes to write into.
    pub fn grad_views(&self) -> &[Tensor] {
        &self.grad_views
    }

    /// Backpropagates `loss` with autograd into the gradient and takes an Adam step (for losses
    /// without a written-out backward); returns whether the step was taken (see [`ParamStore::adam_step`]).
    pub fn minimize(&mut self, loss: &Tensor) -> bool {
        self.flat.zero_grad();
        loss.backward();
        tch::no_grad(|| self.grad.copy_(&self.flat.grad()));
        self.adam_step(0..0)
    }

    /// One Adam step with bias correction on the gradient the backward passes wrote:
    /// m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², θ ← θ − lr·√(1−β₂ᵗ)/(1−β₁ᵗ) · m / (√v + ε·√(1−β₂ᵗ)).
    ///
    /// One pass on the host over every parameter, reading the gradient and the parameters where libtorch
    /// keeps them and writing the parameters back once: libtorch has no fused Adam that tch exposes, and
    /// its unfused form is seven passes over the parameters plus allocations, which cost as much as the
    /// matrix products.
    ///
    /// The step is all or nothing: when any new moment or parameter would not be finite (a non-finite
    /// or overflowing gradient, an absurd learning rate), nothing changes and it returns `false`, so
    /// the parameters and moments never hold a NaN or an infinity that the next update would spread.
    /// The segments in `held` take no step: their parameters, moments and step count stay as they are.
    pub fn adam_step(&mut self, held: std::ops::Range<usize>) -> bool {
        let AdamConfig { beta1, beta2, eps } = self.adam;
        let flat = self.flat.detach();
        let (beta1_f, beta2_f) = (beta1 as f32, beta2 as f32);
        // One pass, reading the gradient and the parameters in place: the new parameters into the host
        // copy and the new moments into the spare moments, all discarded if the step is refused; kept,
        // the spare moments become the moments and the host copy is written over the parameters.
        let finite = crate::kernel::read_in_place([&self.grad, &flat], |[grad, theta]| {
            let mut finite = true;
            // The bias corrections of the latest step count: segments mostly share one.
            let mut corrections: Option<(i64, f64, f64)> = None;
            for (i, segment) in self.segments.iter().enumerate() {
                let range = segment.range();
                if held.contains(&i) {
                    self.host_params[range.clone()].copy_from_slice(&theta[range.clone()]);
                    self.spare_exp_avg[range.clone()].copy_from_slice(&self.exp_avg[range.clone()]);
                    self.spare_exp_avg_sq[range.clone()].copy_from_slice(&self.exp_avg_sq[range]);
                    continue;
                }
                let steps = self.steps[i] + 1;
                if corrections.is_none_or(|c| c.0 != steps) {
                    let bias2_sqrt = (1.0 - beta2.powi(steps as i32)).sqrt();
                    corrections = Some((steps, 1.0 - beta1.powi(steps as i32), bias2_sqrt));
                }
                let (_, bias1, bias2_sqrt) = corrections.expect("set just above");
                let (scale, eps) = ((-bias2_sqrt / bias1) as f32, (eps * bias2_sqrt) as f32);
                let constants = adam::StepConstants { beta1: beta1_f, beta2: beta2_f, scale, eps };
                let elements = adam::Segment {
                    m: &self.exp_avg[range.clone()],
                    v: &self.exp_avg_sq[range.clone()],
                    theta: &theta[range.clone()],
                    theta_new: &mut self.host_params[range.clone()],
                    grad: &grad[range.clone()],
                    lr: &self.lr[range.clone()],
                    m_new: &mut self.spare_exp_avg[range.clone()],
                    v_new: &mut self.spare_exp_avg_sq[range],
                };
                finite &= adam::step(elements, constants);
            }
            finite
        });
        if !finite {
            return false;
        }
        std::mem::swap(&mut self.exp_avg, &mut self.spare_exp_avg);
        std::mem::swap(&mut self.exp_avg_sq, &mut self.spare_exp_avg_sq);
        for (i, steps) in self.steps.iter_mut().enumerate() {
            *steps += i64::from(!held.contains(&i));
        }
        crate::kernel::copy_into(&flat, &self.host_params);
        true
    }

    /// Whether every online and target parameter is finite (what may be published or checkpointed).
    pub fn all_finite(&self) -> bool {
        let finite = |t: &Tensor| bool::try_from(t.isfinite().all()).unwrap_or(false);
        tch::no_grad(|| finite(&self.flat.detach()) && self.target.as_ref().is_none_or(finite))
    }

    /// Moves the targets toward the online parameters: θ′ ← θ′ + τ(θ − θ′) (τ = 1 copies).
    pub fn polyak_update(&mut self, tau: f64) {
        if let Some(target) = self.target.as_mut() {
            tch::no_grad(|| {
                let _ = target.lerp_(&self.flat, tau);
            });
        }
    }

    /// Copies the online parameters into the target (a hard target update).
    pub fn copy_to_target(&mut self) {
        if let Some(target) = self.target.as_mut() {
            tch::no_grad(|| target.copy_(&self.flat));
        }
    }

    /// Every tensor of the store by name, in PyTorch-readable form: each parameter as its own tensor
    /// (`q.0.weight`, …), its target (`target/…`) and Adam moments (`adam/exp_avg/…`, `adam/exp_avg_sq/…`).
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for s in &self.segments {
            out.push((s.name.clone(), s.view(&self.flat.detach()).copy()));
            if let Some(target) = &self.target {
                out.push((format!("target/{}", s.name), s.view(target).copy()));
            }
            out.push((format!("adam/exp_avg/{}", s.name), s.view(&Tensor::from_slice(&self.exp_avg))));
            out.push((format!("adam/exp_avg_sq/{}", s.name), s.view(&Tensor::from_slice(&self.exp_avg_sq))));
        }
        // The most steps any segment took (all took as many but where a learner holds some), and each
        // segment's own count.
        let most = self.steps.iter().copied().max().unwrap_or(0);
        out.push(("adam/steps".into(), Tensor::from_slice(&[most])));
        out.push(("adam/segment_steps".into(), Tensor::from_slice(&self.steps)));
        out
    }

    /// The online parameters only, by PyTorch name: what acting and evaluating need.
    pub fn online_tensors(&self) -> Vec<(String, Tensor)> {
        self.segments.iter().map(|s| (s.name.clone(), s.view(&self.flat.detach()).copy())).collect()
    }

    /// Restores what [`ParamStore::online_tensors`] wrote (targets and Adam state are left as they are).
    pub fn load_online(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        tch::no_grad(|| {
            for s in &self.segments {
                let t = tensors.get(&s.name).ok_or_else(|| mismatch(format!("weights lack {}", s.name)))?;
                if t.size() != s.shape {
                    return Err(mismatch(format!("{} has shape {:?}, expected {:?}", s.name, t.size(), s.shape)));
                }
                s.view(&self.flat).copy_(t);
            }
            Ok(())
        })
    }

    /// Restores what [`ParamStore::named_tensors`] wrote; every tensor must be present with its shape.
    pub fn load_named(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<(), LearnError> {
        let get = |name: &str, shape: &[i64]| -> Result<&Tensor, LearnError> {
            let t = tensors.get(name).ok_or_else(|| mismatch(format!("checkpoint lacks {name}")))?;
            if t.size() != shape {
                return Err(mismatch(format!("{name} has shape {:?}, expected {shape:?}", t.size())));
            }
            Ok(t)
        };
        tch::no_grad(|| -> Result<(), LearnError> {
            for s in &self.segments {
                s.view(&self.flat).copy_(get(&s.name, &s.shape)?);
                if let Some(target) = &self.target {
                    s.view(target).copy_(get(&format!("target/{}", s.name), &s.shape)?);
                }
                let range = s.offset as usize..(s.offset + s.numel()) as usize;
                let m = get(&format!("adam/exp_avg/{}", s.name), &s.shape)?.flatten(0, -1);
                m.copy_data(&mut self.exp_avg[range.clone()], range.len());
                let v = get(&format!("adam/exp_avg_sq/{}", s.name), &s.shape)?.flatten(0, -1);
                v.copy_data(&mut self.exp_avg_sq[range.clone()], range.len());
            }
            Ok(())
        })?;
        let steps = get("adam/steps", &[1])?.int64_value(&[0]);
        // Checkpoints from before segments could be held have one count for all.
        match tensors.get("adam/segment_steps") {
            Some(_) => {
                let each = get("adam/segment_steps", &[self.segments.len() as i64])?;
                self.steps = Vec::<i64>::try_from(each).map_err(|e| mismatch(format!("adam/segment_steps: {e}")))?;
            }
            None => self.steps.fill(steps),
        }
        Ok(())
    }
}

/// Saved tensors that do not fit this network.
fn mismatch(reason: String) -> LearnError {
    LearnError::Checkpoint(reason)
}

#[cfg(test)]
mod tests;
