//! Server plumbing over real gRPC on loopback: health and reflection on every server, token auth
//! on every RPC, the bind policy, and shutdown.

mod common;

use std::time::Duration;

use common::{TestServer, within};
use proto::v1;
use proto::v1::transition_service_client::TransitionServiceClient;
use tonic::Code;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::{HealthCheckRequest, HealthCheckResponse};
use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
use tonic_reflection::pb::v1::{ServerReflectionRequest, ServerReflectionResponse};
use transport::ingest::IngestConfig;
use transport::{AuthChannel, AuthToken, ServerConfig, TransportError};

const T: Duration = Duration::from_secs(10);

async fn health(channel: AuthChannel, service: &str) -> Result<HealthCheckResponse, tonic::Status> {
    let req = HealthCheckRequest { service: service.into() };
    HealthClient::new(channel).check(req).await.map(|r| r.into_inner())
}

/// One reflection request, one answer (what `grpcurl list` / `describe` do).
async fn reflect(channel: AuthChannel, req: MessageRequest) -> Result<MessageResponse, tonic::Status> {
    let req = ServerReflectionRequest { host: String::new(), message_request: Some(req) };
    let mut answers = ServerReflectionClient::new(channel)
        .server_reflection_info(tokio_stream::iter([req]))
        .await?
        .into_inner();
    let ServerReflectionResponse { message_response, .. } = answers.message().await?.expect("one answer");
    Ok(message_response.expect("a response"))
}

#[tokio::test]
async fn health_answers_for_the_server_and_each_service() {
    let s = TestServer::default().await;
    for service in ["", "bootfly.v1.TransitionService"] {
        let r = health(s.channel(None).await, service).await.unwrap();
        assert_eq!(r.status(), ServingStatus::Serving, "{service:?}");
    }
    let unknown = health(s.channel(None).await, "bootfly.v1.NoSuchService").await.unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound);
}

#[tokio::test]
async fn reflection_lists_what_the_server_serves_and_describes_it() {
    let s = TestServer::default().await;
    let MessageResponse::ListServicesResponse(list) =
        reflect(s.channel(None).await, MessageRequest::ListServices(String::new())).await.unwrap()
    else {
        panic!("not a service list")
    };
    let mut names: Vec<_> = list.service.into_iter().map(|s| s.name).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "bootfly.v1.TransitionService",
            "grpc.health.v1.Health",
            "grpc.reflection.v1.ServerReflection",
            "grpc.reflection.v1alpha.ServerReflection"
        ]
    );
    // `grpcurl describe X` needs the file that defines X, for every listed service and the messages.
    for symbol in names.iter().map(String::as_str).chain(["bootfly.v1.TransitionBatch"]) {
        let req = MessageRequest::FileContainingSymbol(symbol.into());
        let MessageResponse::FileDescriptorResponse(files) =
            reflect(s.channel(None).await, req).await.unwrap()
        else {
            panic!("no file descriptor for {symbol}")
        };
        assert!(!files.file_descriptor_proto.is_empty(), "{symbol}");
    }
}

async fn start_with_token() -> (TestServer, AuthToken) {
    let token = AuthToken::new("test-token-0123456789").unwrap();
    let s = TestServer::start(ServerConfig::default(), IngestConfig::default(), Some(token.clone())).await;
    (s, token)
}

#[tokio::test]
async fn with_a_token_every_rpc_needs_it() {
    let (s, token) = start_with_token().await;
    let wrong = AuthToken::new("not-the-token").unwrap();
    for (who, t) in [("no token", None), ("wrong token", Some(&wrong))] {
        let e = health(s.channel(t).await, "").await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "health, {who}");
        let e = reflect(s.channel(t).await, MessageRequest::ListServices(String::new())).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "reflection, {who}");
        let mut c = TransitionServiceClient::new(s.channel(t).await);
        let e = c.get_ingest_stats(v1::GetIngestStatsRequest {}).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "ingest stats, {who}");
        let e = c.stream_transitions(tokio_stream::iter([common::batch(0, 0)])).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "transition stream, {who}");
    }
    assert!(s.ingest.stats().accepted_batches == 0, "an unauthenticated batch was ingested");

    assert_eq!(health(s.channel(Some(&token)).await, "").await.unwrap().status(), ServingStatus::Serving);
    let mut c = TransitionServiceClient::new(s.channel(Some(&token)).await);
    let ok = c.stream_transitions(tokio_stream::iter([common::batch(0, 0)])).await.unwrap().into_inner();
    assert_eq!(ok.accepted_batches, 1);
}

#[tokio::test]
async fn a_non_loopback_bind_without_a_token_is_refused() {
    // Refused before any port is opened ...
    let e = transport::bind::bind("0.0.0.0:0".parse().unwrap(), None).await.unwrap_err();
    assert!(matches!(e, TransportError::TokenRequired { .. }));
    assert!(e.to_string().contains("refusing to serve on 0.0.0.0:0 without a shared token"), "{e}");

    // ... and by the server itself when handed a socket the caller bound.
    let listener = tokio::net::TcpListener::bind("0.0.0.0:0").await.unwrap();
    let e = transport::GrpcServer::new(ServerConfig::default(), None)
        .serve(listener, std::future::pending())
        .await
        .unwrap_err();
    assert!(matches!(e, TransportError::TokenRequired { .. }), "{e}");
}

#[tokio::test]
async fn shutdown_stops_serving_even_with_a_watch_open() {
    let cfg = ServerConfig { shutdown_grace: Duration::from_millis(300), ..ServerConfig::default() };
    let s = TestServer::start(cfg, IngestConfig::default(), None).await;
    let addr = s.addr;
    // A health watch never ends by itself; shutdown must not wait for it forever.
    let mut watch = HealthClient::new(s.channel(None).await)
        .watch(HealthCheckRequest { service: String::new() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(watch.message().await.unwrap().unwrap().status(), ServingStatus::Serving);
    within(T, "serve to return after shutdown", s.stop()).await.unwrap();
    // The watcher was told before the server went away.
    assert_eq!(watch.message().await.unwrap().unwrap().status(), ServingStatus::NotServing);
    assert!(tokio::net::TcpStream::connect(addr).await.is_err(), "the port is closed");
}
