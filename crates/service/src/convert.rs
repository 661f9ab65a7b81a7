//! Wire types to domain types and back: every proto ↔ domain conversion lives here.

use rewardmux_envs::Space;
use rewardmux_proto::v1;

use crate::ServiceError;

/// Field widths of the run, against which every batch is checked.
#[derive(Debug, Clone)]
pub struct BatchShape {
    /// Observation width.
    pub obs_dim: usize,
    /// Action space (for checking actions).
    pub action_space: Space,
    /// Number of shaping signals.
    pub num_signals: usize,
    /// Most transitions one batch may carry.
    pub max_transitions: usize,
}

/// Checks a batch completely before anything of it is used: lengths against the run's shapes, values
/// finite, actions inside the action space. Returns the number of transitions.
pub fn validate_batch(batch: &v1::TransitionBatch, shape: &BatchShape) -> Result<usize, ServiceError> {
    let n = batch.len as usize;
    if n > shape.max_transitions {
        return Err(ServiceError::InvalidBatch(format!(
            "batch of {n} transitions exceeds the limit of {}",
            shape.max_transitions
        )));
    }
    let a = shape.action_space.flat_dim();
    let (d, k) = (shape.obs_dim, shape.num_signals);
    let fields: [(&str, usize, usize); 7] = [
        ("obs", batch.obs.len(), n * d),
        ("action", batch.action.len(), n * a),
        ("reward", batch.reward.len(), n),
        ("next_obs", batch.next_obs.len(), n * d),
        ("phi", batch.phi.len(), n * k),
        ("next_phi", batch.next_phi.len(), n * k),
        ("weights_version", batch.weights_version.len(), n),
    ];
    for (name, got, expected) in fields {
        if got != expected {
            return Err(ServiceError::InvalidBatch(format!(
                "{name} has {got} values, expected {expected} ({n} transitions)"
            )));
        }
    }
    for (name, got) in [("terminated", batch.terminated.len()), ("truncated", batch.truncated.len())] {
        if got != n {
            return Err(ServiceError::InvalidBatch(format!("{name} has {got} values, expected {n}")));
        }
    }
    for (name, values) in [
        ("obs", &batch.obs),
        ("action", &batch.action),
        ("reward", &batch.reward),
        ("next_obs", &batch.next_obs),
        ("phi", &batch.phi),
        ("next_phi", &batch.next_phi),
    ] {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(ServiceError::InvalidBatch(format!("{name}[{i}] = {} is not finite", values[i])));
        }
    }
    for t in 0..n {
        shape
            .action_space
            .check(&batch.action[t * a..(t + 1) * a])
            .map_err(|e| ServiceError::InvalidBatch(format!("transition {t}: {e}")))?;
    }
    for (i, e) in batch.episodes.iter().enumerate() {
        if !e.env_return.is_finite() {
            return Err(ServiceError::InvalidBatch(format!("episode {i} return is not finite")));
        }
    }
    Ok(n)
}

/// Appends one transition (columns of row `t` of the worker's step buffers) to a batch.
#[allow(clippy::too_many_arguments)]
pub fn push_transition(
    batch: &mut v1::TransitionBatch,
    obs: &[f32],
    action: &[f32],
    reward: f32,
    next_obs: &[f32],
    terminated: bool,
    truncated: bool,
    phi: &[f32],
    next_phi: &[f32],
    weights_version: u64,
) {
    batch.len += 1;
    batch.obs.extend_from_slice(obs);
    batch.action.extend_from_slice(action);
    batch.reward.push(reward);
    batch.next_obs.extend_from_slice(next_obs);
    batch.terminated.push(terminated);
    batch.truncated.push(truncated);
    batch.phi.extend_from_slice(phi);
    batch.next_phi.extend_from_slice(next_phi);
    batch.weights_version.push(weights_version);
}

impl From<ServiceError> for tonic::Status {
    fn from(e: ServiceError) -> Self {
        match e {
            ServiceError::InvalidBatch(m) => tonic::Status::invalid_argument(m),
            ServiceError::UnknownWorker(id) => {
                tonic::Status::failed_precondition(format!("unknown worker id {id}: register first"))
            }
            ServiceError::Stopping => tonic::Status::unavailable("the learner is shutting down"),
            other => tonic::Status::internal(other.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> BatchShape {
        BatchShape { obs_dim: 2, action_space: Space::Discrete { n: 2 }, num_signals: 1, max_transitions: 4 }
    }

    fn good() -> v1::TransitionBatch {
        let mut b = v1::TransitionBatch { worker_id: 1, ..Default::default() };
        push_transition(&mut b, &[0.0, 1.0], &[1.0], 1.0, &[0.5, 0.5], false, false, &[0.1], &[0.2], 3);
        push_transition(&mut b, &[0.0, 1.0], &[0.0], 1.0, &[0.5, 0.5], true, false, &[0.1], &[0.2], 3);
        b
    }

    #[test]
    fn a_well_formed_batch_passes() {
        assert_eq!(validate_batch(&good(), &shape()).unwrap(), 2);
    }

    #[test]
    fn each_malformation_is_named() {
        type Breaker = fn(&mut v1::TransitionBatch);
        let cases: [(Breaker, &str); 8] = [
            (|b| b.obs.pop().map(drop).unwrap_or(()), "obs has 3 values, expected 4"),
            (|b| b.len = 3, "expected"),
            (|b| b.reward[1] = f32::NAN, "reward[1] = NaN is not finite"),
            (|b| b.next_phi[0] = f32::INFINITY, "next_phi[0] = inf is not finite"),
            (|b| b.action[0] = 2.0, "transition 0: bad action"),
            (|b| b.terminated.push(true), "terminated has 3 values"),
            (|b| b.len = 9, "exceeds the limit of 4"),
            (
                |b| {
                    *b = v1::TransitionBatch { worker_id: 1, ..Default::default() };
                    b.episodes.push(v1::EpisodeSummary { env_return: f64::NAN, length: 3, weights_version: 1 });
                },
                "episode 0 return is not finite",
            ),
        ];
        for (breaker, expected) in cases {
            let mut b = good();
            breaker(&mut b);
            let err = validate_batch(&b, &shape()).unwrap_err().to_string();
            assert!(err.contains(expected), "{err} lacks {expected}");
        }
    }
}
