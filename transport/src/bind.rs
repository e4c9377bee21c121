//! The bind policy: loopback needs no token; any other address refuses to start without one.
//! Checked before the port is opened ([`bind`]) and again by the server on the listener it is
//! handed, so a caller that binds its own socket cannot skip it.

use std::net::{IpAddr, SocketAddr};

use tokio::net::TcpListener;

use crate::auth::AuthToken;
use crate::error::TransportError;

/// 127.0.0.0/8, `::1`, and IPv4-mapped forms of them. The unspecified address (`0.0.0.0`, `::`)
/// is *not* loopback: it listens on every interface.
pub fn is_loopback(ip: IpAddr) -> bool {
    ip.to_canonical().is_loopback()
}

/// Whether `addr` may be served with `token`.
pub fn check_bind(addr: SocketAddr, token: Option<&AuthToken>) -> Result<(), TransportError> {
    if is_loopback(addr.ip()) || token.is_some() {
        Ok(())
    } else {
        Err(TransportError::TokenRequired { addr })
    }
}

/// Checks the policy, then binds. Port 0 picks a free port (read it back with `local_addr`).
pub async fn bind(addr: SocketAddr, token: Option<&AuthToken>) -> Result<TcpListener, TransportError> {
    check_bind(addr, token)?;
    TcpListener::bind(addr).await.map_err(|source| TransportError::Bind { addr, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn only_loopback_goes_without_a_token() {
        for ok in ["127.0.0.1:0", "127.3.2.1:50051", "[::1]:0", "[::ffff:127.0.0.1]:0"] {
            assert!(check_bind(addr(ok), None).is_ok(), "{ok}");
        }
        for refused in ["0.0.0.0:0", "[::]:0", "10.1.2.3:50051", "192.168.0.5:0", "[::ffff:10.0.0.1]:0"] {
            let e = check_bind(addr(refused), None).unwrap_err();
            assert!(matches!(e, TransportError::TokenRequired { .. }), "{refused}");
            assert!(e.to_string().contains("without a shared token"), "{e}");
        }
        let t = AuthToken::new("t").unwrap();
        assert!(check_bind(addr("0.0.0.0:0"), Some(&t)).is_ok());
    }
}
