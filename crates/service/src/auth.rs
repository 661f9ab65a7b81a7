//! The optional bearer token: required on every RPC but health when the server has one.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use tonic::{Request, Status};

/// A server-side interceptor: with a token, requests must carry `authorization: Bearer <token>`
/// (or one of the other tokens it also accepts, such as the operator's).
#[derive(Clone, Default)]
pub struct RequireToken {
    tokens: Vec<Arc<str>>,
    /// Where a connection whose RPC passed is vouched for, so it keeps its slot.
    vouched: Option<Vouched>,
}

impl std::fmt::Debug for RequireToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RequireToken({} tokens)", self.tokens.len())
    }
}

impl RequireToken {
    /// Requires `token`, or nothing when `None`.
    pub fn new(token: Option<String>) -> Self {
        Self { tokens: token.into_iter().map(Arc::from).collect(), vouched: None }
    }

    /// Vouches in `vouched` for the connection of every request that passes.
    pub fn vouching(mut self, vouched: Vouched) -> Self {
        self.vouched = Some(vouched);
        self
    }

    /// Also accepts `token` where a token is required (nothing changes when none is).
    pub fn also_accepting(mut self, token: Option<String>) -> Self {
        if !self.tokens.is_empty() {
            self.tokens.extend(token.map(Arc::from));
        }
        self
    }
}

/// The admitted connections by the peer's socket address, each with whether it has made an RPC that
/// passed the token check: the token interceptor vouches for a connection ([`Vouched::vouch`], from the
/// request's remote address), the connection reads it (`connections`: a connection without one is
/// closed soon after its preface).
#[derive(Clone, Default)]
pub struct Vouched(Arc<Mutex<HashMap<SocketAddr, Arc<AtomicBool>>>>);

impl std::fmt::Debug for Vouched {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Vouched")
    }
}

impl Vouched {
    fn open(&self) -> std::sync::MutexGuard<'_, HashMap<SocketAddr, Arc<AtomicBool>>> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The connection from `peer` made an RPC that passed the token check: it keeps its slot.
    pub fn vouch(&self, peer: SocketAddr) {
        if let Some(flag) = self.open().get(&peer) {
            flag.store(true, Ordering::Relaxed);
        }
    }

    pub(crate) fn enter(&self, peer: SocketAddr) -> VouchSlot {
        let flag = Arc::new(AtomicBool::new(false));
        self.open().insert(peer, Arc::clone(&flag));
        VouchSlot { vouched: self.clone(), peer, flag }
    }
}

/// A connection's entry in [`Vouched`], removed when it closes.
pub(crate) struct VouchSlot {
    vouched: Vouched,
    peer: SocketAddr,
    flag: Arc<AtomicBool>,
}

impl VouchSlot {
    /// Whether an RPC of this connection passed the token check.
    pub(crate) fn vouched(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }
}

impl Drop for VouchSlot {
    fn drop(&mut self) {
        self.vouched.open().remove(&self.peer);
    }
}

/// The bearer token `request` carries, if any.
pub fn bearer_token<T>(request: &Request<T>) -> Option<&str> {
    request.metadata().get("authorization").and_then(|v| v.to_str().ok()).and_then(bearer_of)
}

/// The token of an `authorization` value `Bearer <token>` (gRPC metadata or an HTTP header alike).
pub fn bearer_of(authorization: &str) -> Option<&str> {
    authorization.strip_prefix("Bearer ")
}

/// Whether `presented` is one of `tokens`, each compared in constant time.
pub fn one_of<T: AsRef<str>>(presented: &str, tokens: &[T]) -> bool {
    tokens.iter().any(|t| secrets_equal(presented, t.as_ref()))
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        if !self.tokens.is_empty() {
            match bearer_token(&request) {
                Some(token) if one_of(token, &self.tokens) => {}
                Some(_) => return Err(Status::unauthenticated("wrong bearer token")),
                None => return Err(Status::unauthenticated("missing bearer token (authorization: Bearer …)")),
            }
        }
        if let (Some(vouched), Some(peer)) = (&self.vouched, request.remote_addr()) {
            vouched.vouch(peer);
        }
        Ok(request)
    }
}

/// Whether `request` may do what only an operator may (Shutdown, Checkpoint): with an operator token
/// set, it must carry that one; without, the interceptor's check is enough.
pub fn require_operator<T>(request: &Request<T>, admin_token: Option<&str>) -> Result<(), Status> {
    let Some(expected) = admin_token else { return Ok(()) };
    match bearer_token(request) {
        Some(token) if secrets_equal(token, expected) => Ok(()),
        _ => Err(Status::permission_denied("Shutdown and Checkpoint need the operator token (--admin-token-file)")),
    }
}

/// A client-side interceptor adding the token to every request.
#[derive(Clone, Default)]
pub struct AttachToken(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl AttachToken {
    /// Attaches `token`, or nothing when `None`; fails on a token that is not printable ASCII.
    pub fn new(token: Option<&str>) -> Result<Self, crate::ServiceError> {
        token
            .map(|t| {
                format!("Bearer {t}")
                    .parse()
                    .map_err(|_| crate::ServiceError::Token("the token must be printable ASCII".into()))
            })
            .transpose()
            .map(Self)
    }
}

impl tonic::service::Interceptor for AttachToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            request.metadata_mut().insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// The metadata key under which a worker's streams carry its registration's secret.
pub const WORKER_SECRET_HEADER: &str = "x-rewardmux-worker-secret";
/// The metadata key under which a transition stream names its worker, so that the learner checks who
/// it is before it reads (and decodes) any batch of it.
pub const WORKER_ID_HEADER: &str = "x-rewardmux-worker-id";

/// A fresh registration secret: 128 bits from the operating system's generator, as hex.
pub fn new_worker_secret() -> String {
    use rand::Rng;
    format!("{:032x}", rand::rng().random::<u128>())
}

/// `message` as a request that carries `secret` (a hex string from [`new_worker_secret`]).
pub fn with_worker_secret<T>(message: T, secret: &str) -> Request<T> {
    let mut request = Request::new(message);
    if let Ok(value) = secret.parse() {
        request.metadata_mut().insert(WORKER_SECRET_HEADER, value);
    }
    request
}

/// `message` (a transition stream) as a request of worker `worker_id` proven by `secret`.
pub fn as_worker<T>(message: T, worker_id: u32, secret: &str) -> Request<T> {
    let mut request = with_worker_secret(message, secret);
    request.metadata_mut().insert(WORKER_ID_HEADER, worker_id.into());
    request
}

/// The worker id `request`'s metadata names, if any.
pub fn presented_worker_id<T>(request: &Request<T>) -> Option<u32> {
    request.metadata().get(WORKER_ID_HEADER).and_then(|v| v.to_str().ok()).and_then(|v| v.parse().ok())
}

/// The worker secret `request` carries, if any.
pub fn presented_worker_secret<T>(request: &Request<T>) -> Option<String> {
    request.metadata().get(WORKER_SECRET_HEADER).and_then(|v| v.to_str().ok()).map(str::to_owned)
}

/// Whether two secrets are equal, compared in constant time.
pub fn secrets_equal(a: &str, b: &str) -> bool {
    constant_time_eq(a.as_bytes(), b.as_bytes())
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Reads a token from a file (trailing newline removed) or the named environment variable; never from
/// a command-line argument, which other users of the machine can read.
pub fn load_token(file: Option<&std::path::Path>, env_var: &str) -> Result<Option<String>, crate::ServiceError> {
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(crate::ServiceError::read(path))?;
        let token = text.trim_end_matches(['\n', '\r']).to_owned();
        if token.is_empty() {
            return Err(crate::ServiceError::Token(format!("token file {} is empty", path.display())));
        }
        return Ok(Some(token));
    }
    Ok(std::env::var(env_var).ok().filter(|t| !t.is_empty()))
}
