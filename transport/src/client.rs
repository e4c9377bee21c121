//! Client channels with the keepalive, timeouts and bearer token every bootfly client uses.

use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

use crate::auth::{AuthToken, BearerInterceptor};
use crate::config::ClientConfig;
use crate::error::TransportError;

/// A channel that attaches the token to every call; hand it to any generated client's `new`.
pub type AuthChannel = InterceptedService<Channel, BearerInterceptor>;

/// The endpoint for `uri` (e.g. `http://127.0.0.1:50051`) with `cfg` applied.
/// With `cfg.tls` an `http://` URI is dialled as `https://`.
pub fn endpoint(uri: &str, cfg: &ClientConfig) -> Result<Endpoint, TransportError> {
    let uri = crate::tls::scheme_for(uri, cfg.tls.is_some());
    let mut ep = Endpoint::from_shared(uri.clone())
        .map_err(|source| TransportError::Endpoint { uri: uri.clone(), source })?;
    if let Some(tls) = &cfg.tls {
        ep = ep.tls_config(tls.config()).map_err(|source| TransportError::Endpoint { uri, source })?;
    }
    Ok(ep
        .connect_timeout(cfg.connect_timeout)
        .http2_keep_alive_interval(cfg.keepalive_interval)
        .keep_alive_timeout(cfg.keepalive_timeout)
        .keep_alive_while_idle(true)
        .tcp_keepalive(cfg.tcp_keepalive)
        .tcp_nodelay(true))
}

/// Connects now (fails fast if nothing listens).
pub async fn connect(
    uri: &str,
    cfg: &ClientConfig,
    token: Option<&AuthToken>,
) -> Result<AuthChannel, TransportError> {
    let channel = endpoint(uri, cfg)?
        .connect()
        .await
        .map_err(|source| TransportError::Connect { uri: uri.to_owned(), source })?;
    Ok(InterceptedService::new(channel, BearerInterceptor::new(token)))
}

/// Connects on first use and reconnects after failures by itself (for long-lived clients such as
/// actors, which retry calls with backoff).
pub fn connect_lazy(
    uri: &str,
    cfg: &ClientConfig,
    token: Option<&AuthToken>,
) -> Result<AuthChannel, TransportError> {
    let channel = endpoint(uri, cfg)?.connect_lazy();
    Ok(InterceptedService::new(channel, BearerInterceptor::new(token)))
}
