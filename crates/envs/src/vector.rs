//! K copies of one environment stepped together, with auto-reset and shaping potentials.

use crate::{Env, EnvConfig, EnvError, SignalSet, TimeLimit, make};

/// Columnar buffers of the last [`VecEnv::step`]: row k is copy k.
#[derive(Debug, Default, Clone)]
pub struct VecStep {
    /// The state each copy acted in (`K × obs_dim`).
    pub obs: Vec<f32>,
    /// The state each copy reached, before any reset (`K × obs_dim`).
    pub next_obs: Vec<f32>,
    /// Environment rewards, as trained (f32).
    pub reward: Vec<f32>,
    /// The same rewards as the environment returned them, for the episode's return: the acting loop
    /// sums these in f64, so a return is the same wherever the environment runs (here or in Python).
    pub env_reward: Vec<f64>,
    /// Terminal flags (no bootstrap).
    pub terminated: Vec<bool>,
    /// Time-limit flags (bootstrap).
    pub truncated: Vec<bool>,
    /// φ(s) per copy and signal (`K × n`).
    pub phi: Vec<f32>,
    /// φ(s′) per copy and signal (`K × n`), of the reached state.
    pub next_phi: Vec<f32>,
    /// Whether each transition's φ values are all finite (a transition that is not must not be trained on).
    pub phi_finite: Vec<bool>,
}

impl VecStep {
    /// Zeroed buffers for `copies` copies of width `obs_dim` with `signals` potentials.
    pub fn zeroed(copies: usize, obs_dim: usize, signals: usize) -> Self {
        Self {
            obs: vec![0.0; copies * obs_dim],
            next_obs: vec![0.0; copies * obs_dim],
            reward: vec![0.0; copies],
            env_reward: vec![0.0; copies],
            terminated: vec![false; copies],
            truncated: vec![false; copies],
            phi: vec![0.0; copies * signals],
            next_phi: vec![0.0; copies * signals],
            phi_finite: vec![true; copies],
        }
    }
}

/// K copies of an environment stepped together with same-step auto-reset: what the acting loop steps.
/// [`VecEnv`] is the built-in one; the Python worker's extension implements it over Gymnasium.
pub trait VectorEnv: Send {
    /// Number of copies K.
    fn len(&self) -> usize;
    /// Always false: a vector environment has at least one copy.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Current observations to act on (`K × obs_dim`).
    fn obs(&self) -> &[f32];
    /// Steps every copy with its row of `actions` (`K × action_dim`); an environment that fails (a
    /// Python exception) is an error, after which the copies are not stepped again.
    fn step(&mut self, actions: &[f32]) -> Result<&VecStep, EnvError>;
}

impl VectorEnv for VecEnv {
    fn len(&self) -> usize {
        VecEnv::len(self)
    }

    fn obs_dim(&self) -> usize {
        VecEnv::obs_dim(self)
    }

    fn obs(&self) -> &[f32] {
        VecEnv::obs(self)
    }

    fn step(&mut self, actions: &[f32]) -> Result<&VecStep, EnvError> {
        Ok(VecEnv::step(self, actions))
    }
}

/// K copies of one environment. After a step that ends an episode, the copy is reset at once
/// ("same-step" auto-reset): [`VecStep::next_obs`] holds the final state for the transition, and
/// [`VecEnv::obs`] the new episode's first state to act on.
pub struct VecEnv {
    envs: Vec<TimeLimit>,
    signals: SignalSet,
    obs_dim: usize,
    /// Current observations to act on (`K × obs_dim`).
    obs: Vec<f32>,
    /// φ of the current states (`K × n`).
    phi: Vec<f32>,
    features: Vec<f64>,
    step: VecStep,
}

impl std::fmt::Debug for VecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv").field("copies", &self.envs.len()).field("signals", &self.signals).finish()
    }
}

impl VecEnv {
    /// `copies` environments of `config`, reset with seeds `seed, seed + 1, …`.
    pub fn new(config: &EnvConfig, signals: SignalSet, copies: usize, seed: u64) -> Result<Self, EnvError> {
        if copies == 0 {
            return Err(EnvError::BadConfig("a vector environment needs at least one copy".into()));
        }
        let envs = (0..copies).map(|_| make(config)).collect::<Result<Vec<_>, _>>()?;
        let obs_dim = envs[0].observation_space().flat_dim();
        let n = signals.len();
        let features = envs[0].spec().features.len();
        let mut vec_env = Self {
            envs,
            obs_dim,
            obs: vec![0.0; copies * obs_dim],
            phi: vec![0.0; copies * n],
            features: vec![0.0; features],
            step: VecStep::zeroed(copies, obs_dim, n),
            signals,
        };
        for k in 0..copies {
            vec_env.reset_copy(k, Some(seed.wrapping_add(k as u64)));
        }
        Ok(vec_env)
    }

    fn reset_copy(&mut self, k: usize, seed: Option<u64>) {
        let (d, n) = (self.obs_dim, self.signals.len());
        self.envs[k].reset(seed, &mut self.obs[k * d..(k + 1) * d]);
        self.envs[k].features(&mut self.features);
        self.signals.evaluate(&self.features, &mut self.phi[k * n..(k + 1) * n]);
    }

    /// Number of copies K.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: a vector environment has at least one copy.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The first copy (spaces, spec).
    pub fn first(&self) -> &TimeLimit {
        &self.envs[0]
    }

    /// Current observations to act on (`K × obs_dim`).
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// The signals the copies evaluate.
    pub fn signals(&self) -> &SignalSet {
        &self.signals
    }

    /// Steps every copy with its row of `actions` (`K × action_dim`, valid actions) and returns the
    /// transitions; reuses its buffers, so it allocates nothing.
    pub fn step(&mut self, actions: &[f32]) -> &VecStep {
        let (d, n) = (self.obs_dim, self.signals.len());
        let a_dim = actions.len() / self.envs.len();
        self.step.obs.copy_from_slice(&self.obs);
        self.step.phi.copy_from_slice(&self.phi);
        for k in 0..self.envs.len() {
            let rows = k * d..(k + 1) * d;
            let out = self.envs[k].step(&actions[k * a_dim..(k + 1) * a_dim], &mut self.step.next_obs[rows.clone()]);
            self.envs[k].features(&mut self.features);
            let next_phi = &mut self.step.next_phi[k * n..(k + 1) * n];
            let bad = self.signals.evaluate(&self.features, next_phi);
            self.step.phi_finite[k] = bad == 0 && self.phi[k * n..(k + 1) * n].iter().all(|p| p.is_finite());
            self.step.reward[k] = out.reward as f32;
            self.step.env_reward[k] = out.reward;
            self.step.terminated[k] = out.terminated;
            self.step.truncated[k] = out.truncated;
            if out.terminated || out.truncated {
                self.reset_copy(k, None);
            } else {
                self.obs[rows.clone()].copy_from_slice(&self.step.next_obs[rows]);
                self.phi[k * n..(k + 1) * n].copy_from_slice(&self.step.next_phi[k * n..(k + 1) * n]);
            }
        }
        &self.step
    }
}
