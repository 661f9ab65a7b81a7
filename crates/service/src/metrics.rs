//! A Prometheus endpoint (`GET /metrics`, OpenMetrics text) for the learner and the workers, off unless
//! asked for. Values are read at scrape time from the same state the gRPC status reports, through
//! prometheus-client [`Collector`]s, so the two never disagree and nothing is updated on the hot path.

use std::net::SocketAddr;

use axum::http::header::CONTENT_TYPE;
pub use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::{Registry, Unit};
use tokio_util::sync::CancellationToken;

use crate::ServiceError;

/// The path the endpoint serves.
pub const METRICS_PATH: &str = "/metrics";

/// The port `--metrics-listen` uses in examples and the Kubernetes manifests (node_exporter's 9100
/// is taken on many nodes; 9464 is the OpenTelemetry Prometheus exporter's and often free).
pub const DEFAULT_METRICS_PORT: u16 = 9464;

/// Binds `listen` and returns the bound address and a future serving `collector` at
/// [`METRICS_PATH`] until `cancel` fires. With `tokens`, a scrape must carry one of them as a bearer
/// token (Prometheus: `authorization: { credentials_file: … }`); without, only a loopback address is
/// served, as the metrics show the run (worker names, progress) to whoever can reach them.
pub async fn serve_metrics(
    listen: SocketAddr,
    collector: impl Collector,
    tokens: Vec<String>,
    cancel: CancellationToken,
) -> Result<(SocketAddr, impl std::future::Future<Output = Result<(), ServiceError>>), ServiceError> {
    check_exposure(listen, !tokens.is_empty())?;
    let mut registry = Registry::default();
    registry.register_collector(Box::new(collector));
    let registry = std::sync::Arc::new(registry);
    let tokens = std::sync::Arc::new(tokens);
    let listener = tokio::net::TcpListener::bind(listen).await.map_err(ServiceError::bind(listen))?;
    let addr = listener.local_addr().map_err(ServiceError::bind(listen))?;
    let app = axum::Router::new().route(
        METRICS_PATH,
        axum::routing::get(move |headers: axum::http::HeaderMap| async move {
            if !tokens.is_empty() && !carries_one_of(&headers, &tokens) {
                return Err(axum::http::StatusCode::UNAUTHORIZED);
            }
            let mut body = String::new();
            match prometheus_client::encoding::text::encode(&mut body, &registry) {
                Ok(()) => Ok(([(CONTENT_TYPE, "application/openmetrics-text; version=1.0.0; charset=utf-8")], body)),
                Err(_) => Err(axum::http::StatusCode::INTERNAL_SERVER_ERROR),
            }
        }),
    );
    let serve = async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move { cancel.cancelled().await })
            .await
            .map_err(ServiceError::bind(addr))
    };
    Ok((addr, serve))
}

/// Refuses to serve /metrics on an address others can reach without a token: the metrics show the
/// run (worker names, progress) to whoever can reach them.
pub fn check_exposure(listen: SocketAddr, has_token: bool) -> Result<(), ServiceError> {
    if has_token || listen.ip().is_loopback() {
        return Ok(());
    }
    Err(ServiceError::Exposed(format!(
        "/metrics on {listen} without a token would show the run to anyone who reaches it: give the \
         process a token (--token-file; scrapers send it as a bearer token) or --metrics-listen on 127.0.0.1"
    )))
}

/// Whether `headers` carry `authorization: Bearer <one of tokens>`, read as the gRPC servers read it.
fn carries_one_of(headers: &axum::http::HeaderMap, tokens: &[String]) -> bool {
    let authorization = headers.get(axum::http::header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    authorization.and_then(crate::auth::bearer_of).is_some_and(|p| crate::auth::one_of(p, tokens))
}

/// Writes metric families into a scrape, with Prometheus naming: counters get `_total`, a unit its
/// suffix (`_seconds`), all under one prefix (`rewardmux_`, `rewardmux_worker_`).
pub struct Families<'a, 'b> {
    encoder: &'a mut DescriptorEncoder<'b>,
    prefix: &'static str,
}

impl<'a, 'b> Families<'a, 'b> {
    /// Families written into `encoder`, each name under `prefix`.
    pub fn new(encoder: &'a mut DescriptorEncoder<'b>, prefix: &'static str) -> Self {
        Self { encoder, prefix }
    }

    fn one(&mut self, name: &str, help: &str, unit: Option<&Unit>, metric: impl EncodeMetric) -> std::fmt::Result {
        let name = format!("{}{name}", self.prefix);
        let encoder = self.encoder.encode_descriptor(&name, help, unit, metric.metric_type())?;
        metric.encode(encoder)
    }

    /// A monotonic count.
    pub fn counter(&mut self, name: &str, help: &str, value: u64) -> std::fmt::Result {
        self.one(name, help, None, ConstCounter::new(value))
    }

    /// A monotonic sum of seconds.
    pub fn seconds_counter(&mut self, name: &str, help: &str, value: f64) -> std::fmt::Result {
        self.one(name, help, Some(&Unit::Seconds), ConstCounter::new(value))
    }

    /// A value that goes up and down.
    pub fn gauge(&mut self, name: &str, help: &str, value: f64) -> std::fmt::Result {
        self.one(name, help, None, ConstGauge::new(value))
    }

    /// One gauge per `label` value.
    pub fn labelled_gauge(
        &mut self,
        name: &str,
        help: &str,
        label: &str,
        values: impl IntoIterator<Item = (String, f64)>,
    ) -> std::fmt::Result {
        let name = format!("{}{name}", self.prefix);
        let mut family = self.encoder.encode_descriptor(&name, help, None, MetricType::Gauge)?;
        for (value_label, value) in values {
            let labels = [(label.to_owned(), value_label)];
            ConstGauge::new(value).encode(family.encode_family(&labels)?)?;
        }
        Ok(())
    }
}
