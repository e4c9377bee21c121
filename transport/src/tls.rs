//! Optional TLS for every bootfly server and client: rustls with ring (no system OpenSSL). A server
//! with a [`ServerTls`] identity accepts only TLS; a client with a [`ClientTls`] trust root dials
//! `https` and verifies the server's certificate against it (the certificate must name the host
//! the client dials, as a DNS name or an IP address, or `domain` overrides the name checked).
//! TLS is on top of the token, not instead of it: the token still authenticates every RPC.

use std::fmt;
use std::path::Path;

use tonic::transport::{Certificate, ClientTlsConfig, Identity, ServerTlsConfig};

use crate::error::TransportError;

/// A server's certificate chain and private key, PEM.
#[derive(Clone, PartialEq)]
pub struct ServerTls {
    cert_pem: Vec<u8>,
    key_pem: Vec<u8>,
}

impl fmt::Debug for ServerTls {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ServerTls").field("cert_pem_bytes", &self.cert_pem.len()).finish_non_exhaustive()
    }
}

fn read(path: &Path) -> Result<Vec<u8>, TransportError> {
    std::fs::read(path).map_err(|source| TransportError::TlsFile { path: path.display().to_string(), source })
}

impl ServerTls {
    pub fn from_pem(cert_pem: Vec<u8>, key_pem: Vec<u8>) -> Self {
        Self { cert_pem, key_pem }
    }

    pub fn from_files(cert: &Path, key: &Path) -> Result<Self, TransportError> {
        Ok(Self::from_pem(read(cert)?, read(key)?))
    }

    pub(crate) fn config(&self) -> ServerTlsConfig {
        ServerTlsConfig::new().identity(Identity::from_pem(&self.cert_pem, &self.key_pem))
    }
}

/// What a client trusts: a CA (or self-signed server) certificate, PEM, and optionally the name
/// to verify instead of the dialled host.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientTls {
    ca_pem: Vec<u8>,
    domain: Option<String>,
}

impl ClientTls {
    pub fn from_pem(ca_pem: Vec<u8>, domain: Option<String>) -> Self {
        Self { ca_pem, domain }
    }

    pub fn from_file(ca: &Path, domain: Option<String>) -> Result<Self, TransportError> {
        Ok(Self::from_pem(read(ca)?, domain))
    }

    pub(crate) fn config(&self) -> ClientTlsConfig {
        let c = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(&self.ca_pem));
        match &self.domain {
            Some(d) => c.domain_name(d.clone()),
            None => c,
        }
    }
}

/// `uri` with the scheme a client must dial: `https` with TLS, as given without.
pub fn scheme_for(uri: &str, tls: bool) -> String {
    match uri.strip_prefix("http://") {
        Some(rest) if tls => format!("https://{rest}"),
        _ => uri.to_string(),
    }
}
