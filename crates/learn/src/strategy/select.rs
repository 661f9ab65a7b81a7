//! `select`: the paper's method (Section 4.2, Algorithm 1). A selector network Σ(s, a) picks one signal
//! per transition; F is that signal's λΔΦ (Eq. 4; Eq. 5 and a mixture as options), and the selector
//! learns by cross-entropy toward the signal whose λΔΦ is closest to the TD difference δ, divided by
//! |λΔΦᵢ| + c (Eq. 6).

use rewardmux_actor::config::{check_hidden_widths, positive};
use serde::{Deserialize, Serialize};
use tch::Tensor;

mod equations;

pub use equations::{selected_shaping, selector_loss, selector_targets};

use super::{BuildContext, ShapingBatch, Strategy, StrategySpec};
use crate::mlp::{Backward, Mlp, OutputActivation, Pass};
use crate::params::ParamStore;
use crate::td::td_difference;
use crate::update_terms::{SelectionExtras, UpdateMetrics, widths};

/// How the selector's output becomes F.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectShaping {
    /// Eq. 4: F = ΔΦ of the most probable signal.
    #[default]
    Argmax,
    /// Eq. 5: F = c_k · ΔΦ_k for the most probable signal k.
    Probability,
    /// The paper's future work: F = Σᵢ cᵢΔΦᵢ.
    Mixture,
}

/// Eq. 6's denominator |ΔΦᵢ| + c: which potential difference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Denominator {
    /// |λ(γφᵢ(s′) − φᵢ(s))| + c: the same discounted difference as the numerator, so a signal is
    /// judged by the shaping it would apply.
    #[default]
    Discounted,
    /// |λ(φᵢ(s′) − φᵢ(s))| + c, as the paper prints it.
    Printed,
}

/// The selector's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectorInput {
    /// Σ(s, a), as the paper writes it: the state with the encoded action.
    #[default]
    StateAction,
    /// Σ(s): the state alone (one choice per state, whatever the action).
    State,
}

/// The selector Σ(s, a).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Adam learning rate of the selector (paper: CartPole 0.002, Pendulum 0.01, MountainCar and Reacher 0.003).
    pub lr: f32,
    /// Hidden widths of the selector (the paper gives none; 64).
    pub hidden: Vec<i64>,
    /// c in Eq. 6, keeping the division finite (the paper: "a small constant"; 0.001).
    pub c_eps: f32,
    /// How F is formed from the selector's output.
    pub shaping: SelectShaping,
    /// Shaping scale factor λ.
    pub scale: f32,
    /// Eq. 6's denominator.
    pub denominator: Denominator,
    /// What the selector sees.
    pub input: SelectorInput,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            lr: 0.002,
            hidden: vec![64],
            c_eps: 0.001,
            shaping: SelectShaping::Argmax,
            scale: 1.0,
            denominator: Denominator::Discounted,
            input: SelectorInput::StateAction,
        }
    }
}

impl StrategySpec for Config {
    fn build(&self, context: &mut BuildContext<'_>) -> Box<dyn Strategy> {
        let inputs = match self.input {
            SelectorInput::State => context.obs_dim,
            SelectorInput::StateAction => context.obs_dim + context.action_width,
        };
        let n = context.num_signals;
        let widths = widths(inputs, &self.hidden, n);
        let selector = Mlp::build(context.layout, "selector", &widths, OutputActivation::Linear, self.lr, context.rng);
        Box::new(Selector { selector, config: self.clone(), counts: vec![0; n], pass: None, scratch: Scratch::default() })
    }

    fn check(&self, _num_signals: usize) -> Result<(), String> {
        // Eq. 6 divides by |ΔΦᵢ| + c: c keeps it finite only when positive.
        positive("c_eps", self.c_eps)?;
        if !self.scale.is_finite() {
            return Err(format!("scale {} must be finite", self.scale));
        }
        check_hidden_widths(&self.hidden).map_err(|e| format!("selector {e}"))
    }

    fn has_selector(&self) -> bool {
        true
    }
}

struct Selector {
    selector: Mlp,
    config: Config,
    counts: Vec<u64>,
    /// The selector's buffers for the batch size they were made for.
    pass: Option<(usize, Pass)>,
    scratch: Scratch,
}

/// CPU buffers of the per-transition arithmetic, reused across updates.
#[derive(Default)]
struct Scratch {
    dphi: Vec<f32>,
    denominator: Vec<f32>,
    logits: Vec<f32>,
    delta: Vec<f32>,
    shaping: Vec<f32>,
    choice: Vec<i64>,
    target: Vec<i64>,
    grad: Vec<f32>,
}

impl Strategy for Selector {
    fn shape(&mut self, batch: &ShapingBatch<'_>, shaping: &mut Vec<f32>, metrics: &mut UpdateMetrics) {
        let (rows, n, config, scratch) = (batch.rows(), batch.num_signals(), &self.config, &mut self.scratch);
        let denominator = config.differences(batch, &mut scratch.dphi, &mut scratch.denominator);
        if self.pass.as_ref().is_some_and(|(size, _)| *size != rows) {
            self.pass = None;
        }
        let pass = &mut self.pass.get_or_insert_with(|| (rows, self.selector.pass(rows as i64))).1;
        let input = config.input_of(batch);
        let frozen = batch.store.frozen_views();
        let logits = self.selector.forward_into(frozen, input, pass);
        scratch.logits.resize(logits.numel(), 0.0);
        logits.copy_data(&mut scratch.logits, logits.numel());
        selected_shaping(&scratch.logits, &scratch.dphi, n, config.shaping, &mut scratch.shaping, &mut scratch.choice);
        td_difference(&batch.values.bootstrap, &batch.values.q_sa, &mut scratch.delta);
        selector_targets(&scratch.delta, &scratch.dphi, denominator, config.c_eps, &mut scratch.target);
        for &k in &scratch.choice {
            self.counts[k as usize] += 1;
        }
        let agree = scratch.choice.iter().zip(&scratch.target).filter(|(c, t)| c == t).count();
        metrics.selector_accuracy = agree as f64 / rows as f64;
        metrics.selector_loss = selector_loss(&scratch.logits, &scratch.target, n, &mut scratch.grad);
        let grad = Tensor::from_slice(&scratch.grad).view([rows as i64, n as i64]);
        self.selector.backward(frozen, input, pass, &grad, Some(batch.store.grad_views()), false);
        shaping.clone_from(&scratch.shaping);
    }

    fn take_selection_counts(&mut self) -> Vec<u64> {
        let counts = self.counts.clone();
        self.counts.fill(0);
        counts
    }

    fn last_selection(&self) -> Option<SelectionExtras<'_>> {
        let s = &self.scratch;
        Some(SelectionExtras { choice: &s.choice, target: &s.target, shaping: &s.shaping, delta: &s.delta })
    }

    fn choices(&self, store: &ParamStore, obs: &Tensor, action: &Tensor) -> Option<Vec<usize>> {
        let input = match self.config.input {
            SelectorInput::StateAction => Tensor::cat(&[obs, action], 1),
            SelectorInput::State => obs.shallow_clone(),
        };
        let choices = tch::no_grad(|| self.selector.forward(store.online_views(), &input).argmax(1, false));
        let choices = Vec::<i64>::try_from(&choices).expect("argmax gives an int64 vector");
        Some(choices.into_iter().map(|k| k as usize).collect())
    }

    fn products(&self, batch: i64) -> Vec<crate::matmul::Product> {
        self.selector.products(batch, Backward::Weights)
    }

    #[cfg(test)]
    fn autograd_reference(&self, batch: &ShapingBatch<'_>) -> Option<(Vec<f32>, Tensor)> {
        let config = &self.config;
        let logits = self.selector.forward(batch.store.online_views(), config.input_of(batch));
        let host = Vec::<f32>::try_from(logits.detach().flatten(0, -1)).unwrap();
        let (mut dphi, mut printed, mut delta) = (Vec::new(), Vec::new(), Vec::new());
        let denominator = config.differences(batch, &mut dphi, &mut printed);
        let (mut f, mut choice, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        selected_shaping(&host, &dphi, batch.num_signals(), config.shaping, &mut f, &mut choice);
        td_difference(&batch.values.bootstrap, &batch.values.q_sa, &mut delta);
        selector_targets(&delta, &dphi, denominator, config.c_eps, &mut targets);
        Some((f, logits.cross_entropy_for_logits(&Tensor::from_slice(&targets))))
    }
}

impl Config {
    /// λΔΦ into `dphi`, and into `denominator` (returned) the differences of Eq. 6's denominator: λΔΦ
    /// again, or the undiscounted ones as printed.
    fn differences<'a>(&self, batch: &ShapingBatch<'_>, dphi: &mut Vec<f32>, printed: &'a mut Vec<f32>) -> &'a [f32] {
        batch.scaled_differences(self.scale, dphi);
        match self.denominator {
            Denominator::Discounted => {
                printed.clone_from(dphi);
                printed
            }
            Denominator::Printed => {
                batch.scaled_undiscounted_differences(self.scale, printed);
                printed
            }
        }
    }

    /// What the selector sees of the batch.
    fn input_of<'a>(&self, batch: &ShapingBatch<'a>) -> &'a Tensor {
        match self.input {
            SelectorInput::StateAction => &batch.inputs.obs_action,
            SelectorInput::State => &batch.inputs.obs,
        }
    }
}
