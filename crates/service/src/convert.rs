//! Wire types to domain types and back: every proto ↔ domain conversion lives here (what a learner
//! checks of what arrives is the learner's, `rewardmux_learner::validate`).

use rewardmux_actor::config::EnvironmentShape;
use rewardmux_actor::{Adder, EpisodeEnd, Transitions};
use rewardmux_envs::Space;
use rewardmux_proto::v1;

use crate::ServiceError;

/// The wire form of an environment's shape (what a worker that brings its own sends at registration).
pub fn environment_message(shape: &EnvironmentShape) -> v1::EnvironmentShape {
    let (discrete_actions, action_low, action_high) = match &shape.action_space {
        Space::Discrete { n } => (*n, Vec::new(), Vec::new()),
        Space::Box { low, high } => (0, low.clone(), high.clone()),
    };
    v1::EnvironmentShape {
        id: shape.id.clone(),
        obs_dim: shape.obs_dim as u32,
        discrete_actions,
        action_low,
        action_high,
        signal_names: shape.signal_names.clone(),
    }
}

/// The columns of a validated batch, borrowed.
pub fn transitions(batch: &v1::TransitionBatch) -> Transitions<'_> {
    Transitions {
        obs: &batch.obs,
        action: &batch.action,
        reward: &batch.reward,
        next_obs: &batch.next_obs,
        terminated: &batch.terminated,
        truncated: &batch.truncated,
        phi: &batch.phi,
        next_phi: &batch.next_phi,
    }
}

/// A finished episode as the wire carries it, and back.
pub fn episode_summary(end: &EpisodeEnd) -> v1::EpisodeSummary {
    v1::EpisodeSummary {
        env_return: end.env_return,
        length: end.length,
        weights_version: end.weights_version,
        exploration: end.exploration,
        env_index: end.copy,
        incomplete: false,
    }
}

/// The domain form of a wire episode summary.
pub fn episode_end(summary: &v1::EpisodeSummary) -> EpisodeEnd {
    EpisodeEnd {
        env_return: summary.env_return,
        length: summary.length,
        exploration: summary.exploration,
        weights_version: summary.weights_version,
        copy: summary.env_index,
    }
}

/// The worker's adder: appends the environment loop's columns to the batch being filled, column by
/// column, with the policy version of every transition.
#[derive(Debug)]
pub struct WireAdder {
    /// The batch being filled.
    pub batch: v1::TransitionBatch,
}

impl WireAdder {
    /// An empty batch of `worker_id`.
    pub fn new(worker_id: u32) -> Self {
        Self { batch: v1::TransitionBatch { worker_id, ..Default::default() } }
    }

    /// The filled batch; an empty one of the same worker takes its place.
    pub fn take(&mut self) -> v1::TransitionBatch {
        let fresh = v1::TransitionBatch { worker_id: self.batch.worker_id, ..Default::default() };
        std::mem::replace(&mut self.batch, fresh)
    }
}

impl Adder for WireAdder {
    fn add(&mut self, t: &Transitions<'_>, copies: &[u32], weights_version: u64) {
        let b = &mut self.batch;
        b.len += t.len() as u32;
        b.obs.extend_from_slice(t.obs);
        b.action.extend_from_slice(t.action);
        b.reward.extend_from_slice(t.reward);
        b.next_obs.extend_from_slice(t.next_obs);
        b.terminated.extend_from_slice(t.terminated);
        b.truncated.extend_from_slice(t.truncated);
        b.phi.extend_from_slice(t.phi);
        b.next_phi.extend_from_slice(t.next_phi);
        b.weights_version.extend(std::iter::repeat_n(weights_version, t.len()));
        b.env_index.extend_from_slice(copies);
    }

    fn end_episode(&mut self, episode: EpisodeEnd) {
        self.batch.episodes.push(episode_summary(&episode));
    }

    fn end_unreported_episode(&mut self, copy: u32) {
        self.batch.episodes.push(v1::EpisodeSummary { env_index: copy, incomplete: true, ..Default::default() });
    }
}

impl From<ServiceError> for tonic::Status {
    fn from(e: ServiceError) -> Self {
        match e {
            ServiceError::InvalidBatch(m) => tonic::Status::invalid_argument(m),
            ServiceError::UnknownWorker(id) => {
                tonic::Status::failed_precondition(format!("unknown worker id {id}: register first"))
            }
            ServiceError::NotThisWorker(id) => tonic::Status::permission_denied(format!(
                "this stream may not act as worker {id}: send the worker_secret its registration returned in \
                 the {} metadata",
                crate::auth::WORKER_SECRET_HEADER
            )),
            e @ (ServiceError::TooManyWorkers(_) | ServiceError::TooManyFromPeer(..)) => {
                tonic::Status::resource_exhausted(e.to_string())
            }
            ServiceError::Stopping => tonic::Status::unavailable("the learner is shutting down"),
            other => tonic::Status::internal(other.to_string()),
        }
    }
}
