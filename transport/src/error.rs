//! Errors of starting and connecting servers (binaries turn them into exit codes and messages).

use std::net::SocketAddr;

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error(
        "refusing to serve on {addr} without a shared token: binds other than loopback need one \
         (set a token, or bind 127.0.0.1 / [::1])"
    )]
    TokenRequired { addr: SocketAddr },
    #[error("invalid token: {0}")]
    InvalidToken(&'static str),
    #[error("cannot bind {addr}: {source}")]
    Bind { addr: SocketAddr, source: std::io::Error },
    #[error("cannot read the listener's address: {0}")]
    LocalAddr(std::io::Error),
    #[error("invalid endpoint `{uri}`: {source}")]
    Endpoint { uri: String, source: tonic::transport::Error },
    #[error("cannot connect to {uri}: {source}")]
    Connect { uri: String, source: tonic::transport::Error },
    #[error("server failed: {0}")]
    Serve(#[from] tonic::transport::Error),
    #[error("cannot read TLS file {path}: {source}")]
    TlsFile { path: String, source: std::io::Error },
    #[error("TLS setup failed: {0}")]
    Tls(String),
    #[error("reflection setup failed: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
}
