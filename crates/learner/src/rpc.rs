//! The gRPC face of the learner: each handler is a thin step over [`Shared`], whose work is done by the
//! state module (admission) or the learner thread (insertion, updates, checkpoints).

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use rewardmux_proto::v1;
use rewardmux_proto::v1::learner_server::Learner as LearnerRpc;
use rewardmux_service::ServiceError;
use rewardmux_service::convert::environment_mismatch;
use tokio::sync::oneshot;
use tokio_stream::wrappers::{ReceiverStream, WatchStream};
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

use crate::state::{Command, Shared, unix_ms};
use crate::status;

/// The learner's `rewardmux.v1.Learner` service.
#[derive(Clone)]
pub struct LearnerService {
    shared: Arc<Shared>,
}

impl LearnerService {
    /// The service over `shared`.
    pub fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send>>;

/// Ingests a worker's batches in order and answers each with an ack; the first refusal ends the stream
/// (after telling the worker why). Marks the worker disconnected when the stream ends.
async fn serve_batches(
    shared: Arc<Shared>,
    mut inbound: Streaming<v1::TransitionBatch>,
    acks: tokio::sync::mpsc::Sender<Result<v1::BatchAck, Status>>,
) {
    let mut worker = None;
    loop {
        let next = tokio::select! {
            next = inbound.next() => next,
            () = shared.cancel.cancelled() => None,
        };
        let Some(message) = next else { break };
        let reply = match message {
            Ok(batch) => {
                worker = Some(batch.worker_id);
                shared.ingest(batch).await
            }
            Err(status) => Err(status),
        };
        let failed = reply.is_err();
        // A failed send means the client left.
        if acks.send(reply).await.is_err() || failed {
            break;
        }
    }
    if let Some(id) = worker {
        shared.lock().workers.disconnected(id);
    }
}

#[tonic::async_trait]
impl LearnerRpc for LearnerService {
    async fn register(&self, request: Request<v1::RegisterRequest>) -> Result<Response<v1::RegisterResponse>, Status> {
        let request = request.into_inner();
        if let Some(why) = environment_mismatch(&self.shared.environment, request.environment.as_ref()) {
            tracing::warn!("refused worker {:?}: {why}", request.name);
            return Err(Status::failed_precondition(why));
        }
        let mut state = self.shared.lock();
        state.counters.next_worker_id += 1;
        let worker_id = state.counters.next_worker_id;
        let num_envs = if request.num_envs == 0 { self.shared.num_envs } else { request.num_envs };
        state.workers.register(worker_id, request.name, num_envs, unix_ms());
        Ok(Response::new(status::registration(&self.shared, worker_id, state.counters.weights_version)))
    }

    type StreamTransitionsStream = BoxStream<v1::BatchAck>;

    async fn stream_transitions(
        &self,
        request: Request<Streaming<v1::TransitionBatch>>,
    ) -> Result<Response<Self::StreamTransitionsStream>, Status> {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tokio::spawn(serve_batches(self.shared.clone(), request.into_inner(), tx));
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    type WatchWeightsStream = BoxStream<v1::Weights>;

    async fn watch_weights(
        &self,
        request: Request<v1::WatchWeightsRequest>,
    ) -> Result<Response<Self::WatchWeightsStream>, Status> {
        let id = request.into_inner().worker_id;
        if !self.shared.lock().workers.contains(id) {
            return Err(ServiceError::UnknownWorker(id).into());
        }
        // Ends when the learner thread drops the sender, after publishing the final version.
        let stream = WatchStream::new(self.shared.weights.clone()).map(|w| Ok(v1::Weights::clone(&w)));
        Ok(Response::new(Box::pin(stream)))
    }

    async fn get_status(&self, _: Request<v1::StatusRequest>) -> Result<Response<v1::LearnerStatus>, Status> {
        Ok(Response::new(current_status(&self.shared)))
    }

    type WatchStatusStream = BoxStream<v1::LearnerStatus>;

    async fn watch_status(
        &self,
        request: Request<v1::WatchStatusRequest>,
    ) -> Result<Response<Self::WatchStatusStream>, Status> {
        let interval = Duration::from_millis(u64::from(request.into_inner().interval_ms.max(50)));
        let shared = self.shared.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        tokio::spawn(async move {
            let mut ticker = tokio::time::interval(interval);
            loop {
                tokio::select! {
                    _ = ticker.tick() => {}
                    () = shared.cancel.cancelled() => break,
                }
                if tx.send(Ok(current_status(&shared))).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn checkpoint(&self, _: Request<v1::CheckpointRequest>) -> Result<Response<v1::CheckpointResponse>, Status> {
        let (tx, rx) = oneshot::channel();
        self.shared.send(Command::Checkpoint(tx))?;
        let (path, updates) =
            rx.await.map_err(|_| ServiceError::Stopping)?.map_err(|e| Status::internal(format!("checkpoint: {e}")))?;
        Ok(Response::new(v1::CheckpointResponse { path: path.display().to_string(), updates }))
    }

    async fn shutdown(&self, _: Request<v1::ShutdownRequest>) -> Result<Response<v1::ShutdownResponse>, Status> {
        // The learner thread writes the final checkpoint when it sees the cancellation.
        self.shared.cancel.cancel();
        self.shared.limiter.cancel();
        Ok(Response::new(v1::ShutdownResponse {}))
    }
}

/// The status now (rates refreshed when a second has passed).
pub fn current_status(shared: &Shared) -> v1::LearnerStatus {
    let mut state = shared.lock();
    let (steps, updates) = (state.progress.env_steps, state.learner.updates);
    state.rates.advance(steps, updates);
    status::learner_status(&state, shared.limiter.describe())
}
