//! Environments for rewardmux: Gymnasium-exact classic control and MuJoCo Reacher, their spaces, a
//! vectorised form, and the shaping signals φ₁…φₙ defined over their named state features.
//!
//! No torch and no network here: the learner and the workers both build on this crate.
//!
//! ```
//! use rewardmux_envs::{Env, EnvConfig, make};
//!
//! let mut env = make(&EnvConfig::new("CartPole-v1")).unwrap();
//! let mut obs = [0.0f32; 4];
//! env.reset(Some(0), &mut obs);
//! let step = env.step(&[1.0], &mut obs);
//! assert_eq!(step.reward, 1.0);
//! ```
#![deny(missing_docs)]

mod classic;
mod env;
mod external;
mod negated_power;
mod reacher;
mod registry;
mod scan;
pub mod signals;
mod space;
mod vector;

pub use classic::{CartPole, ContinuousCarReward, MountainCar, MountainCarContinuous, Pendulum};
pub use env::{Env, Spaces, Step};
pub use external::{ExternalAction, ExternalEnv};
pub use reacher::{REACHER_XML, Reacher};
pub use registry::{ENV_SPECS, EnvConfig, EnvSpec, ReturnScale, TimeLimit, make, spec};
pub use signals::{SignalDef, SignalSet, SignalsConfig, potential_difference};
pub use space::Space;
pub use vector::{VecEnv, VecStep, VectorEnv};

/// Everything that can go wrong when making or driving an environment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// No environment has this id.
    #[error("unknown environment {0}")]
    UnknownEnv(String),
    /// A state given to `set_state` does not fit the environment.
    #[error("bad state: {0}")]
    BadState(String),
    /// An action outside the action space.
    #[error("bad action: {0}")]
    BadAction(String),
    /// An environment option that does not apply or is out of range.
    #[error("bad environment config: {0}")]
    BadConfig(String),
    /// A shaping signal that does not compile.
    #[error("bad shaping signal: {0}")]
    BadSignal(String),
    /// The environment is stepped by external workers, not in this process.
    #[error(
        "{0} is an external environment: it is stepped by Python workers (`python -m rewardmux_worker --env {0}`), not here"
    )]
    External(String),
    /// Stepping or resetting the environment failed where it runs (a Python exception, with its message).
    #[error("the environment failed: {0}")]
    Failed(String),
}
