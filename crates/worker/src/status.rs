//! A worker's own status server (gRPC status, health and reflection, behind the token) and its
//! Prometheus metrics, both read from the worker's counters.

use std::net::SocketAddr;
use std::sync::Arc;

use rewardmux_proto::v1;
use rewardmux_proto::v1::worker_server::{Worker as WorkerRpc, WorkerServer};
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::{Request, Response, Status};

use crate::counters::WorkerCounters;
use rewardmux_service::ServiceError;
use rewardmux_service::auth::RequireToken;

/// The port of a worker's own status and health server in the Kubernetes manifests (`--listen`).
pub const DEFAULT_STATUS_PORT: u16 = 50052;

/// The worker's own status service.
#[derive(Debug, Clone)]
pub struct WorkerStatusService {
    counters: Arc<WorkerCounters>,
}

#[tonic::async_trait]
impl WorkerRpc for WorkerStatusService {
    async fn get_status(&self, _: Request<v1::StatusRequest>) -> Result<Response<v1::WorkerStatus>, Status> {
        Ok(Response::new(self.counters.snapshot()))
    }
}

/// A worker's Prometheus metrics (`rewardmux_worker_*`), read from its counters at scrape time.
#[derive(Debug, Clone)]
pub struct WorkerMetrics(pub Arc<WorkerCounters>);

impl prometheus_client::collector::Collector for WorkerMetrics {
    fn encode(&self, mut encoder: prometheus_client::encoding::DescriptorEncoder<'_>) -> std::fmt::Result {
        let s = self.0.snapshot();
        let mut f = rewardmux_service::metrics::Families::new(&mut encoder, "rewardmux_worker_");
        f.counter("env_steps", "Environment steps taken by this worker", s.env_steps)?;
        f.counter("episodes", "Episodes finished by this worker", s.episodes)?;
        f.counter(
            "skipped_nonfinite",
            "Transitions not sent because a shaping potential was not finite",
            s.skipped_nonfinite,
        )?;
        f.gauge("connected", "1 while registered with the learner", f64::from(u8::from(s.connected)))?;
        f.gauge("weights_version", "Version of the policy weights the worker acts with", s.weights_version as f64)
    }
}

/// Serves the worker's status and health on `listen` until `cancel` fires; returns the bound address
/// and the server future.
pub async fn serve_worker_status(
    listen: SocketAddr,
    counters: Arc<WorkerCounters>,
    token: Option<String>,
    cancel: CancellationToken,
) -> Result<(SocketAddr, impl std::future::Future<Output = Result<(), ServiceError>>), ServiceError> {
    let listener = tokio::net::TcpListener::bind(listen).await.map_err(ServiceError::bind(listen))?;
    let addr = listener.local_addr().map_err(ServiceError::bind(listen))?;
    let (reporter, health) = tonic_health::server::health_reporter();
    reporter.set_serving::<WorkerServer<WorkerStatusService>>().await;
    let auth = RequireToken::new(token);
    let service = InterceptedService::new(WorkerServer::new(WorkerStatusService { counters }), auth.clone());
    let served = [<WorkerServer<WorkerStatusService> as tonic::server::NamedService>::NAME];
    let (reflection, reflection_v1alpha) = rewardmux_service::transport::reflection_services(&served)?;
    let reflection = InterceptedService::new(reflection, auth.clone());
    let reflection_v1alpha = InterceptedService::new(reflection_v1alpha, auth);
    let serve = async move {
        rewardmux_service::transport::server_builder()
            .add_service(health)
            .add_service(service)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .serve_with_incoming_shutdown(rewardmux_service::transport::nodelay_incoming(listener), async move {
                cancel.cancelled().await
            })
            .await
            .map_err(ServiceError::from)
    };
    Ok((addr, serve))
}
