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

/// HTTP/2 pings on an idle connection, both ways: a peer whose machine died is seen within
/// interval + timeout instead of never.
pub const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(30);
/// How long a ping may go unanswered before the connection is dropped.
pub const KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(10);
/// Concurrent HTTP/2 streams per connection a server allows (a worker uses three).
pub const MAX_CONCURRENT_STREAMS: u32 = 64;

/// The accepted connections of `listener`, each with `TCP_NODELAY` set. tonic's own `tcp_nodelay`
/// applies only to listeners it binds itself; without it a response that leaves in two segments waits
/// for the peer's delayed ACK (~40 ms a `Register`).
pub fn nodelay_incoming(
    listener: tokio::net::TcpListener,
) -> impl tokio_stream::Stream<Item = std::io::Result<tokio::net::TcpStream>> {
    use tokio_stream::StreamExt;
    tokio_stream::wrappers::TcpListenerStream::new(listener).map(|accepted| {
        let stream = accepted?;
        // Only a latency matter: a socket that refuses it still serves.
        if let Err(e) = stream.set_nodelay(true) {
            tracing::warn!("TCP_NODELAY not set on an accepted connection: {e}");
        }
        Ok(stream)
    })
}

/// A server builder with the limits and keepalive every rewardmux server uses.
pub fn server_builder() -> tonic::transport::Server {
    tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(KEEPALIVE_INTERVAL))
        .http2_keepalive_timeout(Some(KEEPALIVE_TIMEOUT))
        .max_concurrent_streams(MAX_CONCURRENT_STREAMS)
}

/// A learner client that attaches the bearer token.
pub type Client = LearnerClient<InterceptedService<Channel, AttachToken>>;

/// A learner client over one connection to `url`: the learner's flow-control windows and message
/// limit, TLS verified against `tls_ca` when given, and the bearer token on every request.
pub async fn learner_client(url: &str, token: Option<&str>, tls_ca: Option<&Path>) -> Result<Client, ServiceError> {
    let url = &learner_url(url);
    let mut endpoint = tonic::transport::Endpoint::from_shared(url.to_owned())?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(KEEPALIVE_INTERVAL)
        .keep_alive_timeout(KEEPALIVE_TIMEOUT)
        .keep_alive_while_idle(true)
        .initial_stream_window_size(STREAM_WINDOW_BYTES)
        .initial_connection_window_size(CONNECTION_WINDOW_BYTES);
    if token.is_some() && tls_ca.is_none() && !is_loopback_url(url) {
        tracing::warn!("the token goes to {url} in plaintext: serve TLS and connect with https:// and --tls-ca");
    }
    match tls_ca {
        Some(_) if !url.starts_with("https://") => {
            return Err(ServiceError::Tls(format!(
                "--tls-ca is given but {url} is not https://: write https://HOST:PORT to connect with TLS"
            )));
        }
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
    let channel = endpoint.connect().await.map_err(|e| explain_connect(url, e))?;
    Ok(LearnerClient::with_interceptor(channel, AttachToken::new(token)?)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES))
}

/// `given` as a URL: `HOST:PORT` means `http://HOST:PORT`, as the Python worker and `--listen` read an
/// address (before, the Rust clients refused it with "invalid URL, scheme is missing", and the worker
/// hid that behind "transport error" while it retried for ever).
pub fn learner_url(given: &str) -> String {
    if given.contains("://") { given.to_owned() } else { format!("http://{given}") }
}

/// Whether `url`'s host is a loopback address (`localhost`, 127.0.0.0/8, `[::1]`).
pub fn is_loopback_url(url: &str) -> bool {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let host = rest.split('/').next().unwrap_or("");
    let host = match host.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(h, _)| h),
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Why connecting to `url` failed, said once: rustls' refusal of a self-signed certificate used as
/// the server's own as advice, anything else as its innermost cause.
fn explain_connect(url: &str, e: tonic::transport::Error) -> ServiceError {
    let (mut text, mut innermost) = (e.to_string(), e.to_string());
    let mut source = std::error::Error::source(&e);
    while let Some(s) = source {
        innermost = s.to_string();
        text.push_str(&innermost);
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
    ServiceError::Unreachable { url: url.to_owned(), cause: innermost }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_without_a_scheme_is_an_http_url() {
        assert_eq!(learner_url("127.0.0.1:50051"), "http://127.0.0.1:50051");
        assert_eq!(learner_url("learner-0.learner:50051"), "http://learner-0.learner:50051");
        for url in ["http://h:1", "https://h:1"] {
            assert_eq!(learner_url(url), url);
        }
    }
}
