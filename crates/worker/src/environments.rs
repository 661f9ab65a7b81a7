//! Where a worker's environment copies come from: the built-in environments, or (in the Python
//! worker's extension) Gymnasium's, behind one trait so that the rest of the worker is the same code.

use rewardmux_actor::RunConfig;
use rewardmux_actor::config::EnvironmentShape;
use rewardmux_envs::VectorEnv;
use rewardmux_service::ServiceError;

/// Makes a session's environment copies from the run's acting config.
pub trait Environments: Send + Sync + std::fmt::Debug {
    /// The environment this worker registers with, which the learner checks against the run's: the
    /// shape of what it will make, or a refusal of a run whose environment it cannot make.
    fn shape(&self, config: &RunConfig) -> Result<EnvironmentShape, ServiceError>;

    /// `copies` copies of the run's environment, reset with seeds `seed, seed + 1, …`.
    fn make(&self, config: &RunConfig, copies: usize, seed: u64) -> Result<Box<dyn VectorEnv>, ServiceError>;

    /// Runs `act`, the acting thread's loop over the copies [`Environments::make`] made. A Python
    /// worker's runs it with the thread known to Python throughout, so each step takes the GIL
    /// without making a new thread state (one made and destroyed per step cost about a fifth of its
    /// rate at one CartPole copy: docs/benchmarks.md).
    fn run_acting(&self, act: &mut (dyn FnMut() + Send)) {
        act();
    }
}

/// The environments built into rewardmux (`rewardmux env list`); an external one is refused.
#[derive(Debug, Clone, Copy, Default)]
pub struct BuiltinEnvironments;

impl Environments for BuiltinEnvironments {
    fn shape(&self, config: &RunConfig) -> Result<EnvironmentShape, ServiceError> {
        let environment = config.environment_shape()?;
        if environment.external {
            let id = &environment.id;
            return Err(ServiceError::Refused(format!(
                "the run's environment {id} is external: a worker must bring it (python -m rewardmux_worker --env {id})"
            )));
        }
        Ok(environment)
    }

    fn make(&self, config: &RunConfig, copies: usize, seed: u64) -> Result<Box<dyn VectorEnv>, ServiceError> {
        Ok(Box::new(config.make_envs(copies, seed)?))
    }
}
