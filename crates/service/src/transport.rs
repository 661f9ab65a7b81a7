//! What a learner and its clients agree on: the default port and URL, the largest message, the
//! HTTP/2 windows, and the one way a client connects (TLS, token, limits); and server reflection.

use std::path::Path;
use std::time::Duration;

use rewardmux_proto::v1::learner_client::LearnerClient;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

use crate::ServiceError;
use crate::auth::AttachToken;

/// Largest gRPC message the learner accepts (a batch of 4096 Reacher transitions is ~0.5 MB).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

/// The learner's gRPC port unless told otherwise (the CLI's default, the Kubernetes manifests').
pub const DEFAULT_PORT: u16 = 50051;
/// Where clients look for a learner unless told otherwise.
pub const DEFAULT_URL: &str = "http://127.0.0.1:50051";

/// HTTP/2 flow-control windows of the learner's connections. The 64 KiB default needs several round
/// trips per large batch; flow control toward the rate limiter is the workers' credits, not these.
pub const STREAM_WINDOW_BYTES: u32 = 4 << 20;
/// Connection-wide window (all streams of one worker).
pub const CONNECTION_WINDOW_BYTES: u32 = 16 << 20;

/// A learner client that attaches the bearer token.
pub type Client = LearnerClient<InterceptedService<Channel, AttachToken>>;

/// A learner client over one connection to `url`: the learner's flow-control windows and message
/// limit, TLS verified against `tls_ca` when given, and the bearer token on every request.
pub async fn learner_client(url: &str, token: Option<&str>, tls_ca: Option<&Path>) -> Result<Client, ServiceError> {
    let mut endpoint = tonic::transport::Endpoint::from_shared(url.to_owned())?
        .connect_timeout(Duration::from_secs(5))
        .initial_stream_window_size(STREAM_WINDOW_BYTES)
        .initial_connection_window_size(CONNECTION_WINDOW_BYTES);
    match tls_ca {
        Some(ca) => {
            let pem = std::fs::read(ca).map_err(ServiceError::read(ca))?;
            let certificate = tonic::transport::Certificate::from_pem(pem);
            endpoint = endpoint.tls_config(tonic::transport::ClientTlsConfig::new().ca_certificate(certificate))?;
        }
        None if url.starts_with("https://") => {
            let hint = "an https:// learner needs --tls-ca: the PEM certificate of the CA that signed its certificate";
            return Err(ServiceError::Tls(hint.into()));
        }
        None => {}
    }
    let channel = endpoint.connect().await.map_err(explain_tls)?;
    Ok(LearnerClient::with_interceptor(channel, AttachToken::new(token)?)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES))
}

/// Turns rustls' refusal of a self-signed certificate used as the server's own into advice.
fn explain_tls(e: tonic::transport::Error) -> ServiceError {
    let mut text = e.to_string();
    let mut source = std::error::Error::source(&e);
    while let Some(s) = source {
        text.push_str(&s.to_string());
        source = s.source();
    }
    if text.contains("CaUsedAsEndEntity") {
        return ServiceError::Tls(
            "the learner's certificate is a CA certificate (self-signed with CA:TRUE, as `openssl req -x509` \
             makes by default); serve a certificate signed by a CA and pass that CA to --tls-ca \
             (`rewardmux tls init DIR` writes both)"
                .into(),
        );
    }
    ServiceError::Transport(e)
}

/// The health service's name, which every rewardmux server serves.
pub const HEALTH_SERVICE: &str = "grpc.health.v1.Health";

/// Server reflection in both protocol versions — `v1`, and `v1alpha`, the only one Python's
/// grpcio-reflection and `grpc_cli` speak — listing exactly `served` (the rewardmux services this server
/// answers), health and reflection itself, so a stock client never discovers a service that would
/// answer UNIMPLEMENTED.
pub fn reflection_services(
    served: &[&'static str],
) -> Result<
    (
        tonic_reflection::server::v1::ServerReflectionServer<
            impl tonic_reflection::server::v1::ServerReflection + use<>,
        >,
        tonic_reflection::server::v1alpha::ServerReflectionServer<
            impl tonic_reflection::server::v1alpha::ServerReflection + use<>,
        >,
    ),
    ServiceError,
> {
    let reflection = ["grpc.reflection.v1.ServerReflection", "grpc.reflection.v1alpha.ServerReflection"];
    let builder = || {
        let names = served.iter().copied().chain([HEALTH_SERVICE]).chain(reflection);
        names.fold(
            tonic_reflection::server::Builder::configure()
                .register_encoded_file_descriptor_set(rewardmux_proto::FILE_DESCRIPTOR_SET)
                .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET),
            |builder, name| builder.with_service_name(name),
        )
    };
    Ok((builder().build_v1()?, builder().build_v1alpha()?))
}
