//! Keepalive and timeout settings for servers and clients. The defaults detect a dead or
//! half-open peer within ≈ 20 s and keep every unary call under 10 s.

use std::time::Duration;

use tonic::Request;

use crate::tls::{ClientTls, ServerTls};

/// Settings every bootfly server runs with.
#[derive(Clone, Debug, PartialEq)]
pub struct ServerConfig {
    /// HTTP/2 PING period on every connection. A peer that stops answering (process frozen, cable
    /// pulled, a NAT dropped the mapping) is found within `keepalive_interval + keepalive_timeout`
    /// and its connection closed, which ends its streams instead of leaving them open forever.
    pub keepalive_interval: Duration,
    pub keepalive_timeout: Duration,
    /// OS-level TCP keepalive, a backstop for connections HTTP/2 no longer pings.
    pub tcp_keepalive: Option<Duration>,
    /// Deadline for every unary call and every client stream (the shorter of this and the
    /// client's `grpc-timeout` wins). Server-streaming watches are not cut by it: their handler
    /// returns at once and keepalive guards them. Actors end a transition stream at each new
    /// policy version, well inside this.
    pub request_timeout: Option<Duration>,
    /// Concurrent streams per connection.
    pub max_concurrent_streams: Option<u32>,
    /// After the shutdown signal, how long in-flight calls may finish before `serve` returns
    /// anyway. Needed because a watch stream never finishes by itself; the connections still
    /// open then end with the runtime.
    pub shutdown_grace: Duration,
    /// Serve TLS with this identity (None: plaintext h2c).
    pub tls: Option<ServerTls>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            keepalive_interval: Duration::from_secs(10),
            keepalive_timeout: Duration::from_secs(10),
            tcp_keepalive: Some(Duration::from_secs(30)),
            request_timeout: Some(Duration::from_secs(600)),
            max_concurrent_streams: Some(256),
            shutdown_grace: Duration::from_secs(5),
            tls: None,
        }
    }
}

/// Settings every bootfly client connects with.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientConfig {
    pub connect_timeout: Duration,
    /// HTTP/2 PINGs, also while no call is in flight, so a dead server is noticed before the next
    /// call rather than by it.
    pub keepalive_interval: Duration,
    pub keepalive_timeout: Duration,
    pub tcp_keepalive: Option<Duration>,
    /// Deadline for unary calls, applied per request by [`ClientConfig::unary`]. Not a
    /// channel-wide timeout: that would also cap streams, whose length is open-ended.
    pub rpc_timeout: Duration,
    /// Dial `https` and verify the server against this trust root (None: plaintext h2c).
    pub tls: Option<ClientTls>,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            connect_timeout: Duration::from_secs(5),
            keepalive_interval: Duration::from_secs(10),
            keepalive_timeout: Duration::from_secs(10),
            tcp_keepalive: Some(Duration::from_secs(30)),
            rpc_timeout: Duration::from_secs(10),
            tls: None,
        }
    }
}

impl ClientConfig {
    /// `msg` as a request with the unary deadline (sent as `grpc-timeout`, so the server stops
    /// working on it too).
    pub fn unary<T>(&self, msg: T) -> Request<T> {
        let mut req = Request::new(msg);
        req.set_timeout(self.rpc_timeout);
        req
    }
}
