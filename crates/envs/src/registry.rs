//! Environments by Gymnasium id, with their time limits, state layouts and named features.

use serde::{Deserialize, Serialize};

use crate::classic::{CartPole, ContinuousCarReward, MountainCar, MountainCarContinuous, Pendulum};
use crate::signals::MAX_FEATURES;
use crate::{Env, EnvError, Reacher, SignalDef, SignalSet, Spaces, Step};

/// What is known of an environment id before making it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvSpec {
    /// Gymnasium id, e.g. `CartPole-v1`.
    pub id: &'static str,
    /// Gymnasium's `max_episode_steps` (the `TimeLimit` truncation).
    pub max_episode_steps: u32,
    /// Gymnasium's `reward_threshold` (the return that counts as solved), if it has one.
    pub reward_threshold: Option<f64>,
    /// What an episode's return is made of, in words a newcomer can judge a return by.
    pub returns: &'static str,
    /// The reward of a step where every step can earn the same most (CartPole's +1): an episode then
    /// scores at most this times its step limit. `None` where the most is not that simple.
    pub max_step_reward: Option<f64>,
    /// Names of the simulator state's values, in order (what `set_state` takes).
    pub state_layout: &'static [&'static str],
    /// Names of the state features that shaping signals may use, in the order `Env::features` writes them.
    pub features: &'static [&'static str],
}

/// Every registered environment.
pub const ENV_SPECS: &[EnvSpec] = &[
    EnvSpec {
        id: "CartPole-v1",
        max_episode_steps: 500,
        reward_threshold: Some(475.0),
        returns: "+1 for every step the pole stays up, so an episode scores at most its step limit",
        max_step_reward: Some(1.0),
        state_layout: &["x", "x_dot", "theta", "theta_dot"],
        features: &["cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"],
    },
    EnvSpec {
        id: "Pendulum-v1",
        max_episode_steps: 200,
        reward_threshold: None,
        returns: "minus a cost every step (the angle from upright, the speed, the torque), so returns are at most 0 and an episode that never swings the pole up scores lowest",
        max_step_reward: None,
        state_layout: &["theta", "theta_dot"],
        features: &["pole_angle", "pole_angular_velocity"],
    },
    EnvSpec {
        id: "MountainCar-v0",
        max_episode_steps: 200,
        reward_threshold: Some(-110.0),
        returns: "−1 every step until the car reaches the flag, so an episode that never gets there scores minus its step limit",
        max_step_reward: None,
        state_layout: &["position", "velocity"],
        features: &["car_position", "car_velocity"],
    },
    EnvSpec {
        id: "MountainCarContinuous-v0",
        max_episode_steps: 999,
        reward_threshold: Some(90.0),
        returns: "+100 on reaching the flag minus 0.1·a² every step, so an episode that never gets there scores below 0",
        max_step_reward: None,
        state_layout: &["position", "velocity"],
        features: &["car_position", "car_velocity"],
    },
    EnvSpec {
        id: "Reacher-v5",
        max_episode_steps: 50,
        reward_threshold: Some(-3.75),
        returns: "minus the fingertip's distance to the target and the control cost, every step, so returns are at most 0",
        max_step_reward: None,
        state_layout: &[
            "qpos_joint0",
            "qpos_joint1",
            "qpos_target_x",
            "qpos_target_y",
            "qvel_joint0",
            "qvel_joint1",
            "qvel_target_x",
            "qvel_target_y",
        ],
        features: &[
            "fingertip_target_distance",
            "fingertip_target_dx",
            "fingertip_target_dy",
            "fingertip_x",
            "fingertip_y",
            "target_x",
            "target_y",
            "joint0_angle",
            "joint1_angle",
            "joint0_velocity",
            "joint1_velocity",
        ],
    },
];

/// The spec of `id`, or an error listing the known ids.
pub fn spec(id: &str) -> Result<&'static EnvSpec, EnvError> {
    ENV_SPECS.iter().find(|s| s.id == id).ok_or_else(|| {
        let known: Vec<_> = ENV_SPECS.iter().map(|s| s.id).collect();
        EnvError::UnknownEnv(format!("{id:?} (known: {})", known.join(", ")))
    })
}

// Beside the specs it reads rather than in `signals`: the registry imports signals (through
// `[env.external]`), so signals importing the registry back would close a circle.
impl SignalSet {
    /// Compiles `defs` against the features of the built-in environment `env_id`. Errors name the
    /// signal and the character position.
    pub fn compile(env_id: &str, defs: &[SignalDef]) -> Result<Self, EnvError> {
        let spec = spec(env_id)?;
        assert!(spec.features.len() <= MAX_FEATURES);
        let index_of = |var: &str| spec.features.iter().position(|f| *f == var);
        Self::compile_over(spec.id, &spec.features.join(", "), index_of, spec.features.len(), defs)
    }
}

/// An environment and its variant options, as written in a run config's `[env]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Gymnasium id, e.g. `CartPole-v1`.
    pub id: String,
    /// Episode step limit (truncation); Gymnasium's default for the id when absent.
    /// The paper's CartPole converged at return 1000, so its presets use 1000.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_episode_steps: Option<u32>,
    /// Reward of `MountainCarContinuous-v0`: `gymnasium` or Fu et al.'s `minus_one_per_step`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub continuous_car_reward: Option<ContinuousCarReward>,
    /// Set for an environment stepped by external workers (Python, `python -m rewardmux_worker`): its
    /// declared shape. `id` is then any name the workers make (a Gymnasium id).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external: Option<crate::ExternalEnv>,
    /// Other ids a worker may register under for this environment: a wrapper of your own around it,
    /// deliberately. A worker whose environment id is neither `id` nor one of these is refused, even
    /// when its widths match (a different task with the same widths would poison the run unseen).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub aliases: Vec<String>,
}

impl EnvConfig {
    /// The config of `id` with Gymnasium's defaults.
    pub fn new(id: &str) -> Self {
        Self {
            id: id.to_owned(),
            max_episode_steps: None,
            continuous_car_reward: None,
            external: None,
            aliases: Vec::new(),
        }
    }

    /// What this run's returns can be judged by (a built-in environment only): what they are made of,
    /// the step limit, the most an episode can score and Gymnasium's solved threshold.
    pub fn return_scale(&self) -> Option<ReturnScale> {
        let spec = spec(&self.id).ok()?;
        let limit = self.max_episode_steps.unwrap_or(spec.max_episode_steps);
        let gymnasium_reward = self.continuous_car_reward != Some(ContinuousCarReward::MinusOnePerStep);
        Some(ReturnScale { spec, limit, gymnasium_reward })
    }
}

/// A run's returns against its environment: [`EnvConfig::return_scale`].
#[derive(Debug, Clone, Copy)]
pub struct ReturnScale {
    /// The environment.
    pub spec: &'static EnvSpec,
    /// This run's step limit.
    pub limit: u32,
    /// Whether the run's reward is Gymnasium's own (Fu et al.'s `minus_one_per_step` is not).
    pub gymnasium_reward: bool,
}

impl ReturnScale {
    /// What an episode's return is made of, in words.
    pub fn returns(&self) -> &'static str {
        if self.gymnasium_reward {
            self.spec.returns
        } else {
            "with Fu et al.'s reward, −1 every step until the car reaches the flag, so an episode that never gets \
             there scores minus its step limit"
        }
    }

    /// The most an episode of this run can score, where every step can earn the same.
    pub fn max_return(&self) -> Option<f64> {
        self.spec.max_step_reward.map(|step| step * f64::from(self.limit))
    }

    /// Gymnasium's solved threshold, where the run's reward is the one it is for.
    pub fn threshold(&self) -> Option<f64> {
        self.spec.reward_threshold.filter(|_| self.gymnasium_reward)
    }

    /// Whether the threshold is for another step limit than this run's.
    pub fn limit_differs(&self) -> bool {
        self.limit != self.spec.max_episode_steps
    }
}

/// Makes the environment of `config`, wrapped in its time limit.
pub fn make(config: &EnvConfig) -> Result<TimeLimit, EnvError> {
    if config.external.is_some() {
        return Err(EnvError::External(config.id.clone()));
    }
    let spec = spec(&config.id)?;
    if config.continuous_car_reward.is_some() && spec.id != "MountainCarContinuous-v0" {
        return Err(EnvError::BadConfig(format!(
            "continuous_car_reward applies to MountainCarContinuous-v0 only, not {}",
            spec.id
        )));
    }
    let max_steps = config.max_episode_steps.unwrap_or(spec.max_episode_steps);
    if max_steps == 0 {
        return Err(EnvError::BadConfig("max_episode_steps must be at least 1".into()));
    }
    let env: Box<dyn Env> = match spec.id {
        "CartPole-v1" => Box::new(CartPole::default()),
        "Pendulum-v1" => Box::new(Pendulum::default()),
        "MountainCar-v0" => Box::new(MountainCar::default()),
        "MountainCarContinuous-v0" => {
            Box::new(MountainCarContinuous::new(config.continuous_car_reward.unwrap_or_default()))
        }
        "Reacher-v5" => Box::new(Reacher::default()),
        other => unreachable!("{other} is in ENV_SPECS but not in make"),
    };
    Ok(TimeLimit { env, spec, max_steps, elapsed: 0 })
}

/// Gymnasium's `TimeLimit`: truncates the episode after `max_steps` steps.
pub struct TimeLimit {
    env: Box<dyn Env>,
    spec: &'static EnvSpec,
    max_steps: u32,
    elapsed: u32,
}

impl std::fmt::Debug for TimeLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TimeLimit")
            .field("id", &self.spec.id)
            .field("max_steps", &self.max_steps)
            .field("elapsed", &self.elapsed)
            .finish()
    }
}

impl TimeLimit {
    /// The spec of the wrapped environment.
    pub fn spec(&self) -> &'static EnvSpec {
        self.spec
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> u32 {
        self.elapsed
    }
}

impl Env for TimeLimit {
    fn spaces(&self) -> &Spaces {
        self.env.spaces()
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.elapsed = 0;
        self.env.reset(seed, obs);
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Step {
        let mut step = self.env.step(action, obs);
        self.elapsed += 1;
        step.truncated |= self.elapsed >= self.max_steps;
        step
    }

    fn state(&self) -> Vec<f64> {
        self.env.state()
    }

    fn set_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        self.env.set_state(state, obs)?;
        self.elapsed = 0;
        Ok(())
    }

    fn features(&self, out: &mut [f64]) {
        self.env.features(out)
    }
}
