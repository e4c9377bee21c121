//! One way to run a bootfly gRPC server: the caller's listener, the bind policy, token auth in
//! front of every service, keepalives and timeouts, and gRPC health and reflection added to
//! whatever services the caller registers (so `grpcurl -plaintext ADDR list` works everywhere).

use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;

use tokio::net::TcpListener;
use tokio::sync::Notify;
use tonic::body::Body;
use tonic::codegen::{Service, http};
use tonic::server::NamedService;
use tonic::service::{InterceptorLayer, RoutesBuilder};
use tonic::transport::Server;
use tonic::transport::server::TcpIncoming;
use tonic_health::ServingStatus;
use tonic_health::server::HealthReporter;

use crate::auth::{AuthInterceptor, AuthToken};
use crate::bind::check_bind;
use crate::config::ServerConfig;
use crate::error::TransportError;

const HEALTH: &str = "grpc.health.v1.Health";
const REFLECTION_V1: &str = "grpc.reflection.v1.ServerReflection";
const REFLECTION_V1ALPHA: &str = "grpc.reflection.v1alpha.ServerReflection";

/// Builder: register services, then [`serve`](Self::serve).
pub struct GrpcServer {
    config: ServerConfig,
    token: Option<AuthToken>,
    routes: RoutesBuilder,
    names: Vec<&'static str>,
    health: HealthReporter,
}

impl GrpcServer {
    /// `token`: required for a non-loopback listener; when given, checked on every RPC.
    pub fn new(config: ServerConfig, token: Option<AuthToken>) -> Self {
        let (health, health_service) = tonic_health::server::health_reporter();
        let mut routes = RoutesBuilder::default();
        routes.add_service(health_service);
        Self { config, token, routes, names: Vec::new(), health }
    }

    /// Adds a generated service (`XServiceServer::new(impl)`); health reports it SERVING while the
    /// server runs and reflection lists it.
    pub fn add_service<S>(mut self, svc: S) -> Self
    where
        S: Service<http::Request<Body>, Response = http::Response<Body>, Error = Infallible>
            + NamedService
            + Clone
            + Send
            + Sync
            + 'static,
        S::Future: Send + 'static,
    {
        self.names.push(S::NAME);
        self.routes.add_service(svc);
        self
    }

    /// To mark services NOT_SERVING while the server runs (e.g. a learner that is restoring a
    /// checkpoint).
    pub fn health_reporter(&self) -> HealthReporter {
        self.health.clone()
    }

    fn reflection(&self) -> tonic_reflection::server::Builder<'static> {
        // Both reflection versions' descriptors in both services (instead of each its own), so every
        // listed service can also be described.
        let mut builder = tonic_reflection::server::Builder::configure()
            .include_reflection_service(false)
            .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET);
        // List what this server serves, not everything the descriptor sets declare (a learner does
        // not serve the coordinator's services).
        for name in self.names.iter().copied().chain([HEALTH, REFLECTION_V1, REFLECTION_V1ALPHA]) {
            builder = builder.with_service_name(name);
        }
        builder
    }

    /// Serves on `listener` until `shutdown` completes, then drains in-flight calls (for at most
    /// `shutdown_grace`). Refuses to
    /// start on a non-loopback listener without a token. Health turns NOT_SERVING as soon as the
    /// shutdown begins, so load balancers stop sending new work first.
    pub async fn serve(
        mut self,
        listener: TcpListener,
        shutdown: impl Future<Output = ()>,
    ) -> Result<(), TransportError> {
        let addr = listener.local_addr().map_err(TransportError::LocalAddr)?;
        check_bind(addr, self.token.as_ref())?;

        // grpcurl asks for v1 and falls back to v1alpha; older tools know only v1alpha.
        self.routes.add_service(self.reflection().build_v1()?);
        self.routes.add_service(self.reflection().build_v1alpha()?);

        for name in &self.names {
            self.health.set_service_status(name, ServingStatus::Serving).await;
        }
        let health = self.health.clone();
        let names = self.names.clone();
        let draining = Arc::new(Notify::new());
        let signal = {
            let draining = draining.clone();
            async move {
                shutdown.await;
                for name in names.iter().copied().chain([""]) {
                    health.set_service_status(name, ServingStatus::NotServing).await;
                }
                draining.notify_one();
            }
        };

        let cfg = &self.config;
        let mut server = Server::builder()
            .http2_keepalive_interval(Some(cfg.keepalive_interval))
            .http2_keepalive_timeout(Some(cfg.keepalive_timeout))
            .tcp_keepalive(cfg.tcp_keepalive)
            .tcp_nodelay(true)
            .max_concurrent_streams(cfg.max_concurrent_streams);
        if let Some(t) = cfg.request_timeout {
            server = server.timeout(t);
        }
        if let Some(tls) = &cfg.tls {
            server = server.tls_config(tls.config()).map_err(|e| TransportError::Tls(e.to_string()))?;
        }
        let incoming = TcpIncoming::from(listener).with_nodelay(Some(true)).with_keepalive(cfg.tcp_keepalive);
        tracing::info!(%addr, services = ?self.names, auth = self.token.is_some(), tls = cfg.tls.is_some(), "gRPC server listening");
        let grace = cfg.shutdown_grace;
        let serving = server
            .layer(InterceptorLayer::new(AuthInterceptor::new(self.token.as_ref())))
            .add_routes(self.routes.routes())
            .serve_with_incoming_shutdown(incoming, signal);
        tokio::select! {
            done = serving => done?,
            () = async { draining.notified().await; tokio::time::sleep(grace).await } => {
                tracing::warn!(%addr, ?grace, "calls still open after the shutdown grace; leaving them");
            }
        }
        Ok(())
    }
}
