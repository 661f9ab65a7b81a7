//! `select`: the paper's method (Section 4.2, Algorithm 1). A selector network Σ(s, a) picks one signal
//! per transition; F is that signal's λΔΦ (Eq. 4; Eq. 5 and a mixture as options), and the selector
//! learns by cross-entropy toward the signal whose λΔΦ is closest to the TD difference δ, divided by
//! |λΔΦᵢ| + c (Eq. 6).

use rewardmux_actor::config::{check_hidden_widths, finite, positive};
use serde::{Deserialize, Serialize};
use tch::Tensor;

mod equations;

pub use equations::{Distance, nearest_signals, selected_shaping, selector_distances, selector_loss};

use super::{BuildContext, ShapingBatch, Strategy, StrategySpec};
use crate::mlp::{Backward, Mlp, OutputActivation, Pass};
use crate::params::ParamStore;
use crate::td::td_difference;
use crate::update_terms::{SelectionExtras, UpdateMetrics, read, widths};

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

/// Eq. 6's denominator |ΔΦᵢ| + c: which potential difference, or none. A declared choice because the
/// denominator favours the larger |ΔΦ| whatever its sign: with one signal three times another, Eq. 6
/// picks the larger whenever |δ| exceeds three times the smaller, so a study of selection needs the
/// choices without it beside it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Denominator {
    /// |λ(γφᵢ(s′) − φᵢ(s))| + c: the same discounted difference as the numerator, so a signal is
    /// judged by the shaping it would apply.
    #[default]
    Discounted,
    /// |λ(φᵢ(s′) − φᵢ(s))| + c, as the paper prints it.
    Printed,
    /// No denominator: the plain distance |δ − λΔΦᵢ|, which weighs no signal by its size.
    None,
    /// |δ/σ_δ − λΔΦᵢ/σᵢ|, σ the root mean square of δ and of each λΔΦᵢ over every transition the
    /// selector has trained on (this update's included): scale-free, so that multiplying a signal by
    /// a constant changes no choice.
    ScaleFree,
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
        let (config, counts, scales) = (self.clone(), vec![0; n], RunningScales::new(n));
        Box::new(Selector { selector, config, counts, pass: None, scratch: Scratch::default(), scales })
    }

    fn check(&self, _num_signals: usize) -> Result<(), String> {
        // Eq. 6 divides by |ΔΦᵢ| + c: c keeps it finite only when positive.
        positive("c_eps", self.c_eps)?;
        finite("scale", self.scale)?;
        check_hidden_widths(&self.hidden).map_err(|e| format!("selector {e}"))
    }

    fn has_selector(&self) -> bool {
        true
    }

    fn size_rule_discount(&self, gamma: f32) -> f32 {
        // The printed denominator weighs each signal by its undiscounted difference.
        if self.denominator == Denominator::Printed { 1.0 } else { gamma }
    }
}

struct Selector {
    selector: Mlp,
    config: Config,
    counts: Vec<u64>,
    /// The selector's buffers for the batch size they were made for.
    pass: Option<(usize, Pass)>,
    scratch: Scratch,
    /// Sums of squares for `denominator = "scale_free"` (kept, and checkpointed, whatever the choice).
    scales: RunningScales,
}

/// Running sums of δ² and of each λΔΦᵢ² over the transitions trained on, in f64.
#[derive(Clone)]
struct RunningScales {
    transitions: f64,
    delta: f64,
    signals: Vec<f64>,
}

/// The checkpoint tensor of [`RunningScales`]: transitions, Σδ², then ΣλΔΦᵢ² per signal.
const SCALES_TENSOR: &str = "strategy/select/scales";

impl RunningScales {
    fn new(n: usize) -> Self {
        Self { transitions: 0.0, delta: 0.0, signals: vec![0.0; n] }
    }

    fn add(&mut self, delta: &[f32], dphi: &[f32]) {
        let n = self.signals.len();
        self.transitions += delta.len() as f64;
        self.delta += delta.iter().map(|&d| f64::from(d) * f64::from(d)).sum::<f64>();
        for row in dphi.chunks_exact(n) {
            for (sum, &p) in self.signals.iter_mut().zip(row) {
                *sum += f64::from(p) * f64::from(p);
            }
        }
    }

    /// σ_δ and each σᵢ into `signals`; a scale that is still zero (a signal never non-zero) counts as 1.
    fn roots(&self, signals: &mut Vec<f32>) -> f32 {
        let root = |sum: f64| {
            let rms = (sum / self.transitions.max(1.0)).sqrt() as f32;
            if rms > 0.0 && rms.is_finite() { rms } else { 1.0 }
        };
        signals.clear();
        signals.extend(self.signals.iter().map(|&s| root(s)));
        root(self.delta)
    }

    fn to_tensor(&self) -> Tensor {
        let values: Vec<f64> = [self.transitions, self.delta].into_iter().chain(self.signals.iter().copied()).collect();
        Tensor::from_slice(&values)
    }

    fn load(&mut self, tensor: &Tensor) -> Result<(), crate::LearnError> {
        let values = Vec::<f64>::try_from(tensor)?;
        if values.len() != self.signals.len() + 2 {
            let message = format!("{SCALES_TENSOR} has {} values for {} signals", values.len(), self.signals.len());
            return Err(crate::LearnError::Checkpoint(message));
        }
        (self.transitions, self.delta) = (values[0], values[1]);
        self.signals.copy_from_slice(&values[2..]);
        Ok(())
    }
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
    distance: Vec<f32>,
    signal_scales: Vec<f32>,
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
        read(logits, &mut scratch.logits);
        selected_shaping(&scratch.logits, &scratch.dphi, n, config.shaping, &mut scratch.shaping, &mut scratch.choice);
        td_difference(&batch.values.bootstrap, &batch.values.q_sa, &mut scratch.delta);
        self.scales.add(&scratch.delta, &scratch.dphi);
        let distance = config.distance(denominator, &self.scales, &mut scratch.signal_scales);
        selector_distances(&scratch.delta, &scratch.dphi, distance, &mut scratch.distance);
        nearest_signals(&scratch.distance, n, &mut scratch.target);
        for &k in &scratch.choice {
            self.counts[k as usize] += 1;
        }
        let agree = scratch.choice.iter().zip(&scratch.target).filter(|(c, t)| c == t).count();
        metrics.selector_accuracy = agree as f64 / rows as f64;
        metrics.selector_loss = selector_loss(&scratch.logits, &scratch.target, n, &mut scratch.grad);
        self.selector.backward_from(frozen, input, pass, &scratch.grad, Some(batch.store.grad_views()), false);
        shaping.clone_from(&scratch.shaping);
    }

    fn take_selection_counts(&mut self) -> Vec<u64> {
        let counts = self.counts.clone();
        self.counts.fill(0);
        counts
    }

    fn last_selection(&self) -> Option<SelectionExtras<'_>> {
        let s = &self.scratch;
        Some(SelectionExtras {
            choice: &s.choice,
            target: &s.target,
            shaping: &s.shaping,
            delta: &s.delta,
            dphi: &s.dphi,
            distance: &s.distance,
        })
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        vec![(SCALES_TENSOR.into(), self.scales.to_tensor())]
    }

    fn load_state(&mut self, tensors: &std::collections::BTreeMap<String, Tensor>) -> Result<(), crate::LearnError> {
        match tensors.get(SCALES_TENSOR) {
            Some(tensor) => self.scales.load(tensor),
            // Checkpoints from before the scale-free choice: only that choice reads the sums.
            None if self.config.denominator != Denominator::ScaleFree => Ok(()),
            None => Err(crate::LearnError::Checkpoint(format!("checkpoint lacks {SCALES_TENSOR}"))),
        }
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

    fn autograd_reference(&self, batch: &ShapingBatch<'_>) -> Option<(Vec<f32>, Option<Tensor>)> {
        let config = &self.config;
        let logits = self.selector.forward(batch.store.online_views(), config.input_of(batch));
        let host = Vec::<f32>::try_from(logits.detach().flatten(0, -1)).unwrap();
        let (mut dphi, mut printed, mut delta) = (Vec::new(), Vec::new(), Vec::new());
        let denominator = config.differences(batch, &mut dphi, &mut printed);
        let (mut f, mut choice, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        selected_shaping(&host, &dphi, batch.num_signals(), config.shaping, &mut f, &mut choice);
        td_difference(&batch.values.bootstrap, &batch.values.q_sa, &mut delta);
        // The sums as the update will hold them, this batch added.
        let mut scales = self.scales.clone();
        scales.add(&delta, &dphi);
        let (mut signal_scales, mut distances) = (Vec::new(), Vec::new());
        let distance = config.distance(denominator, &scales, &mut signal_scales);
        selector_distances(&delta, &dphi, distance, &mut distances);
        nearest_signals(&distances, batch.num_signals(), &mut targets);
        Some((f, Some(logits.cross_entropy_for_logits(&Tensor::from_slice(&targets)))))
    }
}

impl Config {
    /// λΔΦ into `dphi`, and into `denominator` (returned) the differences of Eq. 6's denominator: λΔΦ
    /// again, or the undiscounted ones as printed.
    fn differences<'a>(&self, batch: &ShapingBatch<'_>, dphi: &mut Vec<f32>, printed: &'a mut Vec<f32>) -> &'a [f32] {
        batch.scaled_differences(self.scale, dphi);
        match self.denominator {
            Denominator::Discounted | Denominator::None | Denominator::ScaleFree => {
                printed.clone_from(dphi);
                printed
            }
            Denominator::Printed => {
                batch.scaled_undiscounted_differences(self.scale, printed);
                printed
            }
        }
    }

    /// The distance of this config's `denominator` over `denominator`'s differences, with the running
    /// scales' roots into `signal_scales` for the scale-free choice.
    fn distance<'a>(&self, denominator: &'a [f32], scales: &RunningScales, signal_scales: &'a mut Vec<f32>) -> Distance<'a> {
        match self.denominator {
            Denominator::Discounted | Denominator::Printed => Distance::Eq6 { denominator, c: self.c_eps },
            Denominator::None => Distance::Plain,
            Denominator::ScaleFree => {
                let delta = scales.roots(signal_scales);
                Distance::ScaleFree { delta, signals: signal_scales }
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
