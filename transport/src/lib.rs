//! `transport` — the gRPC plumbing every bootfly process shares, kept apart from the schema
//! (`proto`, the only crate that knows prost) and from the algorithms (`learner`), so that the
//! learner's training code never sees a socket and the wire schema never sees a runtime.
//!
//! - [`GrpcServer`]: serves the caller's services on a listener the caller bound, with gRPC
//!   health and server reflection added (`grpcurl -plaintext ADDR list` works), the shared-token
//!   interceptor in front of every RPC, HTTP/2 keepalive, request timeouts and graceful shutdown.
//! - [`bind`](bind::bind) / [`check_bind`]: the bind policy — loopback needs no token, any other
//!   address refuses to start without one.
//! - [`AuthToken`], [`AuthInterceptor`], [`BearerInterceptor`]: `authorization: Bearer <token>`.
//! - [`client`]: channels with the same keepalive and the token attached; [`ClientConfig::unary`]
//!   puts a deadline on a unary call.
//! - [`tls`]: optional TLS (rustls) for servers ([`ServerTls`]) and clients ([`ClientTls`]).
//! - [`ingest`]: the learner's transition-ingest service, generic over a [`BatchSink`](ingest::BatchSink):
//!   validation, policy-lag filtering, rejection counters and `version_diff` statistics.
//!
//! Invariants: no server starts on a non-loopback address without a token; every RPC of a server
//! with a token is authenticated (health and reflection included); an invalid batch never reaches
//! a sink; a stalled or vanished client ends its stream (idle timeout, keepalive) and cannot hold
//! the learner.

pub mod auth;
pub mod bind;
pub mod client;
pub mod config;
pub mod error;
pub mod ingest;
pub mod server;
pub mod tls;

pub use auth::{AuthInterceptor, AuthToken, BearerInterceptor};
pub use bind::{check_bind, is_loopback};
pub use client::AuthChannel;
pub use config::{ClientConfig, ServerConfig};
pub use error::TransportError;
pub use server::GrpcServer;
pub use tls::{ClientTls, ServerTls};
