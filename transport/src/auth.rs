//! Shared-token authentication: every RPC carries `authorization: Bearer <token>` (metadata),
//! checked by one interceptor that the server installs as a layer in front of all its services,
//! so a newly added service cannot forget it. Health and reflection are behind it too: on a bind
//! that needs a token, nothing about the server is public.

use std::fmt;
use std::sync::Arc;

use tonic::metadata::{AsciiMetadataValue, MetadataValue};
use tonic::service::Interceptor;
use tonic::{Request, Status};

use crate::error::TransportError;

const AUTHORIZATION: &str = "authorization";

/// A shared secret. `Debug` and `Display` never print it.
#[derive(Clone, PartialEq, Eq)]
pub struct AuthToken(Arc<str>);

impl AuthToken {
    /// Tokens are header values: visible ASCII without spaces, and not empty.
    pub fn new(token: impl Into<String>) -> Result<Self, TransportError> {
        let token = token.into();
        if token.is_empty() {
            return Err(TransportError::InvalidToken("it is empty"));
        }
        if !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(TransportError::InvalidToken("only visible ASCII without spaces is allowed"));
        }
        Ok(Self(token.into()))
    }

    fn bearer(&self) -> String {
        format!("Bearer {}", self.0)
    }
}

impl fmt::Debug for AuthToken {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("AuthToken(<redacted>)")
    }
}

/// Server side: with a token, an RPC without the right bearer token is UNAUTHENTICATED; without
/// one (a loopback bind), everything passes.
#[derive(Clone, Debug, Default)]
pub struct AuthInterceptor {
    expected: Option<Arc<[u8]>>,
}

impl AuthInterceptor {
    pub fn new(token: Option<&AuthToken>) -> Self {
        Self { expected: token.map(|t| t.bearer().into_bytes().into()) }
    }
}

impl Interceptor for AuthInterceptor {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.expected else { return Ok(req) };
        match req.metadata().get(AUTHORIZATION) {
            None => Err(Status::unauthenticated("missing `authorization: Bearer <token>` metadata")),
            Some(got) if constant_time_eq(got.as_bytes(), expected) => Ok(req),
            Some(_) => Err(Status::unauthenticated("invalid token")),
        }
    }
}

/// Client side: attaches the bearer token (when there is one) to every request.
#[derive(Clone, Debug, Default)]
pub struct BearerInterceptor {
    header: Option<AsciiMetadataValue>,
}

impl BearerInterceptor {
    pub fn new(token: Option<&AuthToken>) -> Self {
        // AuthToken::new admits only visible ASCII, which is always a valid header value.
        let header = token.map(|t| MetadataValue::try_from(t.bearer()).expect("token is visible ASCII"));
        Self { header }
    }
}

impl Interceptor for BearerInterceptor {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(h) = &self.header {
            req.metadata_mut().insert(AUTHORIZATION, h.clone());
        }
        Ok(req)
    }
}

/// Compares without an early exit, so the time taken does not reveal how much of a guess matched.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_header(v: &str) -> Request<()> {
        let mut r = Request::new(());
        r.metadata_mut().insert(AUTHORIZATION, v.parse().unwrap());
        r
    }

    #[test]
    fn tokens_must_be_visible_ascii() {
        assert!(AuthToken::new("").is_err());
        assert!(AuthToken::new("has space").is_err());
        assert!(AuthToken::new("naïve").is_err());
        let t = AuthToken::new("s3cret-token").unwrap();
        assert_eq!(format!("{t:?}"), "AuthToken(<redacted>)");
    }

    #[test]
    fn the_interceptor_wants_exactly_the_bearer_token() {
        let t = AuthToken::new("s3cret").unwrap();
        let mut i = AuthInterceptor::new(Some(&t));
        assert!(i.call(with_header("Bearer s3cret")).is_ok());
        for bad in ["Bearer s3creT", "Bearer s3cret2", "s3cret", "Basic s3cret"] {
            assert_eq!(i.call(with_header(bad)).unwrap_err().code(), tonic::Code::Unauthenticated, "{bad}");
        }
        assert_eq!(i.call(Request::new(())).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert!(AuthInterceptor::new(None).call(Request::new(())).is_ok());
    }

    #[test]
    fn the_client_interceptor_attaches_what_the_server_checks() {
        let t = AuthToken::new("abc").unwrap();
        let req = BearerInterceptor::new(Some(&t)).call(Request::new(())).unwrap();
        assert!(AuthInterceptor::new(Some(&t)).call(req).is_ok());
    }
}
