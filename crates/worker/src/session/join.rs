//! Joining a run: the acting config, the registration and the first weights, each within
//! [`JOIN_DEADLINE`]; what a session starts from.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rewardmux_actor::config::EnvironmentShape;
use rewardmux_actor::policy::{Actor, Exploration, PolicyShape};
use rewardmux_actor::{EnvironmentLoop, RunConfig};
use rewardmux_envs::VectorEnv;
use rewardmux_proto::v1;
use tokio_stream::StreamExt;
use tonic::{Status, Streaming};

use rewardmux_service::ServiceError;
use rewardmux_service::auth::with_worker_secret;
use rewardmux_service::convert::environment_message;
use rewardmux_service::transport::Client;

use super::{BATCH_STEPS, SessionEnd, WorkerOptions};
use crate::acting::{LatestWeights, SharedWeights};
use crate::counters::WorkerCounters;

fn lost(e: &Status) -> SessionEnd {
    SessionEnd::Lost { why: format!("{}: {}", e.code(), e.message()), joined: false }
}

/// How long the learner may take to answer each step of joining (the run config, the registration,
/// the first weights) before the session starts over: an answering learner takes milliseconds, and
/// HTTP/2 keepalive cannot tell one that stopped answering (its pings still answered) from a slow one.
pub const JOIN_DEADLINE: Duration = Duration::from_secs(30);

/// `call`'s output, or the end of the session when the learner did not answer `what` in time.
async fn answered<T>(what: &str, call: impl std::future::Future<Output = T>) -> Result<T, SessionEnd> {
    tokio::time::timeout(JOIN_DEADLINE, call).await.map_err(|_| SessionEnd::Lost {
        why: format!("the learner did not answer {what} within {} s", JOIN_DEADLINE.as_secs()),
        joined: false,
    })
}

/// The weights stream of a registration and its first message (or why the session ends).
async fn first_weights(
    client: &mut Client,
    held: &Identity,
) -> Result<(tonic::Streaming<v1::Weights>, v1::Weights), SessionEnd> {
    let request = with_worker_secret(v1::WatchWeightsRequest { worker_id: held.worker_id }, &held.secret);
    let mut weights =
        answered("WatchWeights", client.watch_weights(request)).await?.map_err(|e| lost(&e))?.into_inner();
    match answered("with the first weights", weights.next()).await? {
        Some(Ok(first)) => Ok((weights, first)),
        Some(Err(e)) => Err(lost(&e)),
        None => Err(SessionEnd::Lost { why: "weights stream closed".into(), joined: false }),
    }
}

/// A registration's id and the secret that proves it.
#[derive(Clone)]
pub(super) struct Identity {
    pub(super) worker_id: u32,
    pub(super) secret: String,
}

/// A session's start: registered, environments built from the learner's config, first weights in.
pub(super) struct Joined {
    pub(super) identity: Identity,
    pub(super) batch: usize,
    /// `train.lockstep`: one batch at a time, each acted with the policy trained on the one before.
    pub(super) lockstep: bool,
    pub(super) acting: EnvironmentLoop,
    pub(super) latest: Arc<SharedWeights>,
    pub(super) weights: Streaming<v1::Weights>,
}

/// How joining went: ready to act, or the session is already over.
pub(super) enum Join {
    Ready(Box<Joined>),
    Over(SessionEnd),
}

/// Reads the run's acting config, registers with the shape of the environment it describes (the learner
/// checks it, as it checks a Python worker's), builds the environment loop and waits for the first
/// weights. A refusal that retrying cannot fix is an error; a lost connection ends the session.
pub(super) async fn join(
    client: &mut Client,
    options: &WorkerOptions,
    counters: &WorkerCounters,
    identity: &mut Option<Identity>,
) -> Result<Join, ServiceError> {
    let reply = answered("GetRunConfig", client.get_run_config(v1::RunConfigRequest {})).await;
    let acting = match settled(reply)? {
        Ok(r) => r.acting_config_toml,
        Err(end) => return Ok(Join::Over(end)),
    };
    let config = RunConfig::from_toml(&acting)?;
    // Before anything is made or registered: a learner without an acting spec cannot be served.
    let acting_spec = config.agent.acting()?;
    // Making environments may take a while (a Python worker's Gymnasium copies): not on a runtime thread.
    let shape = tokio::task::block_in_place(|| options.environments.shape(&config))?;
    let requested = options.num_envs.unwrap_or(0) as u32;
    let environment = Some(environment_message(&shape));
    let worker_id = identity.as_ref().map_or(0, |i| i.worker_id);
    let request = v1::RegisterRequest { name: options.name.clone(), num_envs: requested, environment, worker_id };
    let request = match identity {
        Some(held) => with_worker_secret(request, &held.secret),
        None => tonic::Request::new(request),
    };
    let registration = match settled(answered("Register", client.register(request)).await)? {
        Ok(registration) => registration,
        Err(end) => return Ok(Join::Over(end)),
    };
    if registration.session > 1 {
        tracing::info!("registered again as worker {} (session {})", registration.worker_id, registration.session);
    }
    let held = Identity { worker_id: registration.worker_id, secret: registration.worker_secret.clone() };
    *identity = Some(held.clone());
    let copies = options.num_envs.unwrap_or(config.train.num_envs);
    let envs = tokio::task::block_in_place(|| options.environments.make(&config, copies, registration.seed))?;
    check_copies(envs.as_ref(), copies, &shape)?;
    let action_dim = shape.action_space.flat_dim();
    let shape = PolicyShape::of(&acting_spec, shape.obs_dim, &shape.action_space);
    counters.worker_id.store(u64::from(registration.worker_id), Ordering::Relaxed);
    counters.connected.store(true, Ordering::Relaxed);

    let (weights, first) = match first_weights(client, &held).await {
        Ok(joined) => joined,
        Err(end) => return Ok(Join::Over(end)),
    };
    if first.finished {
        return Ok(Join::Over(SessionEnd::Finished));
    }
    if first.params.len() != shape.num_params() {
        let (got, want) = (first.params.len(), shape.num_params());
        return Err(ServiceError::Refused(format!(
            "the learner's policy has {got} parameters, this worker expects {want}"
        )));
    }
    let actor = Actor::new(shape, first.params.clone(), Exploration::of(&acting_spec, copies, action_dim));
    let rng = rewardmux_actor::acting_rng(registration.seed);
    // In lockstep every step is a batch: the trainer's schedule, so one worker's run is `train`'s.
    let asked = if config.train.lockstep { copies } else { options.batch_transitions.unwrap_or(BATCH_STEPS * copies) };
    let batch = batch_size(asked, registration.max_batch_transitions as usize, copies)?;
    Ok(Join::Ready(Box::new(Joined {
        identity: held,
        batch,
        lockstep: config.train.lockstep,
        acting: EnvironmentLoop::of_boxed(envs, actor, first.version, rng)
            .with_max_abs_value(config.train.max_abs_value as f32),
        latest: Arc::new(SharedWeights::new(LatestWeights {
            version: first.version,
            params: first.params,
            finished: false,
        })),
        weights,
    })))
}

/// A learner's answer as joining takes it: the reply, or the end of the session for a lost connection;
/// a wrong token, an environment the run cannot use or a name it refuses is an error, since retrying
/// cannot fix them.
fn settled<T>(
    answer: Result<Result<tonic::Response<T>, Status>, SessionEnd>,
) -> Result<Result<T, SessionEnd>, ServiceError> {
    match answer {
        Err(end) => Ok(Err(end)),
        Ok(Ok(reply)) => Ok(Ok(reply.into_inner())),
        Ok(Err(e))
            if matches!(
                e.code(),
                tonic::Code::Unauthenticated | tonic::Code::FailedPrecondition | tonic::Code::InvalidArgument
            ) =>
        {
            Err(ServiceError::Refused(e.message().into()))
        }
        Ok(Err(e)) => Ok(Err(lost(&e))),
    }
}

/// Refuses environments that are not the copies asked for of the run's observation width.
fn check_copies(envs: &dyn VectorEnv, copies: usize, shape: &EnvironmentShape) -> Result<(), ServiceError> {
    if (envs.len(), envs.obs_dim()) == (copies, shape.obs_dim) {
        return Ok(());
    }
    Err(ServiceError::Refused(format!(
        "the environments made are {} copies of {} numbers per observation; the run's {} has {} and this worker \
         asked for {copies}",
        envs.len(),
        envs.obs_dim(),
        shape.id,
        shape.obs_dim
    )))
}

/// Transitions per batch: as asked, but never so many that one more step of every copy would take a
/// batch past the learner's limit (a batch is sent once it reaches the size, after a whole step).
fn batch_size(asked: usize, learner_limit: usize, copies: usize) -> Result<usize, ServiceError> {
    if copies > learner_limit {
        return Err(ServiceError::Refused(format!(
            "{copies} environment copies make more transitions per step than the learner's batch limit \
             {learner_limit}"
        )));
    }
    Ok(asked.min(learner_limit - (copies - 1)).max(1))
}
