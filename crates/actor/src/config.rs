//! Run configuration: flat serde structs, one doc line per field (units, the paper's value).
//!
//! Hyperparameters (agent, strategy) are apart from the run's budget and runtime settings. The defaults
//! are the paper's Appendix (Table 3) values for CartPole (DQN) and Pendulum (DDPG); `configs/` holds
//! the other environments' presets. Where the paper is silent (network sizes, ε floor, OU time step,
//! loss), the choice is written at the field.

use serde::{Deserialize, Serialize};

use rewardmux_envs::{Env, EnvConfig, EnvError, SignalSet, SignalsConfig, VecEnv};

/// One training run: what to train on, how, and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Shaping signals: a preset name (`paper-cartpole`) or `[[signals]]` tables with `name`/`expr`.
    #[serde(default)]
    pub signals: SignalsConfig,
    /// The environment.
    pub env: EnvConfig,
    /// The agent and its hyperparameters.
    pub agent: AgentConfig,
    /// How shaping signals become one shaping reward.
    #[serde(default)]
    pub strategy: StrategyConfig,
    /// Budget, seed and schedule.
    #[serde(default)]
    pub train: TrainConfig,
}

/// The agent: DQN for discrete actions, DDPG for continuous ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AgentConfig {
    /// Deep Q-network (Mnih et al. 2015), ε-greedy.
    Dqn(DqnConfig),
    /// Deep deterministic policy gradient (Lillicrap et al. 2016), Ornstein–Uhlenbeck noise.
    Ddpg(DdpgConfig),
}

impl AgentConfig {
    /// Discount factor γ.
    pub fn gamma(&self) -> f32 {
        match self {
            AgentConfig::Dqn(c) => c.gamma,
            AgentConfig::Ddpg(c) => c.gamma,
        }
    }

    /// Replay capacity.
    pub fn replay_capacity(&self) -> usize {
        match self {
            AgentConfig::Dqn(c) => c.replay_capacity,
            AgentConfig::Ddpg(c) => c.replay_capacity,
        }
    }

    /// Minibatch size.
    pub fn batch_size(&self) -> usize {
        match self {
            AgentConfig::Dqn(c) => c.batch_size,
            AgentConfig::Ddpg(c) => c.batch_size,
        }
    }
}

/// DQN hyperparameters; defaults are the paper's CartPole column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Hidden layer widths of the Q network (the paper gives none; 64, 64).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the Q network (paper: 0.001).
    pub lr: f32,
    /// Discount factor γ (paper: 0.95).
    pub gamma: f32,
    /// Minibatch size (paper: 64).
    pub batch_size: usize,
    /// Replay capacity in transitions (paper: 50 000).
    pub replay_capacity: usize,
    /// Initial ε of ε-greedy (paper: 0.9).
    pub epsilon_start: f64,
    /// ε multiplier applied after every episode (paper: 0.95).
    pub epsilon_decay: f64,
    /// Floor of ε (the paper gives none; 0.01).
    pub epsilon_min: f64,
    /// Polyak rate of a target network; absent = no target network, as in the paper's CartPole.
    pub target_tau: Option<f64>,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            lr: 0.001,
            gamma: 0.95,
            batch_size: 64,
            replay_capacity: 50_000,
            epsilon_start: 0.9,
            epsilon_decay: 0.95,
            epsilon_min: 0.01,
            target_tau: None,
        }
    }
}

/// DDPG hyperparameters; defaults are the paper's Pendulum column.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// Hidden widths of the actor and of the critic (the paper gives none; 256, 256).
    pub hidden: Vec<i64>,
    /// Adam learning rate of the critic (paper: 0.002).
    pub critic_lr: f32,
    /// Adam learning rate of the actor (paper: 0.001).
    pub actor_lr: f32,
    /// Discount factor γ (paper: 0.99; Reacher 0.95).
    pub gamma: f32,
    /// Polyak rate τ of the target networks (paper: 0.005).
    pub tau: f64,
    /// Minibatch size (paper: 64).
    pub batch_size: usize,
    /// Replay capacity in transitions (paper: 50 000).
    pub replay_capacity: usize,
    /// Ornstein–Uhlenbeck σ, the paper's "exploration factor" (Pendulum 0.2, MountainCar 0.9).
    pub ou_sigma: f64,
    /// Ornstein–Uhlenbeck mean reversion θ (0.15).
    pub ou_theta: f64,
    /// Ornstein–Uhlenbeck time step (the paper gives none; 0.01, as the Keras DDPG example it follows).
    pub ou_dt: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            critic_lr: 0.002,
            actor_lr: 0.001,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 64,
            replay_capacity: 50_000,
            ou_sigma: 0.2,
            ou_theta: 0.15,
            ou_dt: 0.01,
        }
    }
}

/// How the n shaping signals become one shaping reward F.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StrategyConfig {
    /// The paper's "base" agent: no shaping.
    None,
    /// The paper's "shaped" agent: F = scale · Σᵢ wᵢΔΦᵢ.
    Sum {
        /// Weights wᵢ (default: 1 for every signal).
        #[serde(default)]
        weights: Option<Vec<f32>>,
        /// Shaping scale factor.
        #[serde(default = "one")]
        scale: f32,
    },
    /// The paper's selection method (Section 4.2, Algorithm 1).
    Select(SelectConfig),
    /// A re-implementation of Fu et al. (2019)'s automatic weighting (see `strategy::asr_weights`).
    Asr(AsrConfig),
}

impl Default for StrategyConfig {
    fn default() -> Self {
        StrategyConfig::Select(SelectConfig::default())
    }
}

fn one() -> f32 {
    1.0
}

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

/// The selector Σ(s, a).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectConfig {
    /// Adam learning rate of the selector (paper: CartPole 0.002, Pendulum 0.01, MountainCar and Reacher 0.003).
    pub lr: f32,
    /// Hidden widths of the selector (the paper gives none; 64).
    pub hidden: Vec<i64>,
    /// c in Eq. 6, keeping the division finite (the paper: "a small constant"; 0.001).
    pub c_eps: f32,
    /// How F is formed from the selector's output.
    pub shaping: SelectShaping,
    /// Shaping scale factor.
    pub scale: f32,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self { lr: 0.002, hidden: vec![64], c_eps: 0.001, shaping: SelectShaping::Argmax, scale: 1.0 }
    }
}

/// Whether ASR picks one signal or keeps a normalised weighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AsrMode {
    /// One-hot on the best-aligned signal.
    Selection,
    /// Positive alignments, L2-normalised.
    #[default]
    Shrinking,
}

/// Fu et al. (2019) re-implementation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AsrConfig {
    /// Updates between two recomputations of the weights.
    pub interval: u64,
    /// Selection or shrinking.
    pub mode: AsrMode,
    /// Shaping scale factor.
    pub scale: f32,
}

impl Default for AsrConfig {
    fn default() -> Self {
        Self { interval: 100, mode: AsrMode::Shrinking, scale: 1.0 }
    }
}

impl StrategyConfig {
    /// Name as in configs and reports.
    pub fn name(&self) -> &'static str {
        match self {
            StrategyConfig::None => "none",
            StrategyConfig::Sum { .. } => "sum",
            StrategyConfig::Select(_) => "select",
            StrategyConfig::Asr(_) => "asr",
        }
    }
}

/// What stops a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Budget {
    /// This many finished episodes.
    Episodes(u64),
    /// This many environment steps.
    Steps(u64),
}

impl Budget {
    /// Its size, in its own unit (episodes or environment steps).
    pub fn total(self) -> u64 {
        match self {
            Budget::Episodes(n) | Budget::Steps(n) => n,
        }
    }

    /// How much of it `episodes` finished episodes and `env_steps` steps have used, in its unit.
    pub fn used(self, episodes: u64, env_steps: u64) -> u64 {
        match self {
            Budget::Episodes(_) => episodes,
            Budget::Steps(_) => env_steps,
        }
    }

    /// Whether that is all of it.
    pub fn spent(self, episodes: u64, env_steps: u64) -> bool {
        self.used(episodes, env_steps) >= self.total()
    }
}

/// Budget, seed and schedule of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of network initialisation, sampling, exploration and environment resets.
    pub seed: u64,
    /// When the run stops.
    pub budget: Budget,
    /// Gradient updates per environment step (Algorithm 1: 1).
    pub replay_ratio: f64,
    /// Transitions in replay before the first update (at least the batch size).
    pub learning_starts: usize,
    /// Updates between two rows of update metrics.
    pub metrics_interval: u64,
    /// Moving-average return that counts as solved, for the first-episode-to-threshold measure
    /// (absent: Gymnasium's threshold of the id, if it has one).
    pub return_threshold: Option<f64>,
    /// Environment copies stepped together.
    pub num_envs: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            budget: Budget::Episodes(1000),
            replay_ratio: 1.0,
            learning_starts: 64,
            metrics_interval: 100,
            return_threshold: None,
            num_envs: 1,
        }
    }
}

/// Errors in a run configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The TOML text does not parse or has unknown fields.
    #[error("config: {0}")]
    Parse(#[from] toml::de::Error),
    /// The environment or a signal it names cannot be made.
    #[error("config: {0}")]
    Env(#[from] EnvError),
    /// The values do not fit together.
    #[error("config: {0}")]
    Invalid(String),
}

impl RunConfig {
    /// Parses and validates a TOML run config (no I/O).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let config: RunConfig = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// The run's shaping signals, compiled against its environment's features (the learner, the
    /// trainer and every worker compile them this one way).
    pub fn signal_set(&self) -> Result<SignalSet, EnvError> {
        SignalSet::compile(&self.env.id, &self.signals.definitions()?)
    }

    /// `copies` copies of the run's environment with its signals, reset with seeds `seed, seed + 1, …`.
    pub fn make_envs(&self, copies: usize, seed: u64) -> Result<VecEnv, EnvError> {
        VecEnv::new(&self.env, self.signal_set()?, copies, seed)
    }

    /// Checks what serde cannot: value ranges and agreement between sections.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        let spec = rewardmux_envs::spec(&self.env.id)?;
        let discrete =
            matches!(rewardmux_envs::make(&self.env)?.action_space(), rewardmux_envs::Space::Discrete { .. });
        match (&self.agent, discrete) {
            (AgentConfig::Dqn(_), false) => {
                return bad(format!("dqn needs discrete actions; {} has continuous ones", spec.id));
            }
            (AgentConfig::Ddpg(_), true) => {
                return bad(format!("ddpg needs continuous actions; {} has discrete ones", spec.id));
            }
            _ => {}
        }
        let n = self.signals.definitions()?.len();
        if n == 0 && !matches!(self.strategy, StrategyConfig::None) {
            return bad(format!("strategy {} needs at least one shaping signal", self.strategy.name()));
        }
        if let StrategyConfig::Sum { weights: Some(w), .. } = &self.strategy
            && w.len() != n
        {
            return bad(format!("sum has {} weights for {n} signals", w.len()));
        }
        let gamma = self.agent.gamma();
        if !(0.0..=1.0).contains(&gamma) {
            return bad(format!("gamma {gamma} is outside [0, 1]"));
        }
        let batch = self.agent.batch_size();
        if batch == 0 || self.agent.replay_capacity() < batch {
            return bad(format!("batch size {batch} must be positive and at most the replay capacity"));
        }
        if self.train.learning_starts < batch {
            return bad(format!("learning_starts {} is below the batch size {batch}", self.train.learning_starts));
        }
        if !(self.train.replay_ratio > 0.0 && self.train.replay_ratio.is_finite()) {
            return bad("replay_ratio must be positive".into());
        }
        if self.train.num_envs == 0 {
            return bad("num_envs must be at least 1".into());
        }
        if let StrategyConfig::Asr(a) = &self.strategy
            && a.interval == 0
        {
            return bad("asr interval must be at least 1".into());
        }
        Ok(())
    }
}
