//! Optional TLS: a server with an identity serves only TLS; a client that trusts its certificate
//! gets through (the token still checked on top), one that trusts another certificate or speaks
//! plaintext does not.

mod common;

use std::path::PathBuf;
use std::time::Duration;

use common::{TestServer, within};
use tonic::Code;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use transport::ingest::IngestConfig;
use transport::{AuthToken, ClientConfig, ClientTls, ServerConfig, ServerTls};

const T: Duration = Duration::from_secs(10);

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/tls").join(name)
}

fn trusting(name: &str, domain: Option<&str>) -> ClientConfig {
    let tls = ClientTls::from_file(&fixture(name), domain.map(str::to_string)).unwrap();
    ClientConfig { tls: Some(tls), ..ClientConfig::default() }
}

async fn tls_server(token: Option<AuthToken>) -> TestServer {
    let identity = ServerTls::from_files(&fixture("server.cert.pem"), &fixture("server.key.pem")).unwrap();
    let cfg = ServerConfig { tls: Some(identity), ..ServerConfig::default() };
    TestServer::start(cfg, IngestConfig::default(), token).await
}

async fn health(uri: &str, cfg: &ClientConfig, token: Option<&AuthToken>) -> Result<ServingStatus, String> {
    let ch = transport::client::connect(uri, cfg, token).await.map_err(|e| format!("connect: {e}"))?;
    let r = HealthClient::new(ch).check(HealthCheckRequest { service: String::new() }).await;
    r.map(|r| r.into_inner().status()).map_err(|s| format!("{:?}: {}", s.code(), s.message()))
}

#[tokio::test]
async fn a_client_trusting_the_certificate_is_served_over_tls() {
    let s = tls_server(None).await;
    // `http://` is dialled as https when the client has TLS settings.
    let ok = within(T, "health over TLS", health(&s.uri(), &trusting("server.cert.pem", None), None)).await;
    assert_eq!(ok, Ok(ServingStatus::Serving));
    let by_name = format!("https://localhost:{}", s.addr.port());
    let ok = within(T, "by name", health(&by_name, &trusting("server.cert.pem", None), None)).await;
    assert_eq!(ok, Ok(ServingStatus::Serving));
}

#[tokio::test]
async fn untrusted_certificates_and_plaintext_clients_are_refused() {
    let s = tls_server(None).await;
    let other =
        within(T, "wrong trust root", health(&s.uri(), &trusting("other.cert.pem", None), None)).await;
    assert!(other.is_err(), "a client trusting another certificate got {other:?}");
    let wrong_name =
        within(T, "wrong name", health(&s.uri(), &trusting("server.cert.pem", Some("example.org")), None))
            .await;
    assert!(wrong_name.is_err(), "a name the certificate does not carry got {wrong_name:?}");
    let plain = within(T, "plaintext", health(&s.uri(), &ClientConfig::default(), None)).await;
    assert!(plain.is_err(), "a plaintext client got {plain:?}");
}

#[tokio::test]
async fn the_token_is_still_checked_under_tls() {
    let token = AuthToken::new("tls-and-token").unwrap();
    let s = tls_server(Some(token.clone())).await;
    let cfg = trusting("server.cert.pem", None);
    let none = within(T, "no token", health(&s.uri(), &cfg, None)).await;
    assert!(none.as_ref().is_err_and(|e| e.starts_with(&format!("{:?}", Code::Unauthenticated))), "{none:?}");
    assert_eq!(within(T, "token", health(&s.uri(), &cfg, Some(&token))).await, Ok(ServingStatus::Serving));
}
