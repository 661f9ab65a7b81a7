//! The optional bearer token: required on every RPC but health when the server has one.

use std::sync::Arc;

use tonic::{Request, Status};

/// A server-side interceptor: with a token, requests must carry `authorization: Bearer <token>`.
#[derive(Clone, Default)]
pub struct RequireToken(Option<Arc<str>>);

impl std::fmt::Debug for RequireToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "RequireToken(set)" } else { "RequireToken(none)" })
    }
}

impl RequireToken {
    /// Requires `token`, or nothing when `None`.
    pub fn new(token: Option<String>) -> Self {
        Self(token.map(Arc::from))
    }
}

impl tonic::service::Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.0 else { return Ok(request) };
        let given = request.metadata().get("authorization").and_then(|v| v.to_str().ok());
        match given.and_then(|v| v.strip_prefix("Bearer ")) {
            Some(token) if constant_time_eq(token.as_bytes(), expected.as_bytes()) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong bearer token")),
            None => Err(Status::unauthenticated("missing bearer token (authorization: Bearer …)")),
        }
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

/// Compares without an early exit, so timing does not reveal how much of a guess was right.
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
