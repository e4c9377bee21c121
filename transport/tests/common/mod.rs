//! A learner-shaped test server on 127.0.0.1:0 and polling helpers (no sleeping to synchronise).

#![allow(dead_code)] // each test file uses a different subset

use std::future::Future;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use proto::v1::transition_service_client::TransitionServiceClient;
use proto::{BatchData, ValidatedBatch, v1};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use transport::ingest::{ChannelSink, IngestConfig, IngestService, VersionCell};
use transport::{AuthChannel, AuthToken, ClientConfig, GrpcServer, ServerConfig, TransportError};

pub struct TestServer {
    pub addr: SocketAddr,
    pub ingest: IngestService<ChannelSink>,
    pub batches: mpsc::Receiver<ValidatedBatch>,
    pub version: VersionCell,
    stop: Option<oneshot::Sender<()>>,
    pub task: JoinHandle<Result<(), TransportError>>,
}

impl TestServer {
    pub async fn start(server: ServerConfig, ingest: IngestConfig, token: Option<AuthToken>) -> Self {
        let listener = transport::bind::bind("127.0.0.1:0".parse().unwrap(), token.as_ref()).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let version = VersionCell::default();
        let (sink, batches) = ChannelSink::new(64, version.clone());
        let service = IngestService::new(sink, ingest);
        let (stop, stopped) = oneshot::channel::<()>();
        let grpc = GrpcServer::new(server, token).add_service(service.clone().into_server());
        let task = tokio::spawn(grpc.serve(listener, async move {
            let _ = stopped.await;
        }));
        Self { addr, ingest: service, batches, version, stop: Some(stop), task }
    }

    pub async fn default() -> Self {
        Self::start(ServerConfig::default(), IngestConfig::default(), None).await
    }

    pub fn uri(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub async fn channel(&self, token: Option<&AuthToken>) -> AuthChannel {
        transport::client::connect(&self.uri(), &ClientConfig::default(), token).await.unwrap()
    }

    pub async fn client(&self) -> TransitionServiceClient<AuthChannel> {
        TransitionServiceClient::new(self.channel(None).await).max_encoding_message_size(usize::MAX)
    }

    /// Signals shutdown and waits for `serve` to return.
    pub async fn stop(mut self) -> Result<(), TransportError> {
        let _ = self.stop.take().unwrap().send(());
        self.task.await.unwrap()
    }
}

/// Polls `cond` every few milliseconds until it holds or `within` passes.
pub async fn eventually(within: Duration, what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + within;
    while !cond() {
        assert!(Instant::now() < deadline, "timed out after {within:?} waiting for: {what}");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Awaits `fut`, failing the test (rather than hanging it) after `within`.
pub async fn within<T>(within: Duration, what: &str, fut: impl Future<Output = T>) -> T {
    tokio::time::timeout(within, fut).await.unwrap_or_else(|_| panic!("timed out after {within:?}: {what}"))
}

/// A teacher batch tagged with `seq` and `version`, as the wire message.
pub fn batch(seq: u64, version: u64) -> v1::TransitionBatch {
    let mut b: BatchData = proto::fixtures::teacher_batch(16, 4, seq);
    b.tag.seq = seq;
    b.tag.policy_version = version;
    b.into()
}
